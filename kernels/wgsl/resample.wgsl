// Systematic and stratified resampling into ancestor indices, identical on every device.
// Needs philox.wgsl. CPU twin: src/resample.rs.
//
// Exactness: weights are quantised to q_i = floor(min(w_i, 1) 2^31) (a power-of-two scaling and
// a floor: exact), prefix-summed in u32 (exact in any order), and output j's position
// floor((j + u_j) T / N) is computed in 32.32 fixed point from the host's step = T 2^32 / N.
// Output j takes the first particle whose inclusive sum exceeds its position (binary search).
//
// Scans work on blocks of 1024 items (256 lanes x 4 consecutive items); `scan_add` adds the
// scanned block totals back. A weight below 2^-31 is never chosen.

struct ScanParams {
    count: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

struct SearchParams {
    count: u32,
    first_output: u32,
    step_hi: u32,
    step_lo: u32,
    key_lo: u32,
    key_hi: u32,
    stream: u32,
    counter_lo: u32,
    counter_hi: u32,
    stratified: u32,
    cum_len: u32,
    cum_base: u32,
    particle_base: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<uniform> scan_params: ScanParams;
@group(0) @binding(1) var<storage, read> weights: array<f32>;
@group(0) @binding(2) var<storage, read> values: array<u32>;
@group(0) @binding(3) var<storage, read_write> cum: array<u32>;
@group(0) @binding(4) var<storage, read_write> block_sums: array<u32>;
@group(0) @binding(5) var<storage, read> block_offsets: array<u32>;

@group(0) @binding(6) var<uniform> search_params: SearchParams;
@group(0) @binding(7) var<storage, read> cum_in: array<u32>;
@group(0) @binding(8) var<storage, read_write> ancestors: array<u32>;

const WG: u32 = 256u;
const PER_THREAD: u32 = 4u;

var<workgroup> scan_tmp: array<u32, 256>;

fn quantize(w: f32) -> u32 {
    if !(w > 0.0) {
        return 0u;
    }
    return u32(floor(min(w, 1.0) * 2147483648.0));
}

// Inclusive scan of one value per lane across the workgroup (Hillis-Steele).
fn workgroup_scan(lane: u32, v: u32) -> u32 {
    scan_tmp[lane] = v;
    workgroupBarrier();
    for (var off = 1u; off < WG; off = off * 2u) {
        var x = 0u;
        if lane >= off {
            x = scan_tmp[lane - off];
        }
        workgroupBarrier();
        scan_tmp[lane] = scan_tmp[lane] + x;
        workgroupBarrier();
    }
    return scan_tmp[lane];
}

fn block_index(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.x + wid.y * nwg.x;
}

// Scans one block given each lane's four items (loaded by the entry point: WGSL has no
// closures), writing block-local inclusive sums and the block total.
fn scan_block(b: u32, lane: u32, items: vec4<u32>) {
    let base = b * WG * PER_THREAD + lane * PER_THREAD;
    let total = items.x + items.y + items.z + items.w;
    let inclusive = workgroup_scan(lane, total);
    var running = inclusive - total;
    for (var k = 0u; k < PER_THREAD; k++) {
        running = running + items[k];
        if base + k < scan_params.count {
            cum[base + k] = running;
        }
    }
    if lane == WG - 1u {
        block_sums[b] = inclusive;
    }
}

@compute @workgroup_size(256)
fn scan_weights(@builtin(workgroup_id) wid: vec3<u32>,
                @builtin(local_invocation_index) lane: u32,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = block_index(wid, nwg);
    // Workgroups past the end exist when the grid is folded into two dimensions.
    if b * WG * PER_THREAD >= scan_params.count {
        return;
    }
    let base = b * WG * PER_THREAD + lane * PER_THREAD;
    var items = vec4<u32>(0u);
    for (var k = 0u; k < PER_THREAD; k++) {
        if base + k < scan_params.count {
            items[k] = quantize(weights[base + k]);
        }
    }
    scan_block(b, lane, items);
}

@compute @workgroup_size(256)
fn scan_u32(@builtin(workgroup_id) wid: vec3<u32>,
            @builtin(local_invocation_index) lane: u32,
            @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = block_index(wid, nwg);
    // Workgroups past the end exist when the grid is folded into two dimensions.
    if b * WG * PER_THREAD >= scan_params.count {
        return;
    }
    let base = b * WG * PER_THREAD + lane * PER_THREAD;
    var items = vec4<u32>(0u);
    for (var k = 0u; k < PER_THREAD; k++) {
        if base + k < scan_params.count {
            items[k] = values[base + k];
        }
    }
    scan_block(b, lane, items);
}

@compute @workgroup_size(256)
fn scan_add(@builtin(workgroup_id) wid: vec3<u32>,
            @builtin(local_invocation_index) lane: u32,
            @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = block_index(wid, nwg);
    if b == 0u || b * WG * PER_THREAD >= scan_params.count {
        return;
    }
    let offset = block_offsets[b - 1u];
    let base = b * WG * PER_THREAD + lane * PER_THREAD;
    for (var k = 0u; k < PER_THREAD; k++) {
        if base + k < scan_params.count {
            cum[base + k] = cum[base + k] + offset;
        }
    }
}

// floor((j + U 2^-32) * step) with step in 32.32 fixed point.
fn position(j: u32, u: u32, step_hi: u32, step_lo: u32) -> u32 {
    let js = mul_wide(j, step_lo);
    let us = mul_wide(u, step_hi);
    let uu = mul_wide(u, step_lo);
    let f1 = js.y + us.y;
    var carry = select(0u, 1u, f1 < js.y);
    let f2 = f1 + uu.x;
    carry = carry + select(0u, 1u, f2 < f1);
    return j * step_hi + js.x + us.x + carry;
}

fn offset_bits(j: u32) -> u32 {
    let p = search_params;
    let key = vec2<u32>(p.key_lo, p.key_hi);
    let ctr = vec2<u32>(p.counter_lo, p.counter_hi);
    if p.stratified == 0u {
        return philox_draw(key, p.stream, ctr, 0u).x;
    }
    let w = philox_draw(key, p.stream, ctr, j / 4u);
    return w[j % 4u];
}

@compute @workgroup_size(64)
fn search(@builtin(global_invocation_id) gid: vec3<u32>,
          @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * 64u;
    let p = search_params;
    if t >= p.count {
        return;
    }
    let j = p.first_output + t;
    // Position relative to this prefix-sum window; outputs outside it belong to another window
    // (wrapping subtraction sends positions below cum_base out of range too).
    let pos = position(j, offset_bits(j), p.step_hi, p.step_lo) - p.cum_base;
    if pos >= cum_in[p.cum_len - 1u] {
        return;
    }
    // Smallest i with cum_in[i] > pos.
    var lo = 0u;
    var hi = p.cum_len - 1u;
    while lo < hi {
        let mid = (lo + hi) / 2u;
        if cum_in[mid] > pos {
            hi = mid;
        } else {
            lo = mid + 1u;
        }
    }
    ancestors[t] = p.particle_base + lo;
}

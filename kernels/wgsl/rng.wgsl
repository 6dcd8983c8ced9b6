// Fills a buffer with uniforms on (0, 1) or standard normals from Philox4x32-10.
// Needs philox.wgsl. CPU twin: kernels/src/rng.rs.
//
// Thread t of a dispatch owns Philox block `first_block + t` (draw index of the stream) and
// writes its four outputs at 4t .. 4t + 3 of the bound window, those below `len`.

struct RngParams {
    key_lo: u32,
    key_hi: u32,
    stream: u32,
    counter_lo: u32,
    counter_hi: u32,
    first_block: u32,
    blocks: u32,
    len: u32,
}

@group(0) @binding(0) var<uniform> params: RngParams;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;

const WG: u32 = 64u;

fn thread_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG;
}

fn block_words(t: u32) -> vec4<u32> {
    return philox_draw(vec2<u32>(params.key_lo, params.key_hi), params.stream,
        vec2<u32>(params.counter_lo, params.counter_hi), params.first_block + t);
}

fn store(i: u32, v: f32) {
    if i < params.len {
        out[i] = v;
    }
}

@compute @workgroup_size(64)
fn fill_uniform(@builtin(global_invocation_id) gid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg);
    if t >= params.blocks {
        return;
    }
    let w = block_words(t);
    store(4u * t, uniform_from_bits(w.x));
    store(4u * t + 1u, uniform_from_bits(w.y));
    store(4u * t + 2u, uniform_from_bits(w.z));
    store(4u * t + 3u, uniform_from_bits(w.w));
}

@compute @workgroup_size(64)
fn fill_normal(@builtin(global_invocation_id) gid: vec3<u32>,
               @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg);
    if t >= params.blocks {
        return;
    }
    let w = block_words(t);
    let a = box_muller(w.x, w.y);
    let b = box_muller(w.z, w.w);
    store(4u * t, a.x);
    store(4u * t + 1u, a.y);
    store(4u * t + 2u, b.x);
    store(4u * t + 3u, b.y);
}

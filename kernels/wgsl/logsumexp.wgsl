// Stable log-sum-exp of log-weights, the sum of squared normalised weights (for the effective
// sample size) and normalised weights. CPU twin: src/logsumexp.rs, same fold order.
//
// The reduction state is (max m, a = sum exp(l - m), b = sum exp(2 (l - m)), invalid count);
// it is a monoid, reduced per workgroup (4 loads per thread, then a halving tree over 256
// lanes) and then across workgroups by `lse_combine` until one state is left.
// LSE = m + ln a; ESS = a^2 / b. A log-weight of -inf is a zero weight; +inf or NaN counts as
// invalid and the host reports an error.

struct LseParams {
    count: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

struct LseState {
    max: f32,
    sum: f32,
    sum_sq: f32,
    invalid: u32,
}

struct NormalizeParams {
    count: u32,
    log_total: f32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> params: LseParams;
@group(0) @binding(1) var<storage, read> logw: array<f32>;
@group(0) @binding(2) var<storage, read> states_in: array<LseState>;
@group(0) @binding(3) var<storage, read_write> states_out: array<LseState>;

@group(0) @binding(4) var<uniform> nparams: NormalizeParams;
@group(0) @binding(5) var<storage, read_write> weights: array<f32>;

const WG: u32 = 256u;
const PER_THREAD: u32 = 4u;
const NEG_BIG: f32 = -3.0e38;

var<workgroup> shared_states: array<LseState, 256>;

fn identity() -> LseState {
    return LseState(NEG_BIG, 0.0, 0.0, 0u);
}

fn leaf(l: f32) -> LseState {
    let bits = bitcast<u32>(l);
    if bits == 0xFF800000u {
        return identity();
    }
    if (bits & 0x7F800000u) == 0x7F800000u {
        return LseState(NEG_BIG, 0.0, 0.0, 1u);
    }
    return LseState(max(l, NEG_BIG), 1.0, 1.0, 0u);
}

fn combine(x: LseState, y: LseState) -> LseState {
    let m = max(x.max, y.max);
    let ex = exp(x.max - m);
    let ey = exp(y.max - m);
    return LseState(m, x.sum * ex + y.sum * ey, x.sum_sq * ex * ex + y.sum_sq * ey * ey,
        x.invalid + y.invalid);
}

fn workgroup_index(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.x + wid.y * nwg.x;
}

fn tree_reduce(lane: u32, start: LseState) -> LseState {
    shared_states[lane] = start;
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride = stride / 2u) {
        if lane < stride {
            shared_states[lane] = combine(shared_states[lane], shared_states[lane + stride]);
        }
        workgroupBarrier();
    }
    return shared_states[0];
}

@compute @workgroup_size(256)
fn lse_partial(@builtin(workgroup_id) wid: vec3<u32>,
               @builtin(local_invocation_index) lane: u32,
               @builtin(num_workgroups) nwg: vec3<u32>) {
    let base = workgroup_index(wid, nwg) * WG * PER_THREAD;
    // Workgroups past the end exist when the grid is folded into two dimensions.
    if base >= params.count {
        return;
    }
    var s = identity();
    for (var k = 0u; k < PER_THREAD; k++) {
        let i = base + lane + k * WG;
        if i < params.count {
            s = combine(s, leaf(logw[i]));
        }
    }
    let r = tree_reduce(lane, s);
    if lane == 0u {
        states_out[workgroup_index(wid, nwg)] = r;
    }
}

@compute @workgroup_size(256)
fn lse_combine(@builtin(workgroup_id) wid: vec3<u32>,
               @builtin(local_invocation_index) lane: u32,
               @builtin(num_workgroups) nwg: vec3<u32>) {
    let base = workgroup_index(wid, nwg) * WG * PER_THREAD;
    // Workgroups past the end exist when the grid is folded into two dimensions.
    if base >= params.count {
        return;
    }
    var s = identity();
    for (var k = 0u; k < PER_THREAD; k++) {
        let i = base + lane + k * WG;
        if i < params.count {
            s = combine(s, states_in[i]);
        }
    }
    let r = tree_reduce(lane, s);
    if lane == 0u {
        states_out[workgroup_index(wid, nwg)] = r;
    }
}

// w_i = exp(l_i - LSE); a zero weight for -inf (and for invalid entries, already reported).
@compute @workgroup_size(256)
fn normalize(@builtin(global_invocation_id) gid: vec3<u32>,
             @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if i >= nparams.count {
        return;
    }
    let s = leaf(logw[i]);
    weights[i] = select(0.0, exp(s.max - nparams.log_total), s.sum > 0.0);
}

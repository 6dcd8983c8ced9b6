// One Kalman step for a batch of Gaussians: each item's previous mean and covariance go
// through its linear-Gaussian system (x' = A x + b + N(0, Q)), then the item is conditioned
// exactly on its observed components one at a time. One workgroup per item; its 64 threads
// share the matrix entries. Each observation's innovation and predicted variance are written
// out, and the host forms the log density from them in f64. Terms of a zero coefficient of A
// are skipped, as in the twin.
// CPU twin: src/kalman.rs (same loops, same operations in the same order).

struct KalmanParams {
    items: u32,
    dim: u32,
    // Observation slots per item.
    observed: u32,
    // The window's first item: system_of, the observations and the innovations are bound
    // whole and indexed from it; the states and the scratch are bound per window.
    first: u32,
}

const WG: u32 = 64u;
const MAX_DIM: u32 = 256u;
const EMPTY: u32 = 0xffffffffu;

@group(0) @binding(0) var<uniform> params: KalmanParams;
// Per system: A (dim x dim, row-major), b (dim), Q (dim x dim, row-major).
@group(0) @binding(1) var<storage, read> systems: array<f32>;
// Per item: the index of its system.
@group(0) @binding(2) var<storage, read> system_of: array<u32>;
// Per item: the previous mean (dim) then covariance (dim x dim).
@group(0) @binding(3) var<storage, read> state_in: array<f32>;
// Per item and observation slot: the observed component (EMPTY for an unused slot), and its value.
@group(0) @binding(4) var<storage, read> obs_index: array<u32>;
@group(0) @binding(5) var<storage, read> obs_value: array<f32>;
// Per item: the new mean then covariance.
@group(0) @binding(6) var<storage, read_write> state_out: array<f32>;
// Per item: dim x dim scratch for A P.
@group(0) @binding(7) var<storage, read_write> work: array<f32>;
// Per item and observation slot: (innovation, predicted variance).
@group(0) @binding(8) var<storage, read_write> innovations: array<vec2<f32>>;

var<workgroup> column: array<f32, MAX_DIM>;

@compute @workgroup_size(64)
fn kalman_step(@builtin(workgroup_id) wid: vec3<u32>,
               @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let item = wid.x + wid.y * nwg.x;
    if item >= params.items {
        return;
    }
    let global = params.first + item;
    let n = params.dim;
    let nn = n * n;
    let base = item * (n + nn);
    let wbase = item * nn;
    let a = system_of[global] * (2u * nn + n);
    let b = a + nn;
    let q = b + n;
    // W = A P, and the predicted mean A m + b.
    for (var e = lid; e < nn; e += WG) {
        let i = e / n;
        let j = e % n;
        var acc = 0.0;
        for (var k = 0u; k < n; k++) {
            let w = systems[a + i * n + k];
            if w != 0.0 {
                acc += w * state_in[base + n + k * n + j];
            }
        }
        work[wbase + e] = acc;
    }
    for (var i = lid; i < n; i += WG) {
        var acc = systems[b + i];
        for (var k = 0u; k < n; k++) {
            let w = systems[a + i * n + k];
            if w != 0.0 {
                acc += w * state_in[base + k];
            }
        }
        state_out[base + i] = acc;
    }
    storageBarrier();
    workgroupBarrier();
    // P' = W A^T + Q.
    for (var e = lid; e < nn; e += WG) {
        let i = e / n;
        let j = e % n;
        var acc = systems[q + e];
        for (var k = 0u; k < n; k++) {
            let w = systems[a + j * n + k];
            if w != 0.0 {
                acc += work[wbase + i * n + k] * w;
            }
        }
        state_out[base + n + e] = acc;
    }
    storageBarrier();
    workgroupBarrier();
    for (var o = 0u; o < params.observed; o++) {
        let slot = global * params.observed + o;
        let c = obs_index[slot];
        if c >= n {
            continue;
        }
        let value = obs_value[slot];
        for (var i = lid; i < n; i += WG) {
            column[i] = state_out[base + n + i * n + c];
        }
        let r = value - state_out[base + c];
        storageBarrier();
        workgroupBarrier();
        let s = column[c];
        if lid == 0u {
            innovations[slot] = vec2<f32>(r, s);
        }
        let gain = r / s;
        for (var i = lid; i < n; i += WG) {
            state_out[base + i] += column[i] * gain;
        }
        for (var e = lid; e < nn; e += WG) {
            let i = e / n;
            let j = e % n;
            state_out[base + n + e] -= column[i] * column[j] / s;
        }
        storageBarrier();
        workgroupBarrier();
        // Conditioning on x_c = value is exact: its mean is the value, its row and column 0.
        for (var i = lid; i < n; i += WG) {
            state_out[base + n + i * n + c] = 0.0;
            state_out[base + n + c * n + i] = 0.0;
        }
        if lid == 0u {
            state_out[base + c] = value;
        }
        storageBarrier();
        workgroupBarrier();
    }
}

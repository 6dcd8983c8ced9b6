// Batched Gaussian log-density log N(r; 0, S) of residuals r with a per-item covariance S,
// dimension 1..4 per batch, by an unrolled per-item Cholesky. CPU twin: src/gauss_logpdf.rs.
//
// resid: count * dim floats; cov: count * dim(dim+1)/2 floats, the lower triangle row by row
// (S00, S10, S11, S20, S21, S22, ...). A covariance that is not positive definite, or any
// non-finite input, gives status != 0 and logpdf 0 instead of a NaN.

struct GaussParams {
    count: u32,
    dim: u32,
    pad0: u32,
    pad1: u32,
}

struct GaussLogPdf {
    logpdf: f32,
    status: u32,
}

@group(0) @binding(0) var<uniform> params: GaussParams;
@group(0) @binding(1) var<storage, read> resid: array<f32>;
@group(0) @binding(2) var<storage, read> cov: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<GaussLogPdf>;

const LN_2PI: f32 = 1.8378770664093453;
const STATUS_NONFINITE: u32 = 16u;

fn is_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7F800000u) != 0x7F800000u;
}

@compute @workgroup_size(64)
fn gauss_logpdf(@builtin(global_invocation_id) gid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * 64u;
    if t >= params.count {
        return;
    }
    let d = params.dim;
    let tri = d * (d + 1u) / 2u;
    var l: array<f32, 10>;
    var z: array<f32, 4>;
    var finite = true;
    for (var k = 0u; k < tri; k++) {
        l[k] = cov[t * tri + k];
        finite = finite && is_finite(l[k]);
    }
    for (var k = 0u; k < d; k++) {
        z[k] = resid[t * d + k];
        finite = finite && is_finite(z[k]);
    }
    if !finite {
        out[t] = GaussLogPdf(0.0, STATUS_NONFINITE);
        return;
    }
    // In-place Cholesky of the packed lower triangle; row i starts at i(i+1)/2.
    var log_det_half = 0.0;
    for (var j = 0u; j < d; j++) {
        let jj = j * (j + 1u) / 2u;
        var s = l[jj + j];
        for (var k = 0u; k < j; k++) {
            s = s - l[jj + k] * l[jj + k];
        }
        if !(s > 0.0) || !is_finite(s) {
            out[t] = GaussLogPdf(0.0, j + 1u);
            return;
        }
        let pivot = sqrt(s);
        l[jj + j] = pivot;
        log_det_half = log_det_half + log(pivot);
        for (var i = j + 1u; i < d; i++) {
            let ii = i * (i + 1u) / 2u;
            var v = l[ii + j];
            for (var k = 0u; k < j; k++) {
                v = v - l[ii + k] * l[jj + k];
            }
            l[ii + j] = v / pivot;
        }
    }
    // Forward substitution L y = r, Mahalanobis distance |y|^2.
    var maha = 0.0;
    for (var i = 0u; i < d; i++) {
        let ii = i * (i + 1u) / 2u;
        var v = z[i];
        for (var k = 0u; k < i; k++) {
            v = v - l[ii + k] * z[k];
        }
        z[i] = v / l[ii + i];
        maha = maha + z[i] * z[i];
    }
    out[t] = GaussLogPdf(-0.5 * (maha + f32(d) * LN_2PI) - log_det_half, 0u);
}

//! Batched Gaussian log-density with per-item covariance: the CPU twin of
//! `wgsl/gauss_logpdf.wgsl`, the same f32 operations in the same order.
//!
//! Tolerance (CPU twin and GPU, both f32, against the f64 reference [`gauss_logpdf_f64`]):
//! |error| <= 1e-4 * (1 + |logpdf|) for covariances with condition number up to 1e4. CPU and
//! GPU differ only through `sqrt`/`log`/division rounding: the same bound holds between them.

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

/// Largest residual dimension the kernel handles.
pub const MAX_DIM: usize = 4;
/// Status of an item whose residual or covariance holds a NaN or an infinity.
pub const STATUS_NONFINITE: u32 = 16;

/// Floats per packed covariance of dimension `dim`.
pub const fn packed_len(dim: usize) -> usize {
    dim * (dim + 1) / 2
}

/// WGSL `GaussParams`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct GaussParams {
    pub count: u32,
    pub dim: u32,
    pub pad0: u32,
    pub pad1: u32,
}

/// WGSL `GaussLogPdf`: one item's result. `status` 0 is success; 1..=4 is the (1-based) pivot at
/// which the covariance stopped being positive definite; [`STATUS_NONFINITE`] flags bad input.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GaussLogPdf {
    pub logpdf: f32,
    pub status: u32,
}

const LN_2PI: f32 = 1.837_877_1;

/// One item, mirroring the WGSL body.
pub fn gauss_logpdf_item(dim: usize, resid: &[f32], cov: &[f32]) -> GaussLogPdf {
    let tri = packed_len(dim);
    let mut l = [0f32; 10];
    let mut z = [0f32; MAX_DIM];
    l[..tri].copy_from_slice(&cov[..tri]);
    z[..dim].copy_from_slice(&resid[..dim]);
    if !l[..tri].iter().chain(&z[..dim]).all(|v| v.is_finite()) {
        return GaussLogPdf { logpdf: 0.0, status: STATUS_NONFINITE };
    }
    let mut log_det_half = 0f32;
    for j in 0..dim {
        let jj = j * (j + 1) / 2;
        let mut s = l[jj + j];
        for k in 0..j {
            s -= l[jj + k] * l[jj + k];
        }
        if !(s.is_finite() && s > 0.0) {
            return GaussLogPdf { logpdf: 0.0, status: j as u32 + 1 };
        }
        let pivot = s.sqrt();
        l[jj + j] = pivot;
        log_det_half += pivot.ln();
        for i in j + 1..dim {
            let ii = i * (i + 1) / 2;
            let mut v = l[ii + j];
            for k in 0..j {
                v -= l[ii + k] * l[jj + k];
            }
            l[ii + j] = v / pivot;
        }
    }
    let mut maha = 0f32;
    for i in 0..dim {
        let ii = i * (i + 1) / 2;
        let mut v = z[i];
        for k in 0..i {
            v -= l[ii + k] * z[k];
        }
        z[i] = v / l[ii + i];
        maha += z[i] * z[i];
    }
    GaussLogPdf { logpdf: -0.5 * (maha + dim as f32 * LN_2PI) - log_det_half, status: 0 }
}

/// Twin of the `gauss_logpdf` entry point over the same index space.
pub fn gauss_logpdf_cpu(dim: usize, resid: &[f32], cov: &[f32], out: &mut [GaussLogPdf]) {
    let tri = packed_len(dim);
    out.par_iter_mut().enumerate().for_each(|(t, o)| {
        *o = gauss_logpdf_item(dim, &resid[t * dim..][..dim], &cov[t * tri..][..tri]);
    });
}

/// f64 reference (a plain Cholesky), `None` when the covariance is not positive definite.
pub fn gauss_logpdf_f64(dim: usize, resid: &[f64], cov: &[f64]) -> Option<f64> {
    let mut l = [[0f64; MAX_DIM]; MAX_DIM];
    let at = |i: usize, j: usize| cov[i * (i + 1) / 2 + j];
    for j in 0..dim {
        let s = at(j, j) - (0..j).map(|k| l[j][k] * l[j][k]).sum::<f64>();
        if s <= 0.0 {
            return None;
        }
        l[j][j] = s.sqrt();
        for i in j + 1..dim {
            l[i][j] = (at(i, j) - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>()) / l[j][j];
        }
    }
    let mut y = [0f64; MAX_DIM];
    let mut maha = 0.0;
    for i in 0..dim {
        y[i] = (resid[i] - (0..i).map(|k| l[i][k] * y[k]).sum::<f64>()) / l[i][i];
        maha += y[i] * y[i];
    }
    let log_det: f64 = (0..dim).map(|i| 2.0 * l[i][i].ln()).sum();
    Some(-0.5 * (maha + log_det + dim as f64 * (2.0 * std::f64::consts::PI).ln()))
}

use bel_kernels::GAUSS_LOGPDF;
use bel_kernels::gauss_logpdf::{GaussLogPdf, GaussParams, MAX_DIM, STATUS_NONFINITE, gauss_logpdf_cpu, packed_len};

use crate::runtime::{Engine, Result, invalid};

/// Why an item's density could not be evaluated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GaussFailure {
    /// The covariance is not positive definite: the Cholesky pivot at this 0-based index.
    NotPositiveDefinite { pivot: usize },
    /// A residual or covariance entry is NaN or infinite.
    NonFinite,
}

impl GaussFailure {
    /// The failure an item's status code stands for; `None` for success.
    pub fn from_status(status: u32) -> Option<GaussFailure> {
        match status {
            0 => None,
            STATUS_NONFINITE => Some(GaussFailure::NonFinite),
            s => Some(GaussFailure::NotPositiveDefinite { pivot: s as usize - 1 }),
        }
    }
}

impl Engine {
    /// log N(r_i; 0, S_i) for a batch of residuals of dimension `dim` (1..=4) with per-item
    /// covariances packed as lower triangles row by row. Items whose covariance is not positive
    /// definite get a status (see [`GaussFailure::from_status`]), never a NaN.
    pub fn gauss_logpdf(&self, dim: usize, resid: &[f32], cov: &[f32]) -> Result<Vec<GaussLogPdf>> {
        if !(1..=MAX_DIM).contains(&dim) {
            return Err(invalid(format!("Gaussian dimension {dim} is outside 1..={MAX_DIM}")));
        }
        let tri = packed_len(dim);
        if !resid.len().is_multiple_of(dim) || cov.len() != resid.len() / dim * tri {
            return Err(invalid(format!(
                "{} residual floats and {} covariance floats do not make whole items of dimension {dim}",
                resid.len(),
                cov.len()
            )));
        }
        let n = resid.len() / dim;
        let cpu = |()| {
            let mut out = vec![GaussLogPdf::default(); n];
            gauss_logpdf_cpu(dim, resid, cov, &mut out);
            Ok(out)
        };
        self.run((), cpu, |gpu, ()| {
            gpu.items(&GAUSS_LOGPDF, "gauss_logpdf", n)
                .per_item(1, resid, dim)
                .per_item(2, cov, tri)
                .output::<GaussLogPdf>(3, 1)
                .run(
                    |s, e| GaussParams { count: (e - s) as u32, dim: dim as u32, pad0: 0, pad1: 0 },
                    |_, m| (m as u32).div_ceil(64),
                )
        })
    }
}

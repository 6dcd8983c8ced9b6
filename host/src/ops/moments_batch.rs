//! The batch types of [`Engine::softmax_moments`](crate::Engine::softmax_moments): inputs as
//! the kernel binds them, results flat per component (they live with their kernel, and the
//! quadrature algorithms build them).

pub use bel_kernels::moments::MomentsComponent;
use bel_kernels::moments::{OUT_COV, OUT_MEAN, OUT_STRIDE, STATUS_NONPOSITIVE, packed_len};

/// Mixture components, each a Gaussian times the softmax probability of an observed class.
#[derive(Clone, Copy, Debug)]
pub struct SoftmaxBatch<'a> {
    /// Gaussian dimension, 1..=8.
    pub dim: usize,
    /// Softmax classes, 1..=16.
    pub classes: usize,
    /// Means, `count * dim`.
    pub means: &'a [f32],
    /// Lower Cholesky factors packed row by row (L00, L10, L11, L20, ...), `count * dim(dim+1)/2`.
    pub chols: &'a [f32],
    /// Each component's softmax family and observed class.
    pub components: &'a [MomentsComponent],
    /// Softmax families, each W (classes x dim, row-major) then b (classes).
    pub families: &'a [f32],
}

/// Why a component's moments could not be computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MomentsFailure {
    /// An intermediate or result overflowed f32 (e.g. huge logits or scales).
    NonFinite,
    /// The rule's signed weights gave Z <= 0 (see [`Rule::Stroud5`](crate::quadrature::Rule::Stroud5)).
    NonPositive,
}

impl MomentsFailure {
    /// The failure a status code stands for; `None` for success.
    pub fn from_status(status: u32) -> Option<MomentsFailure> {
        match status {
            0 => None,
            STATUS_NONPOSITIVE => Some(MomentsFailure::NonPositive),
            _ => Some(MomentsFailure::NonFinite),
        }
    }
}

/// The tilted moments of a batch, flat: component c's values at `c`, `c * dim`, `c * tri`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TiltedBatch {
    pub dim: usize,
    /// log E[softmax_k(W x + b)] under each component's Gaussian.
    pub log_z: Vec<f32>,
    /// 0, or a code for [`MomentsFailure::from_status`] (then the component's values are 0).
    pub status: Vec<u32>,
    /// Tilted means, `count * dim`.
    pub means: Vec<f32>,
    /// Tilted covariances, packed lower triangles row by row, `count * dim(dim+1)/2`.
    pub covs: Vec<f32>,
}

impl TiltedBatch {
    pub fn len(&self) -> usize {
        self.log_z.len()
    }
    pub fn is_empty(&self) -> bool {
        self.log_z.is_empty()
    }
    pub fn mean(&self, c: usize) -> &[f32] {
        &self.means[c * self.dim..][..self.dim]
    }
    /// Component c's covariance as a full d x d row-major matrix.
    pub fn cov(&self, c: usize) -> Vec<f32> {
        let (d, tri) = (self.dim, packed_len(self.dim));
        let p = &self.covs[c * tri..][..tri];
        let mut full = vec![0f32; d * d];
        for i in 0..d {
            for j in 0..=i {
                full[i * d + j] = p[i * (i + 1) / 2 + j];
                full[j * d + i] = p[i * (i + 1) / 2 + j];
            }
        }
        full
    }
    pub fn failure(&self, c: usize) -> Option<MomentsFailure> {
        MomentsFailure::from_status(self.status[c])
    }

    pub(crate) fn from_raw(dim: usize, raw: &[f32]) -> TiltedBatch {
        let tri = packed_len(dim);
        let n = raw.len() / OUT_STRIDE;
        let mut b = TiltedBatch {
            dim,
            log_z: Vec::with_capacity(n),
            status: Vec::with_capacity(n),
            means: Vec::with_capacity(n * dim),
            covs: Vec::with_capacity(n * tri),
        };
        for o in raw.chunks_exact(OUT_STRIDE) {
            b.log_z.push(o[0]);
            b.status.push(o[1] as u32);
            b.means.extend_from_slice(&o[OUT_MEAN..OUT_MEAN + dim]);
            b.covs.extend_from_slice(&o[OUT_COV..OUT_COV + tri]);
        }
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bel_kernels::moments::STATUS_NONFINITE;

    #[test]
    fn quadrature_status_codes_map_to_failures() {
        assert_eq!(MomentsFailure::from_status(0), None);
        assert_eq!(MomentsFailure::from_status(STATUS_NONFINITE), Some(MomentsFailure::NonFinite));
        assert_eq!(MomentsFailure::from_status(STATUS_NONPOSITIVE), Some(MomentsFailure::NonPositive));
    }
}

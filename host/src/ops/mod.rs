//! Kernel operations on an [`Engine`](crate::Engine): slices in, vectors out, the same result
//! (within each kernel's documented tolerance) on either backend.

mod closest;
mod fastslam;
mod gauss;
mod geodesic;
mod loopy_bp;
mod moments;
mod resample;
mod rng;
mod table_ops;
mod weights;

pub use bel_kernels::gauss_logpdf::GaussLogPdf;
pub use bel_kernels::logsumexp::LseState;
pub use bel_kernels::resample::Scheme;
pub use gauss::GaussFailure;
pub use weights::Normalized;

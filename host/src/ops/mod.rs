//! Kernel operations on an [`Engine`](crate::Engine): slices in, vectors out, the same result
//! (within each kernel's documented tolerance) on either backend.

mod beam_pass;
mod closest;
mod fastslam;
mod gauss;
mod geodesic;
mod kalman;
mod loopy_bp;
mod moments;
mod moments_batch;
mod part_cost;
mod resample;
mod rng;
mod segment_assign;
mod table_ops;
mod weights;

pub use bel_kernels::gauss_logpdf::GaussLogPdf;
pub use bel_kernels::logsumexp::LseState;
pub use bel_kernels::resample::Scheme;
pub use gauss::GaussFailure;
pub use kalman::{KalmanBatch, KalmanOut};
pub use loopy_bp::BpProblem;
pub use moments::QuadratureRule;
pub use moments_batch::{MomentsComponent, MomentsFailure, SoftmaxBatch, TiltedBatch};
pub use weights::Normalized;

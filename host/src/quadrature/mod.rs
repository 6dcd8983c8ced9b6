//! Numerical integration against Gaussians, for the hybrid approximations: the product of a
//! Gaussian and a non-Gaussian factor (a softmax CPD of a discrete child with continuous parents,
//! or a nonlinear CPD `y = f(x) + noise`) is replaced by the Gaussian with the same moments, and
//! those moments are integrals against N(mu, Sigma) that no closed form gives.
//!
//! [`rules`] holds quadrature rules for the standard normal N(0, I_d) with a stated polynomial
//! degree; [`moments`] maps them through `x = mu + L z` and computes tilted and joint moments in
//! f64 from closures. The batched f32 kernel for softmax factors over many mixture components is
//! [`Engine::softmax_moments`](crate::Engine::softmax_moments).

pub mod bench;
pub mod moments;
pub mod rules;

pub use bench::{SyntheticBatch, Throughput, bench_points};
pub use moments::{Gaussian, JointGaussian, Tilted, nonlinear_joint, softmax_log_prob, tilt, tilt_log, tilt_log_with};
pub use rules::{MAX_SMOLYAK_LEVEL, Rule, gauss_hermite};

//! Planar SLAM: data streams (Victoria Park, a simulator), the EKF-SLAM baseline, FastSLAM 1.0
//! and 2.0 with unknown data association on the runtime's kernels, and accuracy metrics.

pub mod data;
pub mod ekf;
pub mod export;
pub mod fastslam;
pub mod filter;
pub mod gaussian;
pub mod joint;
pub mod map;
pub mod metrics;
pub mod run;
pub mod sim;
pub mod source;
pub mod tjtf;
pub mod victoria;
pub mod worlds;

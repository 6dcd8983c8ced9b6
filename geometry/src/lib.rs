//! bel's geometry: planar rigid motions and point-set alignment now; meshes, BVH (obvhs),
//! closest points and geodesics come with mesh registration.

pub mod angle;
pub mod rigid2;

pub use rigid2::{Alignment2, Rigid2, align_rigid_2d};

//! bel's geometry: planar rigid motions and point-set alignment; triangle meshes, their file
//! formats (PLY, OBJ, OFF, STL) and point sets (CSV); a flat, GPU-ready BVH (built with obvhs) with
//! closest-point queries; farthest-point sampling; and geodesic distances by Dijkstra on the edge
//! graph and by the heat method (faer sparse Cholesky), the pieces mesh registration needs; and
//! Coherent Point Drift (rigid and non-rigid) to register point sets and mesh vertex sets;
//! point clouds without faces as surfaces (neighbour graph, areas, boundary; kiddo's k-d tree).

pub mod angle;
pub mod bvh;
pub mod closest;
pub mod cloud;
pub mod cpd;
pub mod error;
pub mod geodesic;
pub mod io;
pub mod laplacian;
pub mod mesh;
pub mod obj;
pub mod off;
pub mod ply;
pub mod points;
pub mod procrustes;
pub mod rigid2;
pub mod sampling;
pub mod stl;
pub mod vector_state;

pub use bvh::{BvhNode, BvhTriangle, MeshBvh};
pub use closest::{ClosestPoint, closest_point_brute_force, closest_point_on_triangle};
pub use error::GeometryError;
pub use geodesic::{EdgeGraph, HeatGeodesics};
pub use io::{read_mesh, write_mesh};
pub use mesh::TriMesh;
pub use rigid2::{Alignment2, Rigid2, align_rigid_2d};

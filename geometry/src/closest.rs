//! Closest point on a mesh: the BVH traversal and point-triangle test of
//! `bel_kernels::closest_point` (depth-first, the nearer child first, pruned by box distance;
//! Ericson's exact point-triangle test), the CPU twin of the WGSL kernel, so the CPU answers here
//! are the GPU's to f32 rounding.

use bel_kernels::closest_point::{ClosestHit, STACK, closest, closest_on_triangle};
use glam::{Vec3, Vec3A};
use rayon::prelude::*;

use crate::bvh::MeshBvh;
use crate::error::{GeometryError, Result};
use crate::mesh::TriMesh;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosestPoint {
    /// Face index in the source mesh.
    pub face: u32,
    pub point: Vec3,
    pub dist_sq: f32,
}

impl From<ClosestHit> for ClosestPoint {
    fn from(h: ClosestHit) -> Self {
        ClosestPoint { face: h.face, point: Vec3::from(h.point), dist_sq: h.dist_sq }
    }
}

/// The point of triangle `abc` nearest `p` (Ericson, Real-Time Collision Detection, 5.1.5):
/// Voronoi regions of the vertices, then the edges, then the interior, so each case needs only
/// dot products. Zero-area triangles fall back to their edges instead of dividing by zero.
pub fn closest_point_on_triangle(p: Vec3A, a: Vec3A, b: Vec3A, c: Vec3A) -> Vec3A {
    Vec3A::from(closest_on_triangle(p.to_array(), a.to_array(), b.to_array(), c.to_array()))
}

fn finite_query(i: usize, p: Vec3) -> Result<Vec3A> {
    if p.is_finite() { Ok(p.into()) } else { Err(GeometryError::Invalid(format!("query point {i} is not finite"))) }
}

impl MeshBvh {
    pub fn closest_point(&self, p: Vec3) -> Result<ClosestPoint> {
        finite_query(0, p)?;
        self.check_depth()?;
        Ok(closest(&self.nodes, &self.triangles, p.to_array()).into())
    }

    /// One query per point, in parallel.
    pub fn closest_points(&self, points: &[Vec3]) -> Result<Vec<ClosestPoint>> {
        for (i, &p) in points.iter().enumerate() {
            finite_query(i, p)?;
        }
        self.check_depth()?;
        Ok(points.par_iter().map(|p| closest(&self.nodes, &self.triangles, p.to_array()).into()).collect())
    }

    /// The traversal's stack holds at most one node per level plus one.
    pub fn check_depth(&self) -> Result<()> {
        let depth = self.depth();
        if depth >= STACK {
            return Err(GeometryError::Invalid(format!(
                "the BVH is {depth} levels deep; the closest-point traversal holds {} at most",
                STACK - 1
            )));
        }
        Ok(())
    }
}

/// The reference answer: every triangle tested. Use for checks, not for work.
pub fn closest_point_brute_force(mesh: &TriMesh, p: Vec3) -> Result<ClosestPoint> {
    mesh.check()?;
    let pa = finite_query(0, p)?;
    let mut best: Option<ClosestPoint> = None;
    for f in 0..mesh.faces.len() {
        let [a, b, c] = mesh.corners(f).map(Vec3A::from);
        let q = closest_point_on_triangle(pa, a, b, c);
        let d = q.distance_squared(pa);
        if best.is_none_or(|b| d < b.dist_sq) {
            best = Some(ClosestPoint { face: f as u32, point: q.into(), dist_sq: d });
        }
    }
    best.ok_or(GeometryError::Empty("faces to search"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ply;

    #[test]
    fn triangle_regions_match_dense_sampling() {
        let mut rng = bel_kernels::philox::Sequence::new(7);
        for _ in 0..200 {
            let mut r = || Vec3A::new(rng.uniform() as f32, rng.uniform() as f32, rng.uniform() as f32) * 2.0 - 1.0;
            let (a, b, c, p) = (r(), r(), r(), r() * 2.0);
            let d = closest_point_on_triangle(p, a, b, c).distance_squared(p);
            let mut sampled = f32::INFINITY;
            let n = 60;
            for i in 0..=n {
                for j in 0..=n - i {
                    let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
                    sampled = sampled.min((a + (b - a) * u + (c - a) * v).distance_squared(p));
                }
            }
            assert!(d <= sampled + 1e-6, "exact {d} above sampled {sampled}");
            assert!(sampled - d < 0.05, "exact {d} far below sampled {sampled}");
        }
        let on_line = closest_point_on_triangle(Vec3A::new(0.5, 1.0, 0.0), Vec3A::ZERO, Vec3A::X, 2.0 * Vec3A::X);
        assert!(on_line.abs_diff_eq(Vec3A::new(0.5, 0.0, 0.0), 1e-6));
    }

    #[test]
    fn bvh_matches_brute_force_on_the_finger() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/registration/meshes/finger/finger0.ply");
        let mesh = ply::read(path).unwrap();
        let bvh = MeshBvh::build(&mesh).unwrap();
        let (lo, hi) = bvh.bounds();
        let ext = hi - lo;
        let mut rng = bel_kernels::philox::Sequence::new(42);
        let queries: Vec<Vec3> = (0..2000)
            .map(|_| {
                lo - 0.25 * ext
                    + Vec3::new(rng.uniform() as f32, rng.uniform() as f32, rng.uniform() as f32) * 1.5 * ext
            })
            .chain(mesh.vertices.iter().step_by(10).copied())
            .collect();
        let fast = bvh.closest_points(&queries).unwrap();
        let mut worst = 0f32;
        for (q, hit) in queries.iter().zip(&fast) {
            let slow = closest_point_brute_force(&mesh, *q).unwrap();
            let (a, b) = (hit.dist_sq.sqrt(), slow.dist_sq.sqrt());
            worst = worst.max((a - b).abs());
            assert!((a - b).abs() <= 1e-6 * b.max(1.0), "{q}: bvh {a} brute {b}");
            let [x, y, z] = mesh.corners(hit.face as usize).map(Vec3A::from);
            let again = closest_point_on_triangle((*q).into(), x, y, z);
            assert!(Vec3::from(again).abs_diff_eq(hit.point, 1e-6));
        }
        println!(
            "closest points: {} queries, {} nodes, depth {}, worst |bvh - brute| distance {worst:e}",
            queries.len(),
            bvh.nodes().len(),
            bvh.depth()
        );
        assert!(bvh.closest_point(Vec3::NAN).is_err());
        let far = bvh.closest_point(Vec3::splat(f32::MAX)).unwrap();
        assert!(far.dist_sq == f32::INFINITY && (far.face as usize) < mesh.faces.len());
    }
}

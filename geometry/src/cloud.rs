//! A surface known only by its points (a scan without faces): the symmetric k-nearest-neighbour
//! graph stands in for the mesh's edges, so geodesic distances run along it
//! ([`PointCloud::graph`]); each point's share of the area is estimated from the distance to its
//! k-th neighbour ([`PointCloud::areas`]); a point whose neighbours leave a wide angular gap
//! around it in its tangent plane is on the boundary ([`PointCloud::boundary`]); and the nearest
//! point to a query comes from the same k-d tree (kiddo's immutable tree, which keeps coincident
//! points apart). The tangent plane is the neighbourhood's principal plane (faer's symmetric
//! eigendecomposition of its 3 x 3 covariance).

use std::num::NonZero;

use glam::Vec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::error::{GeometryError, Result};
use crate::geodesic::EdgeGraph;
use crate::mesh::VertexAdjacency;

/// Neighbours per point: enough for the graph of an evenly sampled surface to be connected,
/// few enough for its paths to stay on the surface.
pub const NEIGHBOURS: usize = 8;

/// Neighbours the boundary test looks at: more than the graph's, so that an interior point of
/// an unevenly sampled surface (dense along one direction) still has neighbours all round.
const BOUNDARY_NEIGHBOURS: usize = 16;

/// A point is on the boundary when the widest angle between consecutive neighbours around it
/// exceeds this: half a turn on a straight edge, well under a quarter inside. On the closed
/// finger scan (2,046 points) a gap of three eighths of a turn calls 49 points boundary, this 18.
const BOUNDARY_GAP: f64 = 0.95 * std::f64::consts::PI;

pub struct PointCloud<'a> {
    points: &'a [Vec3],
    tree: ImmutableKdTree<f64, 3>,
    /// Each point's `NEIGHBOURS` nearest other points, nearest first.
    near: Vec<Vec<u32>>,
}

impl<'a> PointCloud<'a> {
    /// Errors on a coordinate that is not finite and on fewer than `NEIGHBOURS + 1` points.
    pub fn new(points: &'a [Vec3]) -> Result<Self> {
        if let Some(i) = points.iter().position(|p| !p.is_finite()) {
            return Err(GeometryError::NonFiniteVertex(i));
        }
        if points.len() <= NEIGHBOURS {
            return Err(GeometryError::Invalid(format!(
                "a point cloud of {} points: a surface without faces needs more than {NEIGHBOURS}",
                points.len()
            )));
        }
        let coords: Vec<[f64; 3]> = points.iter().map(|p| p.as_dvec3().to_array()).collect();
        let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&coords);
        let want = NonZero::new(NEIGHBOURS + 1).expect("NEIGHBOURS + 1 > 0");
        let near = coords
            .par_iter()
            .enumerate()
            .map(|(i, q)| {
                let mut found = tree.nearest_n::<SquaredEuclidean>(q, want);
                found.sort_by(|a, b| a.distance.total_cmp(&b.distance).then(a.item.cmp(&b.item)));
                found.iter().map(|n| n.item as u32).filter(|&j| j as usize != i).take(NEIGHBOURS).collect()
            })
            .collect();
        Ok(PointCloud { points, tree, near })
    }

    /// The nearest other points of point `i`, nearest first.
    pub fn neighbours(&self, i: usize) -> &[u32] {
        &self.near[i]
    }

    /// The mutual neighbour graph: an edge where each point is among the other's nearest (and
    /// from every point to its nearest, so that none is cut off), as long as its straight line.
    /// Mutual neighbours keep paths on the surface where a bent shape brings two sheets close
    /// (the inside of a bent finger): there one point's nearest may lie across the fold, but
    /// rarely both ways.
    pub fn graph(&self) -> EdgeGraph {
        let mut pairs: Vec<[u32; 2]> = self
            .near
            .iter()
            .enumerate()
            .flat_map(|(i, near)| near.iter().enumerate().map(move |(rank, &j)| (i as u32, rank, j)))
            .filter(|&(i, rank, j)| rank == 0 || self.near[j as usize].contains(&i))
            .map(|(i, _, j)| [i.min(j), i.max(j)])
            .collect();
        pairs.sort_unstable();
        pairs.dedup();
        EdgeGraph::with_lengths(VertexAdjacency::from_pairs(self.points.len(), &pairs), self.points)
    }

    /// Each point's share of the surface: the disc out to its farthest neighbour holds
    /// `NEIGHBOURS` points' shares, so a share is `pi r^2 / NEIGHBOURS`.
    pub fn areas(&self) -> Vec<f64> {
        self.near
            .iter()
            .enumerate()
            .map(|(i, near)| {
                let r = near.last().map_or(0.0, |&j| f64::from(self.points[i].distance(self.points[j as usize])));
                std::f64::consts::PI * r * r / NEIGHBOURS as f64
            })
            .collect()
    }

    /// Points on the surface's boundary, ascending: those whose `BOUNDARY_NEIGHBOURS` nearest,
    /// seen in the neighbourhood's tangent plane, leave a gap wider than `BOUNDARY_GAP`.
    pub fn boundary(&self) -> Vec<u32> {
        let want = NonZero::new(BOUNDARY_NEIGHBOURS + 1).expect("BOUNDARY_NEIGHBOURS + 1 > 0");
        let flags: Vec<bool> = (0..self.points.len())
            .into_par_iter()
            .map(|i| {
                let p = self.points[i].as_dvec3();
                let near: Vec<glam::DVec3> = self
                    .tree
                    .nearest_n::<SquaredEuclidean>(&p.to_array(), want)
                    .iter()
                    .filter(|n| n.item as usize != i)
                    .map(|n| self.points[n.item as usize].as_dvec3() - p)
                    .collect();
                let Some((u, v)) = tangent_plane(&near) else { return false };
                let mut angles: Vec<f64> =
                    near.iter().filter(|d| d.length_squared() > 0.0).map(|d| d.dot(v).atan2(d.dot(u))).collect();
                if angles.len() < 3 {
                    return false;
                }
                angles.sort_by(f64::total_cmp);
                let wrap = angles[0] + std::f64::consts::TAU - angles[angles.len() - 1];
                angles.windows(2).map(|w| w[1] - w[0]).fold(wrap, f64::max) > BOUNDARY_GAP
            })
            .collect();
        (0..self.points.len() as u32).filter(|&i| flags[i as usize]).collect()
    }

    /// The nearest point to each query and its distance. Errors on a query that is not finite.
    pub fn nearest(&self, queries: &[Vec3]) -> Result<Vec<(u32, f32)>> {
        if let Some(i) = queries.iter().position(|q| !q.is_finite()) {
            return Err(GeometryError::Invalid(format!("query point {i} is not finite")));
        }
        Ok(queries
            .par_iter()
            .map(|q| {
                let n = self.tree.nearest_one::<SquaredEuclidean>(&q.as_dvec3().to_array());
                (n.item as u32, n.distance.sqrt() as f32)
            })
            .collect())
    }
}

/// Two unit vectors spanning the principal plane of the offsets `d` (the eigenvectors of their
/// second moments with the two largest eigenvalues); `None` when they are degenerate.
fn tangent_plane(d: &[glam::DVec3]) -> Option<(glam::DVec3, glam::DVec3)> {
    let m = faer::Mat::<f64>::from_fn(3, 3, |r, c| d.iter().map(|x| x[r] * x[c]).sum::<f64>());
    let eigen = m.self_adjoint_eigen(faer::Side::Lower).ok()?;
    let col = |k: usize| glam::DVec3::new(eigen.U()[(0, k)], eigen.U()[(1, k)], eigen.U()[(2, k)]);
    // Eigenvalues ascend: the last two span the plane.
    let (u, v) = (col(2), col(1));
    (u.is_finite() && v.is_finite() && eigen.S()[1] > 0.0).then_some((u, v))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::grid_plane;

    /// On an evenly sampled square the graph's geodesics are within a few percent of the
    /// plane's straight lines, the areas add up to the square's, and the boundary is the
    /// square's rim.
    #[test]
    fn a_sampled_square_has_its_distances_area_and_rim() {
        let g = grid_plane(30, 30, 1.0 / 30.0);
        let cloud = PointCloud::new(&g.vertices).unwrap();
        let d = cloud.graph().distances(&[0]).unwrap();
        for (v, p) in g.vertices.iter().enumerate() {
            let straight = f64::from(p.distance(g.vertices[0]));
            assert!(d[v] >= straight * (1.0 - 1e-6) && d[v] <= 1.09 * straight + 1e-9, "{v}: {} vs {straight}", d[v]);
        }
        let area: f64 = cloud.areas().iter().sum();
        assert!((area - 1.0).abs() < 0.3, "area {area}");
        let rim = g.boundary_vertices();
        let found = cloud.boundary();
        let hits = found.iter().filter(|v| rim.contains(v)).count();
        assert!(hits as f64 >= 0.9 * rim.len() as f64, "{hits} of {} rim points", rim.len());
        assert!(found.len() - hits <= rim.len() / 10, "{} interior points called boundary", found.len() - hits);
        let near = cloud.nearest(&[Vec3::new(0.51, 0.49, 0.1)]).unwrap();
        let p = g.vertices[near[0].0 as usize];
        assert!((p - Vec3::new(0.5, 0.5, 0.0)).length() < 0.03, "{p}");
        assert!(cloud.nearest(&[Vec3::NAN]).is_err());
    }

    #[test]
    fn too_few_or_bad_points_are_refused_and_coincident_points_are_kept_apart() {
        assert!(PointCloud::new(&[Vec3::ZERO; 5]).is_err());
        let mut pts = grid_plane(5, 5, 0.1).vertices;
        pts[3].x = f32::INFINITY;
        assert!(matches!(PointCloud::new(&pts), Err(GeometryError::NonFiniteVertex(3))));
        // Forty copies of one point: each is its own vertex with neighbours, none itself.
        let same = vec![Vec3::ONE; 40];
        let cloud = PointCloud::new(&same).unwrap();
        for i in 0..40 {
            assert_eq!(cloud.neighbours(i).len(), NEIGHBOURS);
            assert!(!cloud.neighbours(i).contains(&(i as u32)));
        }
    }
}

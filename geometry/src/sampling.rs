//! Farthest-point sampling of mesh vertices: each new sample is the vertex farthest from all
//! samples so far, which spreads samples evenly (a 2-approximation of the k-center cover) and
//! gives registration well-separated landmarks. Deterministic: a fixed start vertex, and ties go
//! to the lowest vertex index.

use crate::error::{GeometryError, Result};
use crate::geodesic::EdgeGraph;
use crate::mesh::TriMesh;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Metric {
    /// Straight-line distance between vertices.
    Euclidean,
    /// Shortest path along mesh edges (Dijkstra), which respects the surface: two sides of a
    /// thin part are far apart.
    Geodesic,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// Chosen vertices in the order picked; `vertices[0]` is the start.
    pub vertices: Vec<u32>,
    /// `radii[i]`: distance of `vertices[i]` to the samples before it when it was picked (the
    /// covering radius so far); infinite for the start.
    pub radii: Vec<f64>,
}

/// `count` vertices (at most the vertex count). Vertices unreachable from the samples (geodesic
/// metric, another component) are at infinite distance and are therefore picked first.
pub fn farthest_point_sampling(mesh: &TriMesh, count: usize, start: u32, metric: Metric) -> Result<Sample> {
    mesh.check()?;
    match metric {
        Metric::Geodesic => farthest_point_sampling_on(&EdgeGraph::new(mesh)?, count, start),
        Metric::Euclidean => farthest(mesh.vertices.len(), count, start, |next, dist| {
            let p = mesh.vertices[next as usize].as_dvec3();
            for (d, v) in dist.iter_mut().zip(&mesh.vertices) {
                *d = d.min(p.distance(v.as_dvec3()));
            }
        }),
    }
}

/// [`farthest_point_sampling`] with the geodesic metric of any edge graph (a mesh's, or a point
/// cloud's neighbour graph: [`crate::cloud::neighbour_graph`]).
pub fn farthest_point_sampling_on(graph: &EdgeGraph, count: usize, start: u32) -> Result<Sample> {
    farthest(graph.vertex_count(), count, start, |next, dist| graph.relax_from(next, dist))
}

/// The sampling loop over `n` points, `relax(next, dist)` lowering `dist` to the distances from
/// the new sample `next`.
fn farthest(n: usize, count: usize, start: u32, mut relax: impl FnMut(u32, &mut [f64])) -> Result<Sample> {
    if start as usize >= n {
        return Err(GeometryError::VertexIndex { index: start, vertices: n });
    }
    if count > n {
        return Err(GeometryError::Invalid(format!("cannot sample {count} of {n} vertices")));
    }
    let mut dist = vec![f64::INFINITY; n];
    let mut sample = Sample { vertices: Vec::with_capacity(count), radii: Vec::with_capacity(count) };
    if count == 0 {
        return Ok(sample);
    }
    let mut next = start;
    let mut radius = f64::INFINITY;
    loop {
        sample.vertices.push(next);
        sample.radii.push(radius);
        dist[next as usize] = 0.0;
        if sample.vertices.len() == count {
            return Ok(sample);
        }
        relax(next, &mut dist);
        // First maximum wins, so ties resolve to the lowest index.
        let (best, &d) =
            dist.iter().enumerate().fold((0, &f64::NEG_INFINITY), |acc, x| if x.1 > acc.1 { x } else { acc });
        if d <= 0.0 {
            // Every remaining vertex coincides with a sample; keep the order deterministic.
            let taken: std::collections::HashSet<u32> = sample.vertices.iter().copied().collect();
            for v in (0..n as u32).filter(|v| !taken.contains(v)).take(count - sample.vertices.len()) {
                sample.vertices.push(v);
                sample.radii.push(0.0);
            }
            return Ok(sample);
        }
        next = best as u32;
        radius = d;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::grid_plane;

    #[test]
    fn grid_corners_come_first_and_runs_repeat() {
        let g = grid_plane(10, 10, 0.1);
        let s = farthest_point_sampling(&g, 4, 0, Metric::Euclidean).unwrap();
        // Start at (0,0): the farthest is (1,1), then (1,0) and (0,1) (lowest index first).
        assert_eq!(s.vertices, vec![0, 120, 10, 110]);
        assert!((s.radii[1] - 2f64.sqrt()).abs() < 1e-6);
        let geo = farthest_point_sampling(&g, 30, 5, Metric::Geodesic).unwrap();
        assert_eq!(geo, farthest_point_sampling(&g, 30, 5, Metric::Geodesic).unwrap());
        assert!(geo.radii.windows(2).all(|w| w[1] <= w[0] + 1e-12), "radii shrink");
        let mut uniq = geo.vertices.clone();
        uniq.sort_unstable();
        uniq.dedup();
        assert_eq!(uniq.len(), 30);
        assert_eq!(farthest_point_sampling(&g, 121, 0, Metric::Euclidean).unwrap().vertices.len(), 121);
        assert!(farthest_point_sampling(&g, 122, 0, Metric::Euclidean).is_err());
        assert!(farthest_point_sampling(&g, 2, 500, Metric::Euclidean).is_err());
    }
}

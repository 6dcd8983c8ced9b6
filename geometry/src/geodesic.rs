//! Geodesic distances on a triangle mesh, two ways:
//!
//! - [`EdgeGraph`]: Dijkstra along mesh edges. Exact for paths restricted to edges, hence an
//!   upper bound on the true surface distance, by a mesh-dependent factor: ~10% on average on
//!   the data meshes, 17% on average on a regular grid split along one diagonal.
//! - [`HeatGeodesics`]: the heat method (Crane, Weischedel & Wardetzky, "Geodesics in Heat",
//!   TOG 2013): one backward-Euler heat step, normalise the gradient, recover the distance by a
//!   Poisson solve. Both systems are factorised once with faer's sparse Cholesky, so each further
//!   source costs two triangular solves, and many sources share one batched solve.
//!
//! Unreachable vertices (another component, or no face) get `f64::INFINITY`, never NaN.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use faer::linalg::solvers::Solve;
use faer::sparse::Triplet;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::{Mat, Side};
use glam::DVec3;
use rayon::prelude::*;

use crate::error::{GeometryError, Result};
use crate::laplacian::{assemble, corner_cotangents, laplacian_triplets, lumped_mass};
use crate::mesh::{TriMesh, VertexAdjacency};

/// The mesh's edge graph with f64 edge lengths, in the same CSR layout as [`VertexAdjacency`].
#[derive(Clone, Debug)]
pub struct EdgeGraph {
    adjacency: VertexAdjacency,
    weights: Vec<f64>,
}

#[derive(Clone, Copy, PartialEq)]
struct Frontier {
    dist: f64,
    vertex: u32,
}

impl Eq for Frontier {}

impl Ord for Frontier {
    fn cmp(&self, other: &Self) -> Ordering {
        // Reversed: `BinaryHeap` is a max-heap and Dijkstra wants the nearest vertex.
        other.dist.total_cmp(&self.dist).then(other.vertex.cmp(&self.vertex))
    }
}

impl PartialOrd for Frontier {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl EdgeGraph {
    pub fn new(mesh: &TriMesh) -> Result<Self> {
        mesh.check()?;
        Ok(Self::with_lengths(mesh.adjacency(), &mesh.vertices))
    }

    /// `adjacency` over `points` (one per vertex), each edge as long as its straight line.
    pub fn with_lengths(adjacency: VertexAdjacency, points: &[glam::Vec3]) -> Self {
        let weights = (0..adjacency.vertex_count())
            .flat_map(|v| {
                let p = DVec3::from(points[v]);
                adjacency.of(v).iter().map(move |&u| p.distance(DVec3::from(points[u as usize])))
            })
            .collect();
        EdgeGraph { adjacency, weights }
    }

    pub fn vertex_count(&self) -> usize {
        self.adjacency.vertex_count()
    }

    /// The CSR layout: `neighbours()[offsets()[v]..offsets()[v + 1]]` are `v`'s neighbours and
    /// `weights()` the lengths of those edges.
    pub fn offsets(&self) -> &[u32] {
        &self.adjacency.offsets
    }

    pub fn neighbours(&self) -> &[u32] {
        &self.adjacency.neighbours
    }

    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// Errors on no sources and a source out of range.
    pub fn check_sources(&self, sources: &[u32]) -> Result<()> {
        if sources.is_empty() {
            return Err(GeometryError::Empty("source vertices"));
        }
        let n = self.vertex_count();
        match sources.iter().find(|&&s| s as usize >= n) {
            Some(&index) => Err(GeometryError::VertexIndex { index, vertices: n }),
            None => Ok(()),
        }
    }

    /// Distance from each vertex to the nearest of `sources`.
    pub fn distances(&self, sources: &[u32]) -> Result<Vec<f64>> {
        self.check_sources(sources)?;
        let mut dist = vec![f64::INFINITY; self.vertex_count()];
        for &s in sources {
            self.relax_from(s, &mut dist);
        }
        Ok(dist)
    }

    /// Lowers `dist` to the distance from `source` wherever that is smaller. Vertices where the
    /// old value already wins stop the search, so adding one source to a farthest-point sample
    /// costs only the region it claims. Correct because `dist` (distances to other sources) is
    /// 1-Lipschitz along edges. `source` must be in range.
    pub(crate) fn relax_from(&self, source: u32, dist: &mut [f64]) {
        let mut heap = BinaryHeap::new();
        dist[source as usize] = 0.0;
        heap.push(Frontier { dist: 0.0, vertex: source });
        while let Some(Frontier { dist: d, vertex }) = heap.pop() {
            if d > dist[vertex as usize] {
                continue;
            }
            let range =
                self.adjacency.offsets[vertex as usize] as usize..self.adjacency.offsets[vertex as usize + 1] as usize;
            for (&u, &w) in self.adjacency.neighbours[range.clone()].iter().zip(&self.weights[range]) {
                let nd = d + w;
                if nd < dist[u as usize] {
                    dist[u as usize] = nd;
                    heap.push(Frontier { dist: nd, vertex: u });
                }
            }
        }
    }
}

/// Factorised heat-method operators for one mesh.
pub struct HeatGeodesics {
    faces: Vec<[u32; 3]>,
    /// Per face, `N x e_k / (2A)` for the edge opposite corner k: `grad u = sum_k u_k g_k`.
    gradient_basis: Vec<[DVec3; 3]>,
    /// Per face, the edge vectors `p_{k+1} - p_k` (k = 0, 1, 2) used by the divergence.
    edge_vectors: Vec<[DVec3; 3]>,
    cotangents: Vec<[f64; 3]>,
    /// Vertices with no incident area: kept out of the systems (identity rows), reported infinite.
    isolated: Vec<bool>,
    heat: Llt<usize, f64>,
    poisson: Llt<usize, f64>,
    time: f64,
}

impl HeatGeodesics {
    /// Time step `t = max(h^2, (D / 30)^2)`, `h` the mean edge length, `D` the bounding-box
    /// diagonal. `h^2` is the paper's choice; the floor is ours. The backward-Euler heat kernel
    /// decays like `exp(-d / sqrt(t))`, and once it falls below ~1e-13 of its peak the rounding
    /// of the Cholesky solves (amplified by the negative cotangent weights of obtuse triangles)
    /// decides the gradient's direction: on `finger0` (2046 vertices, 14% negative weights)
    /// `t = h^2` returns a field that falls again beyond about a third of the diameter, while `2 h^2`
    /// is already fine. Keeping
    /// `exp(-D / sqrt(t)) >= 1e-13` gives that margin with room to spare.
    pub fn new(mesh: &TriMesh) -> Result<Self> {
        mesh.check()?;
        let h = mesh.mean_edge_length();
        let (lo, hi) = mesh
            .vertices
            .iter()
            .fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), v| (lo.min(v.as_dvec3()), hi.max(v.as_dvec3())));
        let diagonal = if mesh.vertices.is_empty() { 0.0 } else { lo.distance(hi) };
        Self::with_time(mesh, (h * h).max((diagonal / 30.0).powi(2)))
    }

    /// `t = factor * h^2` exactly, without the precision floor of [`new`](Self::new): larger
    /// factors smooth more (robust, less sharp), smaller ones risk the far-field precision loss.
    pub fn with_time_factor(mesh: &TriMesh, factor: f64) -> Result<Self> {
        mesh.check()?;
        let h = mesh.mean_edge_length();
        Self::with_time(mesh, factor * h * h)
    }

    fn with_time(mesh: &TriMesh, time: f64) -> Result<Self> {
        if mesh.faces.is_empty() {
            return Err(GeometryError::Empty("faces for the heat method"));
        }
        if !(time.is_finite() && time > 0.0) {
            return Err(GeometryError::Invalid(format!("heat-method time step must be positive, got {time}")));
        }
        let n = mesh.vertices.len();
        let cotangents = corner_cotangents(mesh);
        let mass = lumped_mass(mesh);
        let isolated: Vec<bool> = mass.iter().map(|&m| m <= 0.0).collect();
        let lap = laplacian_triplets(mesh, &cotangents);
        let total_l: f64 = lap.iter().filter(|t| t.row == t.col).map(|t| t.val).sum();
        let total_m: f64 = mass.iter().sum();
        // The Poisson system is singular (constants); a tiny mass shift makes it definite
        // without moving the solution except along the constant, which is removed afterwards.
        let eps = 1e-10 * total_l / total_m;
        let diag = |scale: f64| {
            mass.iter().enumerate().map(move |(i, &m)| Triplet::new(i, i, if m > 0.0 { scale * m } else { 1.0 }))
        };
        let heat_t: Vec<_> = lap.iter().map(|t| Triplet::new(t.row, t.col, time * t.val)).chain(diag(1.0)).collect();
        let poisson_t: Vec<_> = lap.iter().copied().chain(diag(eps)).collect();
        let heat_m = assemble(n, &heat_t)?;
        let poisson_m = assemble(n, &poisson_t)?;
        // Both matrices share one sparsity pattern, so one symbolic analysis serves both.
        let symbolic = SymbolicLlt::try_new(heat_m.symbolic(), Side::Lower).map_err(|e| {
            GeometryError::Factorisation { which: "heat-method sparsity pattern", why: format!("{e:?}") }
        })?;
        let heat = Llt::try_new_with_symbolic(symbolic.clone(), heat_m.as_ref(), Side::Lower)
            .map_err(|e| GeometryError::Factorisation { which: "heat system M + tL", why: format!("{e:?}") })?;
        let poisson = Llt::try_new_with_symbolic(symbolic, poisson_m.as_ref(), Side::Lower)
            .map_err(|e| GeometryError::Factorisation { which: "Poisson system L + eps M", why: format!("{e:?}") })?;
        crate::vector_state::clear_upper_vector_state();
        let mut gradient_basis = Vec::with_capacity(mesh.faces.len());
        let mut edge_vectors = Vec::with_capacity(mesh.faces.len());
        for f in 0..mesh.faces.len() {
            let p = mesh.corners(f).map(DVec3::from);
            let e = [p[1] - p[0], p[2] - p[1], p[0] - p[2]];
            let normal2a = e[0].cross(p[2] - p[0]);
            let a2 = normal2a.length();
            let basis = if a2 > 0.0 {
                let nrm = normal2a / a2;
                // Edge opposite corner k is e[(k + 1) % 3].
                [0, 1, 2].map(|k| nrm.cross(e[(k + 1) % 3]) / a2)
            } else {
                [DVec3::ZERO; 3]
            };
            gradient_basis.push(basis);
            edge_vectors.push(e);
        }
        Ok(HeatGeodesics {
            faces: mesh.faces.clone(),
            gradient_basis,
            edge_vectors,
            cotangents,
            isolated,
            heat,
            poisson,
            time,
        })
    }

    pub fn time_step(&self) -> f64 {
        self.time
    }

    pub fn vertex_count(&self) -> usize {
        self.isolated.len()
    }

    /// Distance to the nearest of `sources`, from one solve. The unit field it integrates has
    /// kinks where the sources' regions meet, and the Poisson solve smears them: on `finger0`
    /// with 4 sources the field is up to ~9% of its maximum off the minimum of the per-source
    /// fields. When that matters, take the minimum over [`distances_from_each`](Self::distances_from_each).
    pub fn distances(&self, sources: &[u32]) -> Result<Vec<f64>> {
        Ok(self.solve_sets(&[sources])?.pop().unwrap_or_default())
    }

    /// One distance field per source, all from one batched pair of solves.
    pub fn distances_from_each(&self, sources: &[u32]) -> Result<Vec<Vec<f64>>> {
        let sets: Vec<[u32; 1]> = sources.iter().map(|&s| [s]).collect();
        let refs: Vec<&[u32]> = sets.iter().map(|s| s.as_slice()).collect();
        self.solve_sets(&refs)
    }

    /// One distance field per source set (distance to the nearest vertex of the set).
    pub fn solve_sets(&self, sets: &[&[u32]]) -> Result<Vec<Vec<f64>>> {
        let n = self.vertex_count();
        for set in sets {
            if set.is_empty() {
                return Err(GeometryError::Empty("source vertices"));
            }
            if let Some(&index) = set.iter().find(|&&s| s as usize >= n || self.isolated[s as usize]) {
                return Err(if (index as usize) < n {
                    GeometryError::Invalid(format!("source vertex {index} belongs to no face"))
                } else {
                    GeometryError::VertexIndex { index, vertices: n }
                });
            }
        }
        let k = sets.len();
        if k == 0 {
            return Ok(Vec::new());
        }
        let mut rhs = Mat::<f64>::zeros(n, k);
        for (j, set) in sets.iter().enumerate() {
            for &s in *set {
                rhs[(s as usize, j)] = 1.0;
            }
        }
        self.heat.solve_in_place(rhs.as_mut());
        crate::vector_state::clear_upper_vector_state();
        let divs: Vec<Vec<f64>> =
            (0..k).into_par_iter().map(|j| self.divergence_of_direction(rhs.col_as_slice(j))).collect();
        let mut phi = Mat::<f64>::from_fn(n, k, |i, j| -divs[j][i]);
        self.poisson.solve_in_place(phi.as_mut());
        crate::vector_state::clear_upper_vector_state();
        (0..k)
            .into_par_iter()
            .map(|j| {
                let col = phi.col_as_slice(j);
                let live = || col.iter().zip(&self.isolated).filter(|(_, iso)| !**iso).map(|(v, _)| *v);
                let lowest = live().fold(f64::INFINITY, f64::min);
                if !live().all(f64::is_finite) {
                    return Err(GeometryError::Invalid(format!(
                        "heat method produced non-finite distances for source set {j}"
                    )));
                }
                Ok(col
                    .iter()
                    .zip(&self.isolated)
                    .map(|(v, iso)| if *iso { f64::INFINITY } else { v - lowest })
                    .collect())
            })
            .collect()
    }

    /// Integrated divergence at the vertices of X = -grad u / |grad u| (the unit field pointing
    /// away from the sources), by the cotangent formula of the paper's eq. (4).
    fn divergence_of_direction(&self, u: &[f64]) -> Vec<f64> {
        let mut div = vec![0.0; u.len()];
        for (f, face) in self.faces.iter().enumerate() {
            let g = &self.gradient_basis[f];
            let grad = g[0] * u[face[0] as usize] + g[1] * u[face[1] as usize] + g[2] * u[face[2] as usize];
            let len = grad.length();
            if !(len > 0.0 && len.is_finite()) {
                continue;
            }
            let x = -grad / len;
            let e = &self.edge_vectors[f];
            let cot = &self.cotangents[f];
            for c in 0..3 {
                // From corner c: edge to c+1 is e[c] (opposite corner c+2); edge to c+2 is
                // -e[(c + 2) % 3] (opposite corner c+1).
                let to_next = e[c];
                let to_prev = -e[(c + 2) % 3];
                div[face[c] as usize] += 0.5 * (cot[(c + 2) % 3] * to_next.dot(x) + cot[(c + 1) % 3] * to_prev.dot(x));
            }
        }
        div
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::grid_plane;
    use crate::ply;
    use crate::sampling::{Metric, farthest_point_sampling};

    #[test]
    fn flat_grid_heat_approximates_euclidean_and_dijkstra_bounds_it() {
        let n = 40;
        let h = 1.0 / n as f32;
        let g = grid_plane(n, n, h);
        let centre = (n / 2 * (n + 1) + n / 2) as u32;
        let c = g.vertices[centre as usize].as_dvec3();
        let euclid: Vec<f64> = g.vertices.iter().map(|p| p.as_dvec3().distance(c)).collect();
        let heat = HeatGeodesics::new(&g).unwrap().distances(&[centre]).unwrap();
        let dijkstra = EdgeGraph::new(&g).unwrap().distances(&[centre]).unwrap();
        let (mut sum, mut count, mut worst) = (0.0, 0, 0f64);
        let mut dsum = 0.0;
        for ((&e, &hd), &dd) in euclid.iter().zip(&heat).zip(&dijkstra) {
            assert!(dd >= e - 1e-9, "Dijkstra {dd} below Euclidean {e}");
            if e > 0.0 {
                let rel = (hd - e).abs() / e;
                sum += rel;
                worst = worst.max(rel);
                dsum += (dd - e) / e;
                count += 1;
            }
        }
        let mean = sum / count as f64;
        println!(
            "flat {n}x{n} grid, source at the centre: heat mean relative error {:.3}% (max {:.2}%), \
             Dijkstra mean excess {:.2}%",
            100.0 * mean,
            100.0 * worst,
            100.0 * dsum / count as f64
        );
        assert!(mean < 0.05, "heat mean relative error {mean}");
        let paper = HeatGeodesics::with_time_factor(&g, 1.0).unwrap().distances(&[centre]).unwrap();
        let paper_mean =
            paper.iter().zip(&euclid).filter(|(_, e)| **e > 0.0).map(|(h, e)| (h - e).abs() / e).sum::<f64>()
                / count as f64;
        println!("  with the paper's t = h^2 instead: mean relative error {:.3}%", 100.0 * paper_mean);
        assert!(paper_mean < 0.05);
        assert!(heat[centre as usize].abs() < 1e-12);
    }

    fn finger() -> TriMesh {
        ply::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../data/registration/meshes/finger/finger0.ply")).unwrap()
    }

    #[test]
    fn finger_heat_and_dijkstra_agree_and_are_nearly_symmetric() {
        let mesh = finger();
        let heat = HeatGeodesics::new(&mesh).unwrap();
        let graph = EdgeGraph::new(&mesh).unwrap();
        let picks = farthest_point_sampling(&mesh, 8, 0, Metric::Geodesic).unwrap().vertices;
        let h = heat.distances_from_each(&picks).unwrap();
        let d: Vec<Vec<f64>> = picks.iter().map(|&s| graph.distances(&[s]).unwrap()).collect();
        let scale = d[0].iter().copied().filter(|x| x.is_finite()).fold(0.0, f64::max);
        let (mut asym_heat, mut asym_dij) = (0f64, 0f64);
        for a in 0..picks.len() {
            for b in 0..picks.len() {
                let (ha, hb) = (h[a][picks[b] as usize], h[b][picks[a] as usize]);
                asym_heat = asym_heat.max((ha - hb).abs() / scale);
                asym_dij = asym_dij.max((d[a][picks[b] as usize] - d[b][picks[a] as usize]).abs() / scale);
            }
        }
        // Dijkstra over-estimates surface distance, the heat method does not systematically, so
        // heat <= Dijkstra up to the heat method's own error (a few percent of the diameter).
        let (mut worst_over, mut ratio_sum, mut count) = (0f64, 0.0, 0);
        for (hs, ds) in h.iter().zip(&d) {
            for (&hv, &dv) in hs.iter().zip(ds) {
                worst_over = worst_over.max((hv - dv) / scale);
                if dv > 0.1 * scale {
                    ratio_sum += dv / hv;
                    count += 1;
                }
            }
        }
        let mean_ratio = ratio_sum / count as f64;
        println!(
            "finger0 ({} vertices, diameter ~{scale:.3}): max asymmetry heat {:.3}% / Dijkstra {:.1e} of the \
             diameter; heat exceeds Dijkstra by at most {:.2}% of it; mean Dijkstra/heat {mean_ratio:.4}",
            mesh.vertices.len(),
            100.0 * asym_heat,
            asym_dij,
            100.0 * worst_over
        );
        assert!(asym_heat < 0.05, "heat asymmetry {asym_heat}");
        assert!(asym_dij < 1e-12);
        assert!(worst_over < 0.05, "heat above Dijkstra by {worst_over} of the diameter");
        assert!((1.0..1.25).contains(&mean_ratio), "mean Dijkstra/heat {mean_ratio}");
    }

    #[test]
    fn batched_heat_matches_single_solves_and_multi_source_dijkstra_is_the_minimum() {
        let mesh = finger();
        let heat = HeatGeodesics::new(&mesh).unwrap();
        let sources = [3u32, 500, 1200, 2000];
        let batched = heat.distances_from_each(&sources).unwrap();
        for (s, col) in sources.iter().zip(&batched) {
            let single = heat.distances(&[*s]).unwrap();
            let diff = single.iter().zip(col).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(diff < 1e-9, "source {s}: batched differs by {diff}");
        }
        let graph = EdgeGraph::new(&mesh).unwrap();
        let multi = graph.distances(&sources).unwrap();
        for (v, &m) in multi.iter().enumerate() {
            let best = sources.iter().map(|&s| graph.distances(&[s]).unwrap()[v]).fold(f64::INFINITY, f64::min);
            assert!((m - best).abs() < 1e-12);
        }
        // The multi-source field is near zero at every source and close to the minimum of the
        // single-source fields elsewhere.
        let both = heat.distances(&sources).unwrap();
        let top = both.iter().copied().fold(0.0, f64::max);
        let at_sources: Vec<f64> = sources.iter().map(|&s| both[s as usize] / top).collect();
        let gap = (0..both.len())
            .map(|v| (both[v] - batched.iter().map(|c| c[v]).fold(f64::INFINITY, f64::min)).abs() / top)
            .fold(0.0, f64::max);
        println!(
            "multi-source heat: values at the sources / max {at_sources:.4?}; max |multi - min of singles| / max {gap:.4}"
        );
        assert!(at_sources.iter().all(|&x| x < 0.12));
        assert!(gap < 0.15);
    }

    #[test]
    fn bad_sources_are_errors() {
        let g = grid_plane(3, 3, 1.0);
        let heat = HeatGeodesics::new(&g).unwrap();
        assert!(matches!(heat.distances(&[16]), Err(GeometryError::VertexIndex { index: 16, vertices: 16 })));
        assert!(matches!(heat.distances(&[]), Err(GeometryError::Empty(_))));
        let graph = EdgeGraph::new(&g).unwrap();
        assert!(graph.distances(&[99]).is_err());
        let mut lonely = g.clone();
        lonely.vertices.push(glam::Vec3::splat(5.0));
        let d = EdgeGraph::new(&lonely).unwrap().distances(&[0]).unwrap();
        assert_eq!(d[16], f64::INFINITY);
        let hd = HeatGeodesics::new(&lonely).unwrap().distances(&[0]).unwrap();
        assert_eq!(hd[16], f64::INFINITY);
        assert!(hd[..16].iter().all(|x| x.is_finite()));
    }
}

//! Indexed triangle meshes and the per-vertex, per-face and per-edge quantities the closest-point,
//! sampling and geodesic code share.
//!
//! The fields are public so a caller can build a mesh directly; every algorithm entry point
//! (`MeshBvh::build`, `EdgeGraph::new`, `HeatGeodesics::new`, sampling) calls [`TriMesh::check`]
//! first, and the cheap accessors here assume a mesh that passed it (they index without checks).

use glam::Vec3;

use crate::error::{GeometryError, Result};

#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMesh {
    pub vertices: Vec<Vec3>,
    pub faces: Vec<[u32; 3]>,
}

/// Why a face is degenerate: both kinds break cotangent weights and normals, but only the first
/// is a connectivity problem.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Degeneracy {
    /// Two corners name the same vertex.
    RepeatedVertex,
    /// Distinct vertices, but (numerically) collinear: the area is below the tolerance.
    ZeroArea,
}

/// What [`TriMesh::validate`] found that is legal but worth knowing.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Validation {
    pub degenerate_faces: Vec<(usize, Degeneracy)>,
    /// Vertices no face uses; they get infinite geodesic distance and no normal.
    pub unreferenced_vertices: Vec<usize>,
}

/// Neighbours of every vertex in compressed-sparse-row form, so graph searches touch one slice
/// per vertex instead of chasing per-vertex `Vec`s.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VertexAdjacency {
    /// `neighbours[offsets[v]..offsets[v + 1]]` are the neighbours of `v`, ascending.
    pub offsets: Vec<u32>,
    pub neighbours: Vec<u32>,
}

impl VertexAdjacency {
    /// The adjacency of `n` vertices joined by the undirected edges `pairs` (each once).
    pub fn from_pairs(n: usize, pairs: &[[u32; 2]]) -> VertexAdjacency {
        let mut degree = vec![0u32; n + 1];
        for &[a, b] in pairs {
            degree[a as usize + 1] += 1;
            degree[b as usize + 1] += 1;
        }
        for i in 0..n {
            degree[i + 1] += degree[i];
        }
        let offsets = degree;
        let mut fill = offsets.clone();
        let mut neighbours = vec![0u32; offsets[n] as usize];
        for &[a, b] in pairs {
            neighbours[fill[a as usize] as usize] = b;
            fill[a as usize] += 1;
            neighbours[fill[b as usize] as usize] = a;
            fill[b as usize] += 1;
        }
        for v in 0..n {
            neighbours[offsets[v] as usize..offsets[v + 1] as usize].sort_unstable();
        }
        VertexAdjacency { offsets, neighbours }
    }

    pub fn of(&self, v: usize) -> &[u32] {
        &self.neighbours[self.offsets[v] as usize..self.offsets[v + 1] as usize]
    }

    pub fn vertex_count(&self) -> usize {
        self.offsets.len() - 1
    }
}

/// Undirected edges, each once with `a < b`, sorted; the order matches [`VertexAdjacency`].
#[derive(Clone, Debug, PartialEq)]
pub struct Edges {
    pub pairs: Vec<[u32; 2]>,
    pub lengths: Vec<f32>,
}

impl TriMesh {
    /// A mesh whose indices and coordinates were checked.
    pub fn new(vertices: Vec<Vec3>, faces: Vec<[u32; 3]>) -> Result<Self> {
        let mesh = TriMesh { vertices, faces };
        mesh.check()?;
        Ok(mesh)
    }

    /// The invariants every other method relies on: finite coordinates, indices in range.
    pub fn check(&self) -> Result<()> {
        if let Some(i) = self.vertices.iter().position(|v| !v.is_finite()) {
            return Err(GeometryError::NonFiniteVertex(i));
        }
        let n = self.vertices.len();
        for (face, f) in self.faces.iter().enumerate() {
            if let Some(&index) = f.iter().find(|&&i| i as usize >= n) {
                return Err(GeometryError::FaceIndex { face, index, vertices: n });
            }
        }
        Ok(())
    }

    /// [`check`](Self::check), then the report of degenerate faces and unused vertices. A face
    /// counts as zero-area when its doubled area is below `1e-12` times its longest edge squared,
    /// which is scale-free.
    pub fn validate(&self) -> Result<Validation> {
        self.check()?;
        let mut report = Validation::default();
        let mut used = vec![false; self.vertices.len()];
        for (i, &[a, b, c]) in self.faces.iter().enumerate() {
            for v in [a, b, c] {
                used[v as usize] = true;
            }
            if a == b || b == c || a == c {
                report.degenerate_faces.push((i, Degeneracy::RepeatedVertex));
                continue;
            }
            let [p, q, r] = self.corners(i);
            let cross = (q - p).cross(r - p).length();
            let longest = (q - p).length_squared().max((r - q).length_squared()).max((p - r).length_squared());
            if cross <= 1e-12 * longest || cross == 0.0 {
                report.degenerate_faces.push((i, Degeneracy::ZeroArea));
            }
        }
        report.unreferenced_vertices = used.iter().enumerate().filter(|(_, u)| !**u).map(|(i, _)| i).collect();
        Ok(report)
    }

    pub fn corners(&self, face: usize) -> [Vec3; 3] {
        self.faces[face].map(|i| self.vertices[i as usize])
    }

    pub fn face_areas(&self) -> Vec<f32> {
        (0..self.faces.len())
            .map(|i| {
                let [p, q, r] = self.corners(i);
                0.5 * (q - p).cross(r - p).length()
            })
            .collect()
    }

    pub fn total_area(&self) -> f64 {
        self.face_areas().iter().map(|&a| f64::from(a)).sum()
    }

    /// Unit normals by the right-hand rule; zero for degenerate faces rather than NaN.
    pub fn face_normals(&self) -> Vec<Vec3> {
        (0..self.faces.len())
            .map(|i| {
                let [p, q, r] = self.corners(i);
                (q - p).cross(r - p).normalize_or_zero()
            })
            .collect()
    }

    /// Area-weighted vertex normals (the sum of unnormalised face normals), which favour large
    /// faces and need no angle computation; zero for unused vertices.
    pub fn vertex_normals(&self) -> Vec<Vec3> {
        let mut n = vec![Vec3::ZERO; self.vertices.len()];
        for (i, f) in self.faces.iter().enumerate() {
            let [p, q, r] = self.corners(i);
            let w = (q - p).cross(r - p);
            for &v in f {
                n[v as usize] += w;
            }
        }
        n.iter().map(|v| v.normalize_or_zero()).collect()
    }

    pub fn adjacency(&self) -> VertexAdjacency {
        VertexAdjacency::from_pairs(self.vertices.len(), &self.edge_pairs())
    }

    pub fn edges(&self) -> Edges {
        let pairs = self.edge_pairs();
        let lengths =
            pairs.iter().map(|&[a, b]| self.vertices[a as usize].distance(self.vertices[b as usize])).collect();
        Edges { pairs, lengths }
    }

    /// Mean edge length: the heat method's time step and tests' tolerances scale with it.
    pub fn mean_edge_length(&self) -> f64 {
        let e = self.edges();
        if e.lengths.is_empty() {
            return 0.0;
        }
        e.lengths.iter().map(|&l| f64::from(l)).sum::<f64>() / e.lengths.len() as f64
    }

    /// Vertices on an edge that only one face uses: where a partial scan was cut or a surface
    /// ends. Empty for a closed (watertight) mesh. Ascending.
    pub fn boundary_vertices(&self) -> Vec<u32> {
        let uses = self.face_edges();
        let mut out = Vec::new();
        let mut i = 0;
        while i < uses.len() {
            let mut j = i + 1;
            while j < uses.len() && uses[j] == uses[i] {
                j += 1;
            }
            if j - i == 1 {
                out.extend_from_slice(&uses[i]);
            }
            i = j;
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    /// Every face's edges as `[min, max]`, sorted, an edge once per face using it.
    fn face_edges(&self) -> Vec<[u32; 2]> {
        let mut pairs: Vec<[u32; 2]> = self
            .faces
            .iter()
            .flat_map(|&[a, b, c]| [[a, b], [b, c], [c, a]])
            .filter(|[a, b]| a != b)
            .map(|[a, b]| [a.min(b), a.max(b)])
            .collect();
        pairs.sort_unstable();
        pairs
    }

    fn edge_pairs(&self) -> Vec<[u32; 2]> {
        let mut pairs = self.face_edges();
        pairs.dedup();
        pairs
    }
}

/// A regular `nx` by `ny` grid of squares of side `h` in the z = 0 plane, each split along the
/// same diagonal: the flat reference surface for geodesic and closest-point tests.
pub fn grid_plane(nx: usize, ny: usize, h: f32) -> TriMesh {
    let mut vertices = Vec::with_capacity((nx + 1) * (ny + 1));
    for j in 0..=ny {
        for i in 0..=nx {
            vertices.push(Vec3::new(i as f32 * h, j as f32 * h, 0.0));
        }
    }
    let id = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
    let mut faces = Vec::with_capacity(2 * nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            faces.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            faces.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    TriMesh { vertices, faces }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetrahedron() -> TriMesh {
        let v = vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z];
        TriMesh::new(v, vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]).unwrap()
    }

    #[test]
    fn tetrahedron_quantities() {
        let m = tetrahedron();
        let areas = m.face_areas();
        assert!((areas[0] - 0.5).abs() < 1e-6);
        assert!((areas[3] - 3f32.sqrt() / 2.0).abs() < 1e-6);
        assert!((m.total_area() - (1.5 + 3f64.sqrt() / 2.0)).abs() < 1e-6);
        assert!(m.face_normals()[0].abs_diff_eq(-Vec3::Z, 1e-6));
        let vn = m.vertex_normals();
        assert!(vn[0].abs_diff_eq(-Vec3::ONE.normalize(), 1e-6));
        let adj = m.adjacency();
        assert_eq!(adj.of(0), &[1, 2, 3]);
        assert_eq!(adj.neighbours.len(), 12);
        let e = m.edges();
        assert_eq!(e.pairs.len(), 6);
        assert!((e.lengths[e.pairs.iter().position(|p| *p == [1, 2]).unwrap()] - 2f32.sqrt()).abs() < 1e-6);
        assert_eq!(m.validate().unwrap(), Validation::default());
        assert!(m.boundary_vertices().is_empty(), "a tetrahedron is closed");
        let open = TriMesh::new(m.vertices.clone(), m.faces[..3].to_vec()).unwrap();
        assert_eq!(open.boundary_vertices(), vec![1, 2, 3], "without its last face the rim is 1-2-3");
    }

    #[test]
    fn bad_meshes_are_errors_and_degenerate_faces_are_reported() {
        let v = vec![Vec3::ZERO, Vec3::X, Vec3::Y, 2.0 * Vec3::X, Vec3::Z];
        let err = TriMesh::new(v.clone(), vec![[0, 1, 7]]).unwrap_err();
        assert!(matches!(err, GeometryError::FaceIndex { face: 0, index: 7, vertices: 5 }), "{err}");
        let mut nan = v.clone();
        nan[2].y = f32::NAN;
        assert!(matches!(TriMesh::new(nan, vec![]), Err(GeometryError::NonFiniteVertex(2))));
        let m = TriMesh::new(v, vec![[0, 1, 2], [0, 1, 1], [0, 1, 3]]).unwrap();
        let r = m.validate().unwrap();
        assert_eq!(r.degenerate_faces, vec![(1, Degeneracy::RepeatedVertex), (2, Degeneracy::ZeroArea)]);
        assert_eq!(r.unreferenced_vertices, vec![4]);
        assert!(m.face_normals()[2].is_finite());
    }

    #[test]
    fn grid_plane_area_and_edges() {
        let g = grid_plane(4, 3, 0.5);
        g.check().unwrap();
        assert!((g.total_area() - 3.0).abs() < 1e-6);
        // horizontal + vertical + diagonal edges
        assert_eq!(g.edges().pairs.len(), 4 * 4 + 5 * 3 + 4 * 3);
    }
}

//! A bounding-volume hierarchy over a mesh's triangles, built with obvhs (PLOC BVH2 with
//! reinsertion and leaf collapse), then flattened into the plain `#[repr(C)]` arrays of
//! `bel_kernels::closest_point`, which its CPU twin and its WGSL kernel walk the same way.
//!
//! # Flat layout
//!
//! `nodes()` is an array of [`BvhNode`] (32 bytes, 16-byte aligned, `bytemuck::Pod`); node 0 is
//! the root. For a node `n`:
//!
//! - `n.count == 0`: inner node; its two children are `nodes[n.index]` and `nodes[n.index + 1]`.
//! - `n.count > 0`: leaf; it holds `triangles()[n.index .. n.index + n.count]`.
//!
//! `triangles()` is an array of [`BvhTriangle`] (48 bytes) in leaf order, each carrying the
//! index of its face in the source mesh, so leaves need no extra indirection. In WGSL the two
//! structs are
//!
//! ```wgsl
//! struct BvhNode { min: vec3<f32>, count: u32, max: vec3<f32>, index: u32 }
//! struct BvhTriangle { v0: vec3<f32>, face: u32, v1: vec3<f32>, pad0: u32, v2: vec3<f32>, pad1: u32 }
//! ```
//!
//! which have the same offsets (a `vec3<f32>` followed by a `u32` packs into 16 bytes).

use std::time::Duration;

use glam::{Vec3, Vec3A};
use obvhs::BvhBuildParams;
use obvhs::bvh2::builder::build_bvh2_from_tris;
use obvhs::triangle::Triangle;

use crate::error::{GeometryError, Result};
use crate::mesh::TriMesh;

pub use bel_kernels::closest_point::{BvhNode, BvhTriangle};

#[derive(Clone, Debug)]
pub struct MeshBvh {
    pub(crate) nodes: Vec<BvhNode>,
    pub(crate) triangles: Vec<BvhTriangle>,
    depth: usize,
}

impl MeshBvh {
    /// Leaves hold up to 8 triangles (obvhs's `fast_build` preset): fewer, larger nodes suit a
    /// closest-point query, whose leaf tests are cheap next to its heap operations.
    pub fn build(mesh: &TriMesh) -> Result<Self> {
        mesh.check()?;
        if mesh.faces.is_empty() {
            return Err(GeometryError::Empty("faces to build a BVH over"));
        }
        let tris: Vec<Triangle> = (0..mesh.faces.len())
            .map(|f| {
                let [v0, v1, v2] = mesh.corners(f).map(Vec3A::from);
                Triangle { v0, v1, v2 }
            })
            .collect();
        let params = BvhBuildParams { pre_split: false, ..BvhBuildParams::fast_build() };
        let bvh = build_bvh2_from_tris(&tris, params, &mut Duration::default());
        if bvh.primitive_indices.len() != tris.len() {
            return Err(GeometryError::Invalid(format!(
                "BVH build returned {} primitives for {} triangles",
                bvh.primitive_indices.len(),
                tris.len()
            )));
        }
        let nodes = bvh
            .nodes
            .iter()
            .map(|n| BvhNode {
                min: n.aabb().min.to_array(),
                count: n.prim_count,
                max: n.aabb().max.to_array(),
                index: n.first_index,
            })
            .collect();
        let triangles = bvh
            .primitive_indices
            .iter()
            .map(|&face| {
                let [v0, v1, v2] = mesh.corners(face as usize).map(|c| c.to_array());
                BvhTriangle { v0, face, v1, pad0: 0, v2, pad1: 0 }
            })
            .collect();
        let mut bvh = MeshBvh { nodes, triangles, depth: 0 };
        bvh.depth = bvh.measure_depth();
        Ok(bvh)
    }

    pub fn nodes(&self) -> &[BvhNode] {
        &self.nodes
    }

    pub fn triangles(&self) -> &[BvhTriangle] {
        &self.triangles
    }

    /// Bounds of the whole mesh (the root's box).
    pub fn bounds(&self) -> (Vec3, Vec3) {
        (Vec3::from(self.nodes[0].min), Vec3::from(self.nodes[0].max))
    }

    /// Longest root-to-leaf path, which sizes a fixed traversal stack on the GPU.
    pub fn depth(&self) -> usize {
        self.depth
    }

    fn measure_depth(&self) -> usize {
        let mut deepest = 0;
        let mut stack = vec![(0u32, 1usize)];
        while let Some((i, d)) = stack.pop() {
            deepest = deepest.max(d);
            let n = &self.nodes[i as usize];
            if n.count == 0 {
                stack.push((n.index, d + 1));
                stack.push((n.index + 1, d + 1));
            }
        }
        deepest
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::grid_plane;

    #[test]
    fn layout_is_gpu_friendly_and_covers_every_face_once() {
        assert_eq!(size_of::<BvhNode>(), 32);
        assert_eq!(size_of::<BvhTriangle>(), 48);
        let mesh = grid_plane(20, 15, 0.1);
        let bvh = MeshBvh::build(&mesh).unwrap();
        let mut seen = vec![0; mesh.faces.len()];
        let mut stack = vec![0u32];
        while let Some(i) = stack.pop() {
            let n = bvh.nodes()[i as usize];
            if n.count == 0 {
                stack.extend([n.index, n.index + 1]);
                continue;
            }
            for t in &bvh.triangles()[n.index as usize..(n.index + n.count) as usize] {
                seen[t.face as usize] += 1;
                for v in [t.v0, t.v1, t.v2] {
                    assert!(v.iter().enumerate().all(|(k, &c)| n.min[k] <= c && c <= n.max[k]));
                }
            }
        }
        assert!(seen.iter().all(|&s| s == 1));
        let bytes: &[u8] = bytemuck::cast_slice(bvh.nodes());
        assert_eq!(bytes.len(), 32 * bvh.nodes().len());
        assert!(bvh.depth() >= 2);
    }

    #[test]
    fn empty_and_invalid_meshes_are_errors() {
        assert!(matches!(MeshBvh::build(&TriMesh::default()), Err(GeometryError::Empty(_))));
        let bad = TriMesh { vertices: vec![Vec3::ZERO], faces: vec![[0, 0, 1]] };
        assert!(matches!(MeshBvh::build(&bad), Err(GeometryError::FaceIndex { .. })));
    }
}

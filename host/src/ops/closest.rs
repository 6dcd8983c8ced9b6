use bel_geometry::{ClosestPoint, MeshBvh};
use bel_kernels::CLOSEST_POINT;
use bel_kernels::closest_point::{ClosestHit, ClosestParams, ClosestQuery, WG, closest_cpu};
use glam::Vec3;

use crate::runtime::{BelError, Binding, Engine, Result, dispatch, invalid};

impl Engine {
    /// The closest point of `bvh`'s mesh to each query (see `bel_kernels::closest_point`): the
    /// CPU twin on a CPU engine, the WGSL kernel on a GPU, one query per invocation. Errors on a
    /// query that is not finite and a BVH deeper than the traversal stack.
    pub fn closest_points(&self, bvh: &MeshBvh, queries: &[Vec3]) -> Result<Vec<ClosestPoint>> {
        if let Some(i) = queries.iter().position(|q| !q.is_finite()) {
            return Err(invalid(format!("query point {i} is not finite")));
        }
        bvh.check_depth().map_err(|e| invalid(e.to_string()))?;
        let packed: Vec<ClosestQuery> = queries.iter().map(|q| ClosestQuery { p: q.to_array(), pad: 0 }).collect();
        let n = packed.len();
        let cpu = |()| {
            let mut out = vec![ClosestHit::default(); n];
            closest_cpu(bvh.nodes(), bvh.triangles(), &packed, &mut out);
            Ok(out.into_iter().map(ClosestPoint::from).collect())
        };
        self.run((), cpu, |gpu, ()| {
            if n == 0 {
                return Ok(Vec::new());
            }
            let bytes = |b: &[u8]| b.len() as u64;
            let (node_bytes, tri_bytes) =
                (bytes(bytemuck::cast_slice(bvh.nodes())), bytes(bytemuck::cast_slice(bvh.triangles())));
            let limit = gpu.max_binding_bytes();
            if node_bytes.max(tri_bytes) > limit {
                return Err(BelError::TooLarge {
                    what: "BVH of one mesh".into(),
                    needed: node_bytes.max(tri_bytes),
                    limit,
                });
            }
            let nodes = gpu.upload(bvh.nodes());
            let tris = gpu.upload(bvh.triangles());
            let q = gpu.upload(&packed);
            let out = gpu.storage(32 * n as u64);
            let mut enc = gpu.encoder();
            let per = dispatch::items_per_window(limit, 32, dispatch::GRANULE);
            for (s, e) in dispatch::windows(n, per, dispatch::GRANULE) {
                let (s64, m) = (s as u64, (e - s) as u64);
                let params = ClosestParams { count: m as u32, ..ClosestParams::default() };
                let bindings = [
                    Binding::whole(1, &nodes, node_bytes),
                    Binding::whole(2, &tris, tri_bytes),
                    Binding { index: 3, buffer: &q, offset: 16 * s64, size: 16 * m },
                    Binding { index: 4, buffer: &out, offset: 32 * s64, size: 32 * m },
                ];
                gpu.record(
                    &mut enc,
                    (&CLOSEST_POINT, "closest_point"),
                    0,
                    &params,
                    &bindings,
                    (m as u32).div_ceil(WG),
                )?;
            }
            let mut read = gpu.submit_and_read::<ClosestHit>(enc, &[(&out, 0, 32 * n as u64)])?;
            gpu.recycle([nodes, tris, q, out]);
            Ok(read.remove(0).into_iter().map(ClosestPoint::from).collect())
        })
    }
}

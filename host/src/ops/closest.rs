use bel_geometry::{ClosestPoint, MeshBvh};
use bel_kernels::CLOSEST_POINT;
use bel_kernels::closest_point::{ClosestHit, ClosestParams, ClosestQuery, WG, closest_cpu};
use glam::Vec3;

use crate::runtime::{Engine, Result, invalid};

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
            let hits: Vec<ClosestHit> = gpu
                .items(&CLOSEST_POINT, "closest_point", n)
                .shared(1, bvh.nodes())
                .shared(2, bvh.triangles())
                .per_item(3, &packed, 1)
                .output::<ClosestHit>(4, 1)
                .run(
                    |s, e| ClosestParams { count: (e - s) as u32, ..ClosestParams::default() },
                    |_, m| (m as u32).div_ceil(WG),
                )?;
            Ok(hits.into_iter().map(ClosestPoint::from).collect())
        })
    }
}

use bel_kernels::PART_COST;
use bel_kernels::part_cost::{PartCostParams, Rigid, WG, part_cost_cpu};

use crate::runtime::{Binding, Engine, Result, dispatch, invalid};

impl Engine {
    /// The data term of articulated-model EM (see `bel_kernels::part_cost`): for every vertex
    /// and part, `sum_i |R_pi x_v + t_pi - y_vi|^2`, vertex-major (`parts` values per vertex).
    /// `rest` holds one position per vertex, `poses` `instances` per vertex (vertex-major) and
    /// `transforms` `instances` per part (part-major). Errors on inconsistent lengths and on
    /// values that are not finite; the vertex range is split into windows past the binding limit.
    pub fn part_costs(
        &self,
        rest: &[[f32; 4]],
        poses: &[[f32; 4]],
        transforms: &[Rigid],
        instances: usize,
    ) -> Result<Vec<f32>> {
        let n = rest.len();
        if instances == 0 || transforms.is_empty() || !transforms.len().is_multiple_of(instances) {
            return Err(invalid(format!(
                "part costs need at least one instance and one transform per part and instance ({} transforms for {instances} instances)",
                transforms.len()
            )));
        }
        let parts = transforms.len() / instances;
        if poses.len() != n.checked_mul(instances).ok_or_else(|| invalid("vertex x instance count overflows"))? {
            return Err(invalid(format!(
                "part costs: {} posed positions for {n} vertices in {instances} instances",
                poses.len()
            )));
        }
        let total = n
            .checked_mul(parts)
            .filter(|&c| c <= u32::MAX as usize)
            .ok_or_else(|| invalid(format!("part costs: {n} vertices x {parts} parts does not fit a 32-bit index")))?;
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        if let Some(v) = rest.iter().position(|x| !finite(&x[..3])) {
            return Err(invalid(format!("rest position of vertex {v} is not finite")));
        }
        if let Some(k) = poses.iter().position(|x| !finite(&x[..3])) {
            return Err(invalid(format!("vertex {} in instance {} is not finite", k / instances, k % instances)));
        }
        if let Some(k) = transforms.iter().position(|m| !(finite(&m.r0) && finite(&m.r1) && finite(&m.r2))) {
            return Err(invalid(format!(
                "transform of part {} in instance {} is not finite",
                k / instances,
                k % instances
            )));
        }
        let cpu = |()| {
            let mut out = vec![0.0f32; total];
            part_cost_cpu(rest, poses, transforms, instances, &mut out);
            Ok(out)
        };
        self.run((), cpu, |gpu, ()| {
            if n == 0 {
                return Ok(Vec::new());
            }
            let limit = gpu.max_binding_bytes();
            let tr = gpu.upload(transforms);
            let (rest_b, poses_b) = (gpu.upload(rest), gpu.upload(poses));
            let out = gpu.storage(4 * total as u64);
            let mut enc = gpu.encoder();
            let per_vertex = (16 * instances).max(4 * parts).max(16);
            let per = dispatch::items_per_window(limit, per_vertex, dispatch::GRANULE);
            for (s, e) in dispatch::windows(n, per, dispatch::GRANULE) {
                let (s64, m) = (s as u64, (e - s) as u64);
                let (i64_, k64) = (instances as u64, parts as u64);
                let params =
                    PartCostParams { vertices: m as u32, parts: parts as u32, instances: instances as u32, pad: 0 };
                let bindings = [
                    Binding { index: 1, buffer: &rest_b, offset: 16 * s64, size: 16 * m },
                    Binding { index: 2, buffer: &poses_b, offset: 16 * i64_ * s64, size: 16 * i64_ * m },
                    Binding::whole(3, &tr, 48 * transforms.len() as u64),
                    Binding { index: 4, buffer: &out, offset: 4 * k64 * s64, size: 4 * k64 * m },
                ];
                gpu.record(
                    &mut enc,
                    (&PART_COST, "part_cost"),
                    0,
                    &params,
                    &bindings,
                    ((m * k64) as u32).div_ceil(WG),
                )?;
            }
            let mut read = gpu.submit_and_read::<f32>(enc, &[(&out, 0, 4 * total as u64)])?;
            gpu.recycle([tr, rest_b, poses_b, out]);
            Ok(read.remove(0))
        })
    }
}

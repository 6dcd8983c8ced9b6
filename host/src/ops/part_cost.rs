use bel_kernels::PART_COST;
use bel_kernels::part_cost::{PartCostParams, Rigid, WG, part_cost_cpu};

use crate::runtime::{Engine, Result, invalid};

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
            let params = |s: usize, e: usize| PartCostParams {
                vertices: (e - s) as u32,
                parts: parts as u32,
                instances: instances as u32,
                pad: 0,
            };
            gpu.items(&PART_COST, "part_cost", n)
                .per_item(1, rest, 1)
                .per_item(2, poses, instances)
                .shared(3, transforms)
                .output::<f32>(4, parts)
                .run(params, |_, m| ((m * parts) as u32).div_ceil(WG))
        })
    }
}

//! The data term of articulated-model EM (`wgsl/part_cost.wgsl`): for every vertex `v` and part
//! `p`, `sum_i |R_pi x_v + t_pi - y_vi|^2`, the squared distance between the vertex's rest
//! position moved by the part's rigid transform in instance `i` and where the vertex is in that
//! instance. One (vertex, part) pair per invocation, vertices x parts x instances in all.
//!
//! Tolerance: f32 on both sides with the same operations in the same order; a GPU that fuses
//! the multiply-adds differs by a few ulps of the summed terms, so agreement is checked at
//! `1e-5` of the cost plus `1e-6` of the squared coordinate scale. The host centres and scales
//! the object to unit size before it packs the positions, which keeps f32 well conditioned.

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

/// Threads per workgroup.
pub const WG: u32 = 64;

/// WGSL `PartCostParams`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct PartCostParams {
    pub vertices: u32,
    pub parts: u32,
    pub instances: u32,
    pub pad: u32,
}

/// WGSL `Rigid` (48 bytes): the rows of `[R | t]`, row `k` = `(R[k][0], R[k][1], R[k][2], t[k])`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Rigid {
    pub r0: [f32; 4],
    pub r1: [f32; 4],
    pub r2: [f32; 4],
}

fn row(r: [f32; 4], x: [f32; 4]) -> f32 {
    r[0] * x[0] + r[1] * x[1] + r[2] * x[2] + r[3]
}

/// The cost of vertex `v` under part `p`: `rest` per vertex, `poses` vertex-major
/// (`poses[v * instances + i]`), `transforms` part-major (`transforms[p * instances + i]`).
pub fn part_cost(
    rest: &[[f32; 4]],
    poses: &[[f32; 4]],
    transforms: &[Rigid],
    instances: usize,
    v: usize,
    p: usize,
) -> f32 {
    let x = rest[v];
    let mut sum = 0.0f32;
    for i in 0..instances {
        let m = &transforms[p * instances + i];
        let y = poses[v * instances + i];
        let dx = row(m.r0, x) - y[0];
        let dy = row(m.r1, x) - y[1];
        let dz = row(m.r2, x) - y[2];
        sum += dx * dx + dy * dy + dz * dz;
    }
    sum
}

/// [`part_cost`] for every (vertex, part) pair into `costs` (vertex-major, `parts` per vertex),
/// in parallel over vertices.
pub fn part_cost_cpu(rest: &[[f32; 4]], poses: &[[f32; 4]], transforms: &[Rigid], instances: usize, costs: &mut [f32]) {
    let parts = transforms.len().checked_div(instances).unwrap_or(0);
    if parts == 0 {
        return;
    }
    costs.par_chunks_mut(parts).enumerate().for_each(|(v, out)| {
        for (p, c) in out.iter_mut().enumerate() {
            *c = part_cost(rest, poses, transforms, instances, v, p);
        }
    });
}

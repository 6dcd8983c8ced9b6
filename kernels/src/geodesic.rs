//! Distances along a mesh's edge graph from many sources at once: the CPU twin of
//! `wgsl/geodesic.wgsl`. One relaxation sweep updates every (source, vertex) pair from the
//! previous sweep's distances (Jacobi-style min-plus, `d'(v) = min(d(v), min_u d(u) + w(u, v))`
//! over v's neighbours in CSR order), so sweeps are data-parallel over sources x vertices, and
//! after as many sweeps as the longest shortest path has edges the distances are Dijkstra's.
//!
//! Each sweep's arithmetic is one f32 addition per neighbour and a minimum, exactly rounded on
//! both sides, so the GPU and this twin agree bit for bit after the same number of sweeps (and
//! once converged, extra sweeps change nothing).

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

/// Threads per workgroup.
pub const WG: u32 = 64;

/// WGSL `GeoParams`: `vertices` per source, `sources` in this batch.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct GeoParams {
    pub vertices: u32,
    pub sources: u32,
    pub pad0: u32,
    pub pad1: u32,
}

/// One sweep from `src` into `dst` (both `sources x vertices`, row per source); returns whether
/// any distance fell.
pub fn relax_cpu(offsets: &[u32], neighbours: &[u32], weights: &[f32], src: &[f32], dst: &mut [f32]) -> bool {
    let v = offsets.len().saturating_sub(1);
    if v == 0 {
        return false;
    }
    dst.par_chunks_mut(v)
        .zip(src.par_chunks(v))
        .map(|(out, row)| {
            let mut changed = false;
            for (x, o) in out.iter_mut().enumerate() {
                let mut d = row[x];
                for k in offsets[x] as usize..offsets[x + 1] as usize {
                    let c = row[neighbours[k] as usize] + weights[k];
                    if c < d {
                        d = c;
                    }
                }
                changed |= d < row[x];
                *o = d;
            }
            changed
        })
        .reduce(|| false, |a, b| a | b)
}

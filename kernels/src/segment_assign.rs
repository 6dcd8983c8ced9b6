//! The E-step of object-map EM (`wgsl/segment_assign.wgsl`): every scan point against the
//! candidate segments of its grid cell and the clutter class. The host lists, for each cell,
//! every segment that comes within a cutoff of it, far enough out that a segment left off could
//! not change a sum in f32; one cell holding every segment is the plain all-pairs E-step. Under a segment a point's log-likelihood is
//! `-d^2 / (2 sigma^2)`, `d` its distance to the segment (ends included), relative to the
//! segment's peak density; under clutter it is the constant `log_clutter`. Each point keeps its
//! best segment ([`NONE`] when clutter wins), that segment's responsibility (its share of the
//! whole mixture, by a running log-sum-exp) and the squared distance.
//!
//! Tolerance: f32 on both sides, the same operations in the same order; `exp` differs between
//! implementations by a few ulps, so responsibilities agree to `1e-5` and the best segment is the
//! same except where two segments tie to within that (a point at a corner).

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

/// Threads per workgroup.
pub const WG: u32 = 64;
/// No segment beats the clutter class.
pub const NONE: u32 = u32::MAX;

/// WGSL `AssignParams`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct AssignParams {
    pub points: u32,
    pub segments: u32,
    /// `1 / (2 sigma^2)`.
    pub inv_two_var: f32,
    /// The clutter's log density relative to a segment's peak.
    pub log_clutter: f32,
}

/// WGSL `Assignment` (16 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Assignment {
    pub segment: u32,
    pub resp: f32,
    pub dist_sq: f32,
    pub pad: u32,
}

/// Squared distance from `p` to the segment `(ax, ay, bx, by)`.
pub fn segment_dist_sq(p: [f32; 2], s: [f32; 4]) -> f32 {
    let (ax, ay) = (s[0], s[1]);
    let (ex, ey) = (s[2] - ax, s[3] - ay);
    let len = ex * ex + ey * ey;
    let t = if len > 0.0 { (((p[0] - ax) * ex + (p[1] - ay) * ey) / len).clamp(0.0, 1.0) } else { 0.0 };
    let dx = ax + t * ex - p[0];
    let dy = ay + t * ey - p[1];
    dx * dx + dy * dy
}

/// The candidates of cells in compressed rows: cell `c`'s segments are
/// `segments[start[c] as usize..start[c + 1] as usize]`, ascending.
#[derive(Clone, Copy, Debug)]
pub struct Cells<'a> {
    pub start: &'a [u32],
    pub segments: &'a [u32],
}

/// One point's assignment; its cell is the bits of `p[2]`.
pub fn assign(p: [f32; 4], segments: &[[f32; 4]], cells: Cells<'_>, params: &AssignParams) -> Assignment {
    let q = [p[0], p[1]];
    let cell = p[2].to_bits() as usize;
    let mut m = params.log_clutter;
    let mut sum = 1.0f32;
    let (mut best, mut best_ll, mut best_d) = (NONE, params.log_clutter, 0.0f32);
    for &s in &cells.segments[cells.start[cell] as usize..cells.start[cell + 1] as usize] {
        let d = segment_dist_sq(q, segments[s as usize]);
        let ll = -d * params.inv_two_var;
        if ll > m {
            sum = sum * (m - ll).exp() + 1.0;
            m = ll;
        } else {
            sum += (ll - m).exp();
        }
        if ll > best_ll {
            best = s;
            best_ll = ll;
            best_d = d;
        }
    }
    let resp = if best != NONE { (best_ll - m).exp() / sum } else { 0.0 };
    Assignment { segment: best, resp, dist_sq: best_d, pad: 0 }
}

/// [`assign`] for every point, in parallel.
pub fn segment_assign_cpu(
    points: &[[f32; 4]],
    segments: &[[f32; 4]],
    cells: Cells<'_>,
    params: &AssignParams,
    out: &mut [Assignment],
) {
    out.par_iter_mut().zip(points).for_each(|(o, p)| *o = assign(*p, segments, cells, params));
}

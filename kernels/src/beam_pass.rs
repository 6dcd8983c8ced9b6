//! The free-space half of object-map EM's beam model (`wgsl/beam_pass.wgsl`): every laser beam
//! against every map segment. A beam that crosses a segment at `t` along it and ends beyond
//! `t + margin` saw through the segment, so the segment was absent in that beam's visit there;
//! the crossing's bin of the segment's count for that visit goes up by one. One beam per
//! invocation, all segments in turn, atomic adds into the shared counts.
//!
//! Tolerance: f32 on both sides with the same operations in the same order, so counts are equal
//! except for a beam that meets a segment within an ulp of its end, of the margin or of a bin
//! edge, where a fused multiply-add on the GPU can move it by one bin or one count.

use std::sync::atomic::{AtomicU32, Ordering};

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

/// Threads per workgroup.
pub const WG: u32 = 64;

/// WGSL `PassParams`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PassParams {
    pub beams: u32,
    pub segments: u32,
    pub margin: f32,
    pub pad: u32,
}

/// WGSL `Beam` (32 bytes): origin, unit direction, range, visit.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Beam {
    pub origin: [f32; 2],
    pub dir: [f32; 2],
    pub range: f32,
    pub visit: u32,
    pub pad0: u32,
    pub pad1: u32,
}

/// WGSL `PassSegment` (32 bytes): ends, and where its `visits x bins` counts start.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PassSegment {
    pub a: [f32; 2],
    pub b: [f32; 2],
    pub offset: u32,
    pub bins: u32,
    pub pad0: u32,
    pub pad1: u32,
}

/// The count index one beam adds to at segment `seg`, if it sees through it.
pub fn crossing(beam: &Beam, seg: &PassSegment, margin: f32) -> Option<usize> {
    let (o, d) = (beam.origin, beam.dir);
    let ex = seg.b[0] - seg.a[0];
    let ey = seg.b[1] - seg.a[1];
    let denom = d[0] * ey - d[1] * ex;
    if denom.abs() < 1e-12 {
        return None;
    }
    let wx = seg.a[0] - o[0];
    let wy = seg.a[1] - o[1];
    let t = (wx * ey - wy * ex) / denom;
    let u = (wx * d[1] - wy * d[0]) / denom;
    if t > 0.0 && t + margin < beam.range && (0.0..1.0).contains(&u) {
        let bin = ((u * seg.bins as f32) as u32).min(seg.bins - 1);
        Some((seg.offset + beam.visit * seg.bins + bin) as usize)
    } else {
        None
    }
}

/// Every beam against every segment, in parallel over beams, into `passes`.
pub fn beam_pass_cpu(beams: &[Beam], segments: &[PassSegment], margin: f32, passes: &[AtomicU32]) {
    beams.par_iter().for_each(|beam| {
        for seg in segments {
            if let Some(k) = crossing(beam, seg, margin) {
                passes[k].fetch_add(1, Ordering::Relaxed);
            }
        }
    });
}

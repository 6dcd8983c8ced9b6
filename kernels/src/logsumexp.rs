//! Stable log-sum-exp, effective sample size and normalised weights: the CPU twin of
//! `wgsl/logsumexp.wgsl`, folding in the same order (per workgroup: four strided loads per
//! lane, then a halving tree over 256 lanes; then the same over workgroup states).
//!
//! Tolerance against the f64 reference: |LSE error| <= 2e-5 * max(1, |LSE|) + 1e-5 for up to
//! 1e7 weights; ESS relative error <= 1e-4; weights relative error <= 2e-5 * max(1, |l - LSE|).
//! CPU and GPU are not bit-equal only because `exp` differs by ulps; the same bounds hold.

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

/// Threads per workgroup of the reduction and items each thread loads.
pub const WG: usize = 256;
pub const PER_THREAD: usize = 4;
/// Items one workgroup reduces.
pub const BLOCK: usize = WG * PER_THREAD;
const NEG_BIG: f32 = -3.0e38;

/// WGSL `LseParams`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct LseParams {
    pub count: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

/// WGSL `NormalizeParams`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct NormalizeParams {
    pub count: u32,
    pub log_total: f32,
    pub pad0: u32,
    pub pad1: u32,
}

/// WGSL `LseState`: the reduction monoid.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct LseState {
    pub max: f32,
    pub sum: f32,
    pub sum_sq: f32,
    pub invalid: u32,
}

impl LseState {
    pub const IDENTITY: LseState = LseState { max: NEG_BIG, sum: 0.0, sum_sq: 0.0, invalid: 0 };

    pub fn leaf(l: f32) -> LseState {
        if l == f32::NEG_INFINITY {
            LseState::IDENTITY
        } else if !l.is_finite() {
            LseState { invalid: 1, ..LseState::IDENTITY }
        } else {
            LseState { max: l.max(NEG_BIG), sum: 1.0, sum_sq: 1.0, invalid: 0 }
        }
    }

    pub fn combine(self, y: LseState) -> LseState {
        let m = self.max.max(y.max);
        let ex = (self.max - m).exp();
        let ey = (y.max - m).exp();
        LseState {
            max: m,
            sum: self.sum * ex + y.sum * ey,
            sum_sq: self.sum_sq * ex * ex + y.sum_sq * ey * ey,
            invalid: self.invalid + y.invalid,
        }
    }

    /// ln sum exp(l_i); -inf when every weight is zero.
    pub fn log_total(&self) -> f32 {
        if self.sum > 0.0 { self.max + self.sum.ln() } else { f32::NEG_INFINITY }
    }

    /// Effective sample size (sum w)^2 / sum w^2.
    pub fn ess(&self) -> f32 {
        if self.sum > 0.0 { self.sum * self.sum / self.sum_sq } else { 0.0 }
    }
}

/// One workgroup over `len` items fetched by `item`: strided loads folded per lane, then the
/// halving tree.
fn reduce_block(len: usize, item: impl Fn(usize) -> LseState) -> LseState {
    let mut lanes = [LseState::IDENTITY; WG];
    for (lane, slot) in lanes.iter_mut().enumerate() {
        for k in 0..PER_THREAD {
            let i = lane + k * WG;
            if i < len {
                *slot = slot.combine(item(i));
            }
        }
    }
    let mut stride = WG / 2;
    while stride > 0 {
        for lane in 0..stride {
            lanes[lane] = lanes[lane].combine(lanes[lane + stride]);
        }
        stride /= 2;
    }
    lanes[0]
}

/// Twin of `lse_partial`: one state per workgroup of [`BLOCK`] log-weights.
pub fn lse_partial_cpu(logw: &[f32]) -> Vec<LseState> {
    logw.par_chunks(BLOCK).map(|c| reduce_block(c.len(), |i| LseState::leaf(c[i]))).collect()
}

/// Twin of `lse_combine`.
pub fn lse_combine_cpu(states: &[LseState]) -> Vec<LseState> {
    states.par_chunks(BLOCK).map(|c| reduce_block(c.len(), |i| c[i])).collect()
}

/// The whole reduction as the runtime runs it: partials, then combines down to one state.
pub fn lse_reduce_cpu(logw: &[f32]) -> LseState {
    let mut states = lse_partial_cpu(logw);
    while states.len() > 1 {
        states = lse_combine_cpu(&states);
    }
    states.first().copied().unwrap_or(LseState::IDENTITY)
}

/// Twin of `normalize`.
pub fn normalize_cpu(logw: &[f32], log_total: f32, weights: &mut [f32]) {
    weights.par_iter_mut().zip(logw.par_iter()).for_each(|(w, &l)| {
        let s = LseState::leaf(l);
        *w = if s.sum > 0.0 { (s.max - log_total).exp() } else { 0.0 };
    });
}

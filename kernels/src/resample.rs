//! Systematic and stratified resampling: the CPU twin of `wgsl/resample.wgsl`.
//!
//! Tolerance: none. Quantisation, prefix sums and positions are integer arithmetic, so for the
//! same weights, seed, stream and counter the ancestors are identical on CPU and GPU.
//! Bias: weights are quantised to multiples of 2^-31, so a particle's offspring expectation
//! is off by at most N 2^-31 from N w_i (5e-3 at N = 1e7), and weights below 2^-31 are dropped.

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

use crate::philox;

pub const WG: usize = 256;
pub const PER_THREAD: usize = 4;
/// Items one scan workgroup covers.
pub const BLOCK: usize = WG * PER_THREAD;

/// WGSL `ScanParams`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct ScanParams {
    pub count: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

/// WGSL `SearchParams`: one window of outputs searched in one window of the prefix sums.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct SearchParams {
    /// Outputs in this window.
    pub count: u32,
    /// Global index of the window's first output.
    pub first_output: u32,
    /// T 2^32 / N in 32.32 fixed point.
    pub step_hi: u32,
    pub step_lo: u32,
    pub key_lo: u32,
    pub key_hi: u32,
    pub stream: u32,
    pub counter_lo: u32,
    pub counter_hi: u32,
    /// 0: systematic (one offset), 1: stratified (one offset per output).
    pub stratified: u32,
    /// Length of the bound prefix-sum window, its global sum offset and first particle.
    pub cum_len: u32,
    pub cum_base: u32,
    pub particle_base: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

/// Resampling scheme.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scheme {
    Systematic,
    Stratified,
}

/// q = floor(min(w, 1) 2^31), zero for w <= 0 or NaN.
#[inline]
pub fn quantize(w: f32) -> u32 {
    if w.is_nan() || w <= 0.0 {
        return 0;
    }
    (w.min(1.0) * 2_147_483_648.0).floor() as u32
}

/// Twin of `scan_weights` / `scan_u32`: block-local inclusive sums and block totals.
pub fn scan_blocks_cpu(items: &[u32]) -> (Vec<u32>, Vec<u32>) {
    let mut cum = vec![0u32; items.len()];
    let sums = cum
        .par_chunks_mut(BLOCK)
        .zip(items.par_chunks(BLOCK))
        .map(|(out, block)| {
            let mut running = 0u32;
            for (o, &q) in out.iter_mut().zip(block) {
                running = running.wrapping_add(q);
                *o = running;
            }
            running
        })
        .collect();
    (cum, sums)
}

/// Twin of `scan_add`.
pub fn scan_add_cpu(cum: &mut [u32], block_offsets: &[u32]) {
    cum.par_chunks_mut(BLOCK).enumerate().skip(1).for_each(|(b, out)| {
        let off = block_offsets[b - 1];
        out.iter_mut().for_each(|c| *c = c.wrapping_add(off));
    });
}

/// The full inclusive prefix sum as the runtime runs it (block scans, recursive on totals).
pub fn inclusive_scan_cpu(items: &[u32]) -> Vec<u32> {
    let (mut cum, sums) = scan_blocks_cpu(items);
    if sums.len() > 1 {
        let offsets = inclusive_scan_cpu(&sums);
        scan_add_cpu(&mut cum, &offsets);
    }
    cum
}

/// Quantised inclusive prefix sum of weights.
pub fn weight_prefix_cpu(weights: &[f32]) -> Vec<u32> {
    let q: Vec<u32> = weights.par_iter().map(|&w| quantize(w)).collect();
    inclusive_scan_cpu(&q)
}

/// 32.32 fixed-point T / N, as (hi, lo).
pub fn step_fixed(total: u32, n: u32) -> (u32, u32) {
    let s = (u64::from(total) << 32) / u64::from(n.max(1));
    ((s >> 32) as u32, s as u32)
}

/// floor((j + u 2^-32) * step): mirrors the WGSL `position`.
#[inline]
pub fn position(j: u32, u: u32, step_hi: u32, step_lo: u32) -> u32 {
    let (js_hi, js_lo) = philox::mul_wide(j, step_lo);
    let (us_hi, us_lo) = philox::mul_wide(u, step_hi);
    let (uu_hi, _) = philox::mul_wide(u, step_lo);
    let (f1, c1) = js_lo.overflowing_add(us_lo);
    let (_, c2) = f1.overflowing_add(uu_hi);
    j.wrapping_mul(step_hi).wrapping_add(js_hi).wrapping_add(us_hi).wrapping_add(u32::from(c1) + u32::from(c2))
}

/// The random offset word of output j.
#[inline]
pub fn offset_bits(p: &SearchParams, j: u32) -> u32 {
    let key = [p.key_lo, p.key_hi];
    let ctr = [p.counter_lo, p.counter_hi];
    if p.stratified == 0 {
        philox::draw(key, p.stream, ctr, 0)[0]
    } else {
        philox::draw(key, p.stream, ctr, j / 4)[(j % 4) as usize]
    }
}

/// Global position of output j.
#[inline]
pub fn output_position(p: &SearchParams, j: u32) -> u32 {
    position(j, offset_bits(p, j), p.step_hi, p.step_lo)
}

/// Twin of `search` over one window: `cum` is the bound prefix-sum window, `ancestors` the
/// bound output window; outputs whose position lies outside `cum` are left untouched.
pub fn search_cpu(p: &SearchParams, cum: &[u32], ancestors: &mut [u32]) {
    let cum = &cum[..p.cum_len as usize];
    let owned_total = cum[cum.len() - 1];
    ancestors[..p.count as usize].par_iter_mut().enumerate().for_each(|(t, a)| {
        let pos = output_position(p, p.first_output + t as u32).wrapping_sub(p.cum_base);
        if pos < owned_total {
            *a = p.particle_base + cum.partition_point(|&c| c <= pos) as u32;
        }
    });
}

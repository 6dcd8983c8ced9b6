//! Junction-tree table work for a batch of evidence cases: the CPU twin of
//! `wgsl/table_ops.wgsl`. Generic over the float type, so that the same steps run in f64 for
//! exact single cases (bel's reference path) and in f32 to mirror the GPU.
//!
//! A [`TableOp`] is one step of a propagation plan. Its projection maps entry `s` of a
//! separator (or of one variable, or of the empty set) to the clique entries
//! `base[s] + comp[k]`, `k` over the complement; both index lists live in one `u32` buffer.
//! [`marginalize`] sums each gather in the GPU's order (one lane's loop over `k`, or for a long
//! gather the 64 lanes' strided sums folded by halving), then divides by the
//! largest sum (so messages stay near 1 and f32 does not underflow over many absorptions) and
//! returns its log; [`absorb`] multiplies every clique entry by `message[s] / divisor[s]`.
//!
//! Tolerance of the f32 GPU path against the f64 twin: the same sums in the same order, so the
//! difference is f32 rounding, about 1e-6 relative per step; marginals agree to 1e-4
//! absolute and `log P(evidence)` to 1e-4 relative on the bundled networks (tested).

use bytemuck::{Pod, Zeroable};
use num_traits::Float;
use rayon::prelude::*;

/// Threads per workgroup; `marginalize` runs one workgroup per case.
pub const WG: usize = 64;
/// An absent divisor or log slot.
pub const NONE: u32 = u32::MAX;
/// The log written for a message that is all zeros: below the log of any positive f32.
pub const LOG_ZERO: f32 = -3.0e38;
/// Entry of each case's messages that holds the last marginalisation's scale (a plan's
/// messages start after it).
pub const SCRATCH: usize = 0;

/// WGSL `TableOp`: one step, for `cases` cases of `arena_len` clique entries, `message_len`
/// message entries and `log_len` log slots each. Offsets are in entries.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct TableOp {
    pub cases: u32,
    pub arena_len: u32,
    pub message_len: u32,
    pub log_len: u32,
    pub clique: u32,
    pub sep_len: u32,
    pub comp_len: u32,
    pub base_at: u32,
    pub comp_at: u32,
    pub message: u32,
    pub divisor: u32,
    pub log_slot: u32,
}

/// Gathers below this many entries run on one thread; above it the separator entries are
/// shared out, as the GPU's lanes share them.
const PARALLEL_ENTRIES: usize = 1 << 16;

fn projection<'a>(op: &TableOp, index: &'a [u32]) -> (&'a [u32], &'a [u32]) {
    let base = &index[op.base_at as usize..][..op.sep_len as usize];
    let comp = &index[op.comp_at as usize..][..op.comp_len as usize];
    (base, comp)
}

/// One case's marginalisation (the GPU's `gather`, `scale` and `divide`): writes the scaled message into `messages[op.message..]` and
/// returns `ln(largest sum)`, or `None` when every sum is 0.
pub fn marginalize<T: Float + Send + Sync>(op: &TableOp, index: &[u32], arena: &[T], messages: &mut [T]) -> Option<T> {
    let (base, comp) = projection(op, index);
    let clique = &arena[op.clique as usize..];
    let out = &mut messages[op.message as usize..][..base.len()];
    let gather = |b: u32| {
        if comp.len() < WG {
            return comp.iter().fold(T::zero(), |v, &k| v + clique[(b + k) as usize]);
        }
        // The long gather's order on the GPU: lane sums over strides of WG, then halving.
        // Lane l adds entries l, l + WG, l + 2 WG, ... in that order, as each GPU lane does;
        // all the lanes advance together, so the gather is one pass over its entries (a pass
        // per lane read each cache line 8 times once a gather outgrew the cache).
        let mut lanes = [T::zero(); WG];
        let mut rows = comp.chunks_exact(WG);
        for row in &mut rows {
            for (lane, &k) in lanes.iter_mut().zip(row) {
                *lane = *lane + clique[(b + k) as usize];
            }
        }
        for (lane, &k) in lanes.iter_mut().zip(rows.remainder()) {
            *lane = *lane + clique[(b + k) as usize];
        }
        let mut half = WG / 2;
        while half > 0 {
            for l in 0..half {
                lanes[l] = lanes[l] + lanes[l + half];
            }
            half /= 2;
        }
        lanes[0]
    };
    if base.len() * comp.len() >= PARALLEL_ENTRIES && base.len() > 1 {
        out.par_iter_mut().zip(base.par_iter()).for_each(|(o, &b)| *o = gather(b));
    } else {
        out.iter_mut().zip(base).for_each(|(o, &b)| *o = gather(b));
    }
    let top = out.iter().fold(T::zero(), |m, &v| m.max(v));
    messages[SCRATCH] = top;
    let out = &mut messages[op.message as usize..][..base.len()];
    if top > T::zero() {
        out.iter_mut().for_each(|v| *v = *v / top);
        Some(top.ln())
    } else {
        out.iter_mut().for_each(|v| *v = T::zero());
        None
    }
}

/// One case's `absorb`.
pub fn absorb<T: Float>(op: &TableOp, index: &[u32], arena: &mut [T], messages: &[T]) {
    let (base, comp) = projection(op, index);
    let clique = &mut arena[op.clique as usize..];
    let num = &messages[op.message as usize..][..base.len()];
    let den = (op.divisor != NONE).then(|| &messages[op.divisor as usize..][..base.len()]);
    for (s, &b) in base.iter().enumerate() {
        let ratio = match den {
            Some(d) if d[s] > T::zero() => num[s] / d[s],
            Some(_) => T::zero(),
            None => num[s],
        };
        for &k in comp {
            let e = &mut clique[(b + k) as usize];
            *e = *e * ratio;
        }
    }
}

/// Whether a step gathers (`marginalize`) or scatters (`absorb`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Step {
    Marginalize,
    Absorb,
}

/// Runs a whole plan on each case: every case's arena starts as `potentials`; `messages` holds
/// each case's `message_len` entries (evidence likelihoods already in place) and `logs` its
/// `log_len` slots, written as [`LOG_ZERO`] where a message is all 0. Cases run in parallel,
/// each thread reusing one arena; a single case shares out its large gathers instead.
pub fn run_plan<T: Float + Send + Sync>(
    steps: &[(Step, TableOp)],
    index: &[u32],
    potentials: &[T],
    messages: &mut [T],
    logs: &mut [T],
) {
    let Some((_, first)) = steps.first() else { return };
    let (m, l) = ((first.message_len as usize).max(1), (first.log_len as usize).max(1));
    let log_zero = T::from(LOG_ZERO).unwrap_or(T::neg_infinity());
    let run = |arena: &mut Vec<T>, (msg, log): (&mut [T], &mut [T])| {
        arena.clear();
        arena.extend_from_slice(potentials);
        for (step, op) in steps {
            match step {
                Step::Marginalize => {
                    let got = marginalize(op, index, arena, msg);
                    if op.log_slot != NONE {
                        log[op.log_slot as usize] = got.unwrap_or(log_zero);
                    }
                }
                Step::Absorb => absorb(op, index, arena, msg),
            }
        }
    };
    if messages.len() > m {
        messages.par_chunks_mut(m).zip(logs.par_chunks_mut(l)).for_each_init(Vec::new, run);
    } else {
        let mut arena = Vec::new();
        messages.chunks_mut(m).zip(logs.chunks_mut(l)).for_each(|case| run(&mut arena, case));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A long gather sums in the GPU's order bit for bit: lane `l` over entries `l + WG j` in
    /// increasing `j`, then the lanes folded by halving.
    #[test]
    fn a_long_gather_sums_in_the_gpus_order() {
        let n = 1000u32;
        // Offsets in a scrambled order, and values whose f32 sums depend on the order.
        let comp: Vec<u32> = (0..n).map(|i| (i * 389) % n).collect();
        let arena: Vec<f32> = (0..n).map(|i| 1.0 + ((i * 7919) % 1000) as f32 * 1e-3 + (i % 3) as f32 * 1e4).collect();
        let mut index = vec![0u32];
        index.extend(&comp);
        let op = TableOp { sep_len: 1, comp_len: n, base_at: 0, comp_at: 1, message: 1, ..TableOp::default() };
        let mut messages = vec![0.0f32; 2];
        marginalize(&op, &index, &arena, &mut messages).unwrap();
        let mut lanes = [0.0f32; WG];
        for (l, lane) in lanes.iter_mut().enumerate() {
            for &k in comp[l..].iter().step_by(WG) {
                *lane += arena[k as usize];
            }
        }
        let mut half = WG / 2;
        while half > 0 {
            for l in 0..half {
                lanes[l] += lanes[l + half];
            }
            half /= 2;
        }
        // The message is the sum over the largest sum: 1 here; the scale holds the sum.
        assert_eq!(messages[SCRATCH].to_bits(), lanes[0].to_bits());
    }
}

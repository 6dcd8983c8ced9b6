//! One Kalman step for a batch of Gaussians (`wgsl/kalman.wgsl`): the per-particle update of
//! Rao-Blackwellised particle filtering, and of any batch of hypotheses that share a few
//! linear-Gaussian systems. Item `i` holds the previous slice's mean `m` and covariance `P`
//! (`dim + dim^2` floats); it is predicted through its system, `m' = A m + b`,
//! `P' = (A P) A^T + Q`, then conditioned exactly on each of its observed components in turn:
//! with `g = P'[:, c]`, `s = g[c]` and `r = y - m'[c]`, `m' += g r / s`,
//! `P' -= g g^T / s`, then `m'[c] = y` and row and column `c` set to 0 (what exact conditioning
//! gives, without f32 residue). `(r, s)` of every observation is returned: the host forms the
//! log density `-(r^2 / s + ln s + ln 2 pi) / 2` from them in f64.
//!
//! One workgroup of [`WG`] threads per item, `dim` at most [`MAX_DIM`].
//!
//! Tolerance: f32 on both sides with the same operations in the same order (each dot product
//! summed over `k` ascending); a GPU that fuses the multiply-adds differs by a few ulps per
//! step. Against an f64 filter the relative error grows with the conditioning of `P`; on the
//! bundled models it stays below `1e-4` of the state's scale per step (tested in the host).

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

/// Threads per workgroup (one workgroup per item).
pub const WG: u32 = 64;
/// The largest state dimension (the workgroup's column buffer).
pub const MAX_DIM: usize = 256;
/// An unused observation slot.
pub const EMPTY: u32 = u32::MAX;

/// WGSL `KalmanParams`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct KalmanParams {
    pub items: u32,
    pub dim: u32,
    /// Observation slots per item.
    pub observed: u32,
    /// The window's first item (`system_of`, the observations and the innovations are bound
    /// whole; the states and the scratch per window).
    pub first: u32,
}

/// Floats per system: `A` (`dim x dim`), `b` (`dim`), `Q` (`dim x dim`).
pub fn system_len(dim: usize) -> usize {
    2 * dim * dim + dim
}

/// Floats per item's state: the mean, then the covariance.
pub fn state_len(dim: usize) -> usize {
    dim + dim * dim
}

/// One item: `prior` its previous state, `sys` its system, `obs` its `(component, value)`
/// slots ([`EMPTY`] unused); writes `out` (its new state) and `innov` (per slot `(r, s)`;
/// untouched for an unused slot), with `work` and `column` as scratch. Terms of a zero
/// coefficient of `A` are skipped on both sides (adding `0 * x` changes no finite sum), which
/// makes the sparse systems of real models cheap.
pub fn kalman_item(
    dim: usize,
    sys: &[f32],
    prior: &[f32],
    obs: (&[u32], &[f32]),
    (out, innov): (&mut [f32], &mut [[f32; 2]]),
    (work, column): (&mut Vec<f32>, &mut Vec<f32>),
) {
    let n = dim;
    let nn = n * n;
    let (a, rest) = sys.split_at(nn);
    let (b, q) = rest.split_at(n);
    let (m, p) = prior.split_at(n);
    work.resize(nn, 0.0);
    column.resize(n, 0.0);
    // Entry (i, j) of each product sums over k ascending, as the WGSL does; the loops run by
    // rows here only to spare the index arithmetic.
    for (i, w_row) in work.chunks_exact_mut(n).enumerate() {
        let a_row = &a[i * n..(i + 1) * n];
        for (j, w) in w_row.iter_mut().enumerate() {
            let mut acc = 0.0f32;
            for (k, &x) in a_row.iter().enumerate() {
                if x != 0.0 {
                    acc += x * p[k * n + j];
                }
            }
            *w = acc;
        }
    }
    let (mean, cov) = out.split_at_mut(n);
    for (i, mi) in mean.iter_mut().enumerate() {
        let mut acc = b[i];
        for (&x, &mk) in a[i * n..(i + 1) * n].iter().zip(m) {
            if x != 0.0 {
                acc += x * mk;
            }
        }
        *mi = acc;
    }
    for (i, c_row) in cov.chunks_exact_mut(n).enumerate() {
        let w_row = &work[i * n..(i + 1) * n];
        for (j, c) in c_row.iter_mut().enumerate() {
            let mut acc = q[i * n + j];
            for (&wk, &x) in w_row.iter().zip(&a[j * n..(j + 1) * n]) {
                if x != 0.0 {
                    acc += wk * x;
                }
            }
            *c = acc;
        }
    }
    for (slot, (&c, &value)) in obs.0.iter().zip(obs.1).enumerate() {
        let c = c as usize;
        if c >= n {
            continue;
        }
        for i in 0..n {
            column[i] = cov[i * n + c];
        }
        let r = value - mean[c];
        let s = column[c];
        innov[slot] = [r, s];
        let gain = r / s;
        for (mi, &ci) in mean.iter_mut().zip(column.iter()) {
            *mi += ci * gain;
        }
        for (c_row, &ci) in cov.chunks_exact_mut(n).zip(column.iter()) {
            for (x, &cj) in c_row.iter_mut().zip(column.iter()) {
                *x -= ci * cj / s;
            }
        }
        for i in 0..n {
            cov[i * n + c] = 0.0;
            cov[c * n + i] = 0.0;
        }
        mean[c] = value;
    }
}

/// [`kalman_item`] for every item, in parallel: `systems` packed [`system_len`] apart,
/// `system_of` one index per item, `states` and `out` [`state_len`] apart, `obs_index` and
/// `obs_value` `observed` slots per item (at least 1: a batch without observations passes
/// one [`EMPTY`] slot each), `innov` one pair per slot.
#[allow(clippy::too_many_arguments)]
pub fn kalman_cpu(
    dim: usize,
    observed: usize,
    systems: &[f32],
    system_of: &[u32],
    states: &[f32],
    obs_index: &[u32],
    obs_value: &[f32],
    out: &mut [f32],
    innov: &mut [[f32; 2]],
) {
    let (sl, st) = (system_len(dim), state_len(dim));
    if st == 0 {
        return;
    }
    let items = out.par_chunks_mut(st).zip(innov.par_chunks_mut(observed.max(1))).enumerate();
    items.for_each_init(
        || (Vec::new(), Vec::new()),
        |scratch, (i, (o, inn))| {
            let s = system_of[i] as usize * sl;
            let slots = i * observed..(i + 1) * observed;
            let (work, column) = scratch;
            kalman_item(
                dim,
                &systems[s..s + sl],
                &states[i * st..(i + 1) * st],
                (&obs_index[slots.clone()], &obs_value[slots]),
                (o, inn),
                (work, column),
            );
        },
    );
}

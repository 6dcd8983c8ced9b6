use bel_kernels::LOGSUMEXP;
use bel_kernels::logsumexp::{BLOCK, LseParams, LseState, NormalizeParams, lse_reduce_cpu, normalize_cpu};

use crate::runtime::{Binding, Engine, Gpu, Result, dispatch, invalid};

/// Window granule of the reduction: 16 workgroup blocks, so the state array's binding offset
/// (16 bytes per block) stays a multiple of 256 bytes.
const GRANULE: usize = 16 * BLOCK;

/// Normalised weights of a set of log-weights.
#[derive(Clone, Debug)]
pub struct Normalized {
    /// ln sum_i exp(l_i).
    pub log_total: f32,
    /// Effective sample size (sum w)^2 / sum w^2, in [1, n].
    pub ess: f32,
    /// w_i = exp(l_i - log_total), summing to 1.
    pub weights: Vec<f32>,
}

fn checked(state: LseState, n: usize) -> Result<LseState> {
    if state.invalid > 0 {
        return Err(invalid(format!("{} of {n} log-weights are NaN or +inf", state.invalid)));
    }
    if state.sum <= 0.0 || state.sum.is_nan() {
        return Err(invalid(format!("all {n} weights are zero (every log-weight is -inf)")));
    }
    Ok(state)
}

impl Engine {
    /// The reduction state of `logw` (LSE and ESS), validated: empty input, NaN or +inf, and
    /// all-zero weights are errors.
    pub fn log_sum_exp(&self, logw: &[f32]) -> Result<LseState> {
        if logw.is_empty() {
            return Err(invalid("no log-weights to reduce"));
        }
        let state = self.run(
            (),
            |()| Ok(lse_reduce_cpu(logw)),
            |gpu, ()| {
                let l = gpu.upload(logw);
                let s = gpu_reduce(gpu, &l, logw.len())?;
                gpu.recycle([l]);
                Ok(s)
            },
        )?;
        checked(state, logw.len())
    }

    /// Normalised weights, log-normaliser and effective sample size of `logw`.
    pub fn normalize_log_weights(&self, logw: &[f32]) -> Result<Normalized> {
        if logw.is_empty() {
            return Err(invalid("no log-weights to normalise"));
        }
        let n = logw.len();
        let cpu = |()| {
            let state = checked(lse_reduce_cpu(logw), n)?;
            let mut weights = vec![0f32; n];
            normalize_cpu(logw, state.log_total(), &mut weights);
            Ok(Normalized { log_total: state.log_total(), ess: state.ess(), weights })
        };
        self.run((), cpu, |gpu, ()| {
            let l = gpu.upload(logw);
            let state = checked(gpu_reduce(gpu, &l, n)?, n)?;
            let w = gpu.storage(4 * n as u64);
            let mut enc = gpu.encoder();
            let per = dispatch::items_per_window(gpu.max_binding_bytes(), 4, BLOCK);
            for (s, e) in dispatch::windows(n, per, BLOCK) {
                let m = (e - s) as u64;
                let p = NormalizeParams { count: m as u32, log_total: state.log_total(), pad0: 0, pad1: 0 };
                let b = [
                    Binding { index: 1, buffer: &l, offset: 4 * s as u64, size: 4 * m },
                    Binding { index: 5, buffer: &w, offset: 4 * s as u64, size: 4 * m },
                ];
                gpu.record(&mut enc, (&LOGSUMEXP, "normalize"), 4, &p, &b, (m as u32).div_ceil(256))?;
            }
            let mut read = gpu.submit_and_read::<f32>(enc, &[(&w, 0, 4 * n as u64)])?;
            gpu.recycle([l, w]);
            Ok(Normalized { log_total: state.log_total(), ess: state.ess(), weights: read.remove(0) })
        })
    }
}

/// `lse_partial` over windows of the input, then `lse_combine` levels down to one state.
fn gpu_reduce(gpu: &Gpu, logw: &wgpu::Buffer, n: usize) -> Result<LseState> {
    let mut enc = gpu.encoder();
    let per_leaf = dispatch::items_per_window(gpu.max_binding_bytes(), 4, GRANULE);
    let per_state = dispatch::items_per_window(gpu.max_binding_bytes(), 16, GRANULE);
    let mut count = n.div_ceil(BLOCK);
    let mut states = gpu.storage(16 * count as u64);
    for (s, e) in dispatch::windows(n, per_leaf, GRANULE) {
        let m = (e - s) as u64;
        let p = LseParams { count: m as u32, pad0: 0, pad1: 0, pad2: 0 };
        let blocks = m.div_ceil(BLOCK as u64);
        let b = [
            Binding { index: 1, buffer: logw, offset: 4 * s as u64, size: 4 * m },
            Binding { index: 3, buffer: &states, offset: 16 * (s / BLOCK) as u64, size: 16 * blocks },
        ];
        gpu.record(&mut enc, (&LOGSUMEXP, "lse_partial"), 0, &p, &b, blocks as u32)?;
    }
    let mut spent = Vec::new();
    while count > 1 {
        let next_count = count.div_ceil(BLOCK);
        let next = gpu.storage(16 * next_count as u64);
        for (s, e) in dispatch::windows(count, per_state, GRANULE) {
            let m = (e - s) as u64;
            let p = LseParams { count: m as u32, pad0: 0, pad1: 0, pad2: 0 };
            let blocks = m.div_ceil(BLOCK as u64);
            let b = [
                Binding { index: 2, buffer: &states, offset: 16 * s as u64, size: 16 * m },
                Binding { index: 3, buffer: &next, offset: 16 * (s / BLOCK) as u64, size: 16 * blocks },
            ];
            gpu.record(&mut enc, (&LOGSUMEXP, "lse_combine"), 0, &p, &b, blocks as u32)?;
        }
        spent.push(std::mem::replace(&mut states, next));
        count = next_count;
    }
    let read = gpu.submit_and_read::<LseState>(enc, &[(&states, 0, 16)])?;
    spent.push(states);
    gpu.recycle(spent);
    Ok(read[0][0])
}

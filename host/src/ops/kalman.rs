use bel_kernels::KALMAN;
use bel_kernels::kalman::{EMPTY, KalmanParams, MAX_DIM, kalman_cpu, state_len, system_len};

use rayon::prelude::*;

use crate::runtime::{BelError, Binding, Engine, Result, dispatch, invalid};

/// A batch of Kalman steps (see [`bel_kernels::kalman`]): `items` Gaussians of dimension
/// `dim`, each with the index of its linear-Gaussian system and `observed` observation slots.
#[derive(Clone, Copy, Debug)]
pub struct KalmanBatch<'a> {
    pub dim: usize,
    /// `A`, `b`, `Q` of each system, [`system_len`] floats apart.
    pub systems: &'a [f32],
    /// Per item: the index of its system.
    pub system_of: &'a [u32],
    /// Per item: the previous mean, then covariance ([`state_len`] floats).
    pub states: &'a [f32],
    /// Observation slots per item.
    pub observed: usize,
    /// Per item and slot: the observed component, or [`EMPTY`].
    pub obs_index: &'a [u32],
    /// Per item and slot: the observed value.
    pub obs_value: &'a [f32],
}

/// What a batch of Kalman steps gives back.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct KalmanOut {
    /// Per item: the new mean, then covariance.
    pub states: Vec<f32>,
    /// Per item and slot: the innovation and its predicted variance (0s for an empty slot).
    pub innovations: Vec<[f32; 2]>,
}

fn validate(b: &KalmanBatch<'_>) -> Result<usize> {
    if !(1..=MAX_DIM).contains(&b.dim) {
        return Err(invalid(format!("Kalman step: dimension {} outside 1..={MAX_DIM}", b.dim)));
    }
    let (sl, st) = (system_len(b.dim), state_len(b.dim));
    if b.systems.is_empty() || !b.systems.len().is_multiple_of(sl) {
        return Err(invalid(format!("Kalman step: {} system floats are not whole systems of {sl}", b.systems.len())));
    }
    let systems = b.systems.len() / sl;
    let items = b.system_of.len();
    if items > u32::MAX as usize {
        return Err(BelError::TooLarge { what: "Kalman batch".into(), needed: items as u64, limit: u32::MAX.into() });
    }
    let slots = items.checked_mul(b.observed).ok_or_else(|| invalid("Kalman step: items x slots overflows"))?;
    let states = items.checked_mul(st).ok_or_else(|| invalid("Kalman step: items x state overflows"))?;
    if b.states.len() != states || b.obs_index.len() != slots || b.obs_value.len() != slots {
        return Err(invalid(format!(
            "Kalman step: {items} items of dimension {} with {} slots need {states} state floats and {slots} observations; got {}, {} and {}",
            b.dim,
            b.observed,
            b.states.len(),
            b.obs_index.len(),
            b.obs_value.len()
        )));
    }
    if let Some(i) = b.system_of.iter().position(|&s| s as usize >= systems) {
        return Err(invalid(format!("Kalman step: item {i} names system {} of {systems}", b.system_of[i])));
    }
    if let Some(k) = b.obs_index.iter().position(|&c| c != EMPTY && c as usize >= b.dim) {
        return Err(invalid(format!(
            "Kalman step: item {} observes component {} of {}",
            k / b.observed,
            b.obs_index[k],
            b.dim
        )));
    }
    let finite = |v: &[f32]| v.par_iter().all(|x| x.is_finite());
    let observed_finite = b.obs_index.par_iter().zip(b.obs_value).all(|(&c, v)| c == EMPTY || v.is_finite());
    if !(finite(b.systems) && finite(b.states) && observed_finite) {
        return Err(invalid("Kalman step: a system, state or observed value is NaN or infinite"));
    }
    Ok(items)
}

impl Engine {
    /// One Kalman step of every item of `batch`: prediction through its system, then exact
    /// conditioning on its observed components (see [`bel_kernels::kalman`] for the method
    /// and its tolerance). Shapes, indices and finiteness are checked up front; the items are
    /// split into windows past the binding limit.
    pub fn kalman_step(&self, batch: &KalmanBatch<'_>) -> Result<KalmanOut> {
        let items = validate(batch)?;
        let (dim, st) = (batch.dim, state_len(batch.dim));
        // The kernel and its twin take at least one slot per item.
        let (slots, index, value): (usize, std::borrow::Cow<[u32]>, std::borrow::Cow<[f32]>) = if batch.observed == 0 {
            (1, vec![EMPTY; items].into(), vec![0.0; items].into())
        } else {
            (batch.observed, batch.obs_index.into(), batch.obs_value.into())
        };
        let cpu = |()| {
            let mut out = KalmanOut { states: vec![0.0; items * st], innovations: vec![[0.0; 2]; items * slots] };
            kalman_cpu(
                dim,
                slots,
                batch.systems,
                batch.system_of,
                batch.states,
                &index,
                &value,
                &mut out.states,
                &mut out.innovations,
            );
            Ok(out)
        };
        let mut out = self.run((), cpu, |gpu, ()| {
            if items == 0 {
                return Ok(KalmanOut::default());
            }
            let sys = gpu.upload(batch.systems);
            let (of, prior) = (gpu.upload(batch.system_of), gpu.upload(batch.states));
            let (idx, val) = (gpu.upload(&index), gpu.upload(&value));
            let post = gpu.storage(4 * (items * st) as u64);
            // Only the states and the scratch are windowed; a window's first item keeps their
            // byte offsets on the binding alignment.
            let granule = 256 / gcd(256, 4 * st);
            let per = dispatch::items_per_window(gpu.max_binding_bytes(), 4 * st, granule);
            let work = gpu.storage(4 * (per.min(items) * dim * dim) as u64);
            let innov = gpu.upload(&vec![[0.0f32; 2]; items * slots]);
            let mut enc = gpu.encoder();
            for (s, e) in dispatch::windows(items, per, granule) {
                let (s64, m) = (s as u64, (e - s) as u64);
                let st64 = st as u64;
                let params = KalmanParams { items: m as u32, dim: dim as u32, observed: slots as u32, first: s as u32 };
                let bindings = [
                    Binding::whole(1, &sys, 4 * batch.systems.len() as u64),
                    Binding::whole(2, &of, 4 * items as u64),
                    Binding { index: 3, buffer: &prior, offset: 4 * st64 * s64, size: 4 * st64 * m },
                    Binding::whole(4, &idx, 4 * (items * slots) as u64),
                    Binding::whole(5, &val, 4 * (items * slots) as u64),
                    Binding { index: 6, buffer: &post, offset: 4 * st64 * s64, size: 4 * st64 * m },
                    Binding::whole(7, &work, 4 * m * (dim * dim) as u64),
                    Binding::whole(8, &innov, 8 * (items * slots) as u64),
                ];
                gpu.record(&mut enc, (&KALMAN, "kalman_step"), 0, &params, &bindings, m as u32)?;
            }
            let ranges = [(&post, 0, 4 * (items * st) as u64), (&innov, 0, 8 * (items * slots) as u64)];
            let mut read = gpu.submit_and_read::<f32>(enc, &ranges)?;
            gpu.recycle([sys, of, prior, idx, val, post, work, innov]);
            let innovations = read.pop().unwrap_or_default().chunks_exact(2).map(|p| [p[0], p[1]]).collect();
            Ok(KalmanOut { states: read.pop().unwrap_or_default(), innovations })
        })?;
        if batch.observed == 0 {
            out.innovations.clear();
        }
        Ok(out)
    }
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { gcd(b, a % b) }
}

//! Hybrid DBN tracking from C: read a hybrid 2TBN (bel's DBN JSON with a `continuous`
//! section, or `"rwgs"`, the diagnosis plant), draw seeded runs from it, and filter batches of
//! sequences with any of `bel track`'s hybrid methods. Evidence is dense: state indices with
//! -1 for an unobserved discrete variable, values with NaN for an unobserved continuous one.
//! A slice's discrete evidence holds the 2TBN's discrete variables, then the model's softmax
//! sensors (`bel_hybrid_sensors`: discrete readings of continuous variables, which have no
//! marginals of their own), as `bel sample`'s columns and `bel track`'s CSV do.

use std::ffi::{CString, c_char};
use std::path::Path;

use bel::Engine;
use bel::dbn::hybrid::run::{self as hybrid_run, Method};
use bel::dbn::hybrid::sequences::{self, HybridSequence};
use bel::dbn::hybrid::{HybridDbn, HybridSlice};

use super::{BelEngine, BelStatus, bel_error, guard, null, text};

/// A hybrid dynamic Bayesian network with its variable and state names.
pub struct BelHybrid {
    net: HybridDbn,
    /// The discrete evidence entries: the 2TBN's variables, then the softmax sensors.
    discrete: Vec<(CString, Vec<CString>)>,
    /// How many of them are the 2TBN's variables (those with marginals).
    variables: usize,
    continuous: Vec<CString>,
}

fn c_name(s: &str) -> Result<CString, (BelStatus, String)> {
    CString::new(s).map_err(|_| (BelStatus::InvalidInput, format!("the name {s:?} holds NUL")))
}

/// `n` entries at `p`: empty when `n` is 0 (`p` may then be null), an error when `p` is null.
///
/// # Safety
/// When `n > 0`, `p` is null or points to `n` entries.
unsafe fn input<'a, T>(p: *const T, n: usize) -> Result<&'a [T], (BelStatus, String)> {
    match n {
        0 => Ok(&[]),
        _ if p.is_null() => Err(null("an input array")),
        // SAFETY: as documented.
        _ => Ok(unsafe { std::slice::from_raw_parts(p, n) }),
    }
}

/// [`input`] for an array the call writes.
///
/// # Safety
/// When `n > 0`, `p` is null or points to `n` writable entries no other reference holds.
unsafe fn output<'a, T>(p: *mut T, n: usize) -> Result<&'a mut [T], (BelStatus, String)> {
    match n {
        0 => Ok(&mut []),
        _ if p.is_null() => Err(null("an output array")),
        // SAFETY: as documented.
        _ => Ok(unsafe { std::slice::from_raw_parts_mut(p, n) }),
    }
}

/// Reads the hybrid DBN `model` names: a DBN JSON file with a `continuous` section
/// (optionally .gz), or `"rwgs"` for the diagnosis plant of 8 discrete and 176 continuous
/// variables per slice. `*out` receives the handle.
///
/// # Safety
/// `model` is a NUL-terminated string and `out` a valid pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_hybrid_open(model: *const c_char, out: *mut *mut BelHybrid) -> BelStatus {
    guard(|| {
        if out.is_null() {
            return Err(null("out"));
        }
        // SAFETY: the caller passes a NUL-terminated string.
        let model = unsafe { text(model, "model") }?;
        let net = if model == "rwgs" {
            bel::diagnosis::plant(&bel::diagnosis::PlantConfig::default()).map_err(bel_error)?.net
        } else {
            bel::dbn::json::read_hybrid(Path::new(model)).map_err(bel_error)?
        };
        let discrete = (0..net.evidence_cardinalities().len())
            .map(|v| {
                let (name, states, _) = net.evidence_entry(v);
                Ok((c_name(name)?, states.iter().map(|s| c_name(s)).collect::<Result<_, _>>()?))
            })
            .collect::<Result<_, _>>()?;
        let variables = net.discrete.variables.len();
        let continuous = net.continuous.iter().map(|c| c_name(&c.name)).collect::<Result<_, _>>()?;
        // SAFETY: `out` was checked non-null.
        unsafe { *out = Box::into_raw(Box::new(BelHybrid { net, discrete, variables, continuous })) };
        Ok(())
    })
}

/// Frees a hybrid DBN (null is ignored).
///
/// # Safety
/// `h` is null or a handle from [`bel_hybrid_open`] not yet freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_hybrid_free(h: *mut BelHybrid) {
    if !h.is_null() {
        // SAFETY: the handle came from Box::into_raw and is freed once.
        drop(unsafe { Box::from_raw(h) });
    }
}

/// # Safety
/// `h` is null or a live handle.
unsafe fn hybrid<'a>(h: *const BelHybrid) -> Result<&'a BelHybrid, (BelStatus, String)> {
    // SAFETY: a live handle points to a BelHybrid.
    unsafe { h.as_ref() }.ok_or_else(|| null("hybrid DBN"))
}

/// The number of discrete variables per slice, those `bel_hybrid_track` gives marginals of
/// (0 for a null handle).
///
/// # Safety
/// `h` is null or a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_hybrid_discrete(h: *const BelHybrid) -> usize {
    // SAFETY: as documented.
    unsafe { h.as_ref() }.map_or(0, |h| h.variables)
}

/// The number of softmax sensors per slice (0 for a null handle): discrete entries
/// `bel_hybrid_discrete(h)` onwards of a slice's evidence, named and counted by
/// `bel_hybrid_discrete_name` and `bel_hybrid_states` like the variables before them.
///
/// # Safety
/// `h` is null or a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_hybrid_sensors(h: *const BelHybrid) -> usize {
    // SAFETY: as documented.
    unsafe { h.as_ref() }.map_or(0, |h| h.discrete.len() - h.variables)
}

/// The number of continuous variables per slice (0 for a null handle).
///
/// # Safety
/// `h` is null or a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_hybrid_continuous(h: *const BelHybrid) -> usize {
    // SAFETY: as documented.
    unsafe { h.as_ref() }.map_or(0, |h| h.continuous.len())
}

/// The number of states of discrete entry `v` (a variable, or a sensor from
/// `bel_hybrid_discrete(h)` on; 0 when out of range or null).
///
/// # Safety
/// `h` is null or a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_hybrid_states(h: *const BelHybrid, v: usize) -> usize {
    // SAFETY: as documented.
    unsafe { h.as_ref() }.and_then(|h| h.discrete.get(v)).map_or(0, |(_, s)| s.len())
}

/// The name of discrete entry `v` (a variable, or a sensor from `bel_hybrid_discrete(h)`
/// on), or of its state `s` when `s` is not `SIZE_MAX`; null when out of range. Valid while
/// the handle lives.
///
/// # Safety
/// `h` is null or a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_hybrid_discrete_name(h: *const BelHybrid, v: usize, s: usize) -> *const c_char {
    // SAFETY: as documented.
    let Some((name, states)) = unsafe { h.as_ref() }.and_then(|h| h.discrete.get(v)) else {
        return std::ptr::null();
    };
    if s == usize::MAX { name.as_ptr() } else { states.get(s).map_or(std::ptr::null(), |c| c.as_ptr()) }
}

/// The name of continuous variable `c`; null when out of range. Valid while the handle lives.
///
/// # Safety
/// `h` is null or a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_hybrid_continuous_name(h: *const BelHybrid, c: usize) -> *const c_char {
    // SAFETY: as documented.
    unsafe { h.as_ref() }.and_then(|h| h.continuous.get(c)).map_or(std::ptr::null(), |c| c.as_ptr())
}

/// Draws `steps` slices from the model with `seed` (the draws of `bel sample`). `discrete`
/// receives `steps x` the discrete entries' states (the variables', then the sensors'
/// readings), `continuous` `steps x` the continuous variables' values. With `observed_only`
/// the variables the model does not observe are hidden (-1 and NaN): the evidence a tracker
/// sees of the same run (sensors are always read).
///
/// # Safety
/// `h` is a live handle; `discrete` holds `steps` rows of `bel_hybrid_discrete(h) +
/// bel_hybrid_sensors(h)` entries, `continuous` `steps` rows of `bel_hybrid_continuous(h)`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_hybrid_sample(
    h: *const BelHybrid,
    seed: u64,
    steps: usize,
    observed_only: bool,
    discrete: *mut i64,
    continuous: *mut f64,
) -> BelStatus {
    guard(|| {
        // SAFETY: as documented.
        let h = unsafe { hybrid(h)? };
        let (nd, nc) = (h.discrete.len(), h.continuous.len());
        let run = h.net.sample(seed, steps).map_err(bel_error)?;
        // SAFETY: the caller passes `steps` rows of each; `sample` checked the step count.
        let (d_out, c_out) = unsafe { (output(discrete, steps * nd)?, output(continuous, steps * nc)?) };
        for (t, (d, x)) in run.iter().enumerate() {
            for (v, &s) in d.iter().enumerate() {
                let seen = !observed_only || h.net.evidence_entry(v).2;
                d_out[t * nd + v] = if seen { s as i64 } else { -1 };
            }
            for (c, &value) in x.iter().enumerate() {
                let seen = !observed_only || h.net.continuous[c].observed;
                c_out[t * nc + c] = if seen { value } else { f64::NAN };
            }
        }
        Ok(())
    })
}

/// Filters `sequences` sequences of `steps` slices each with `method` (`exact`, `hybrid:K`,
/// `prune:K`, `..:lag=L`, `..:decompose=..`, `gpb2`, `imm`, `rbpf:N`: `bel track`'s
/// spellings), in parallel. `discrete` holds `sequences x steps x` the discrete entries'
/// states (the variables', then the sensors'; -1 unobserved), `continuous` `sequences x
/// steps x` the continuous variables' values (NaN unobserved). Per sequence and step,
/// `marginals` receives every discrete variable's state probabilities in order, the sensors
/// having none (`marginals_len` says how many entries it holds; it needs `sequences x steps
/// x` the sum of the variables' state counts), `means` and `variances` every
/// continuous variable's moments, and `log_likelihood` one value per sequence. The particle
/// filter's seed is `seed + i` for sequence `i`; `engine` may be null (the CPU).
///
/// # Safety
/// The handles are live or null; the arrays hold the documented number of entries (a
/// discrete row is `bel_hybrid_discrete(h) + bel_hybrid_sensors(h)` entries wide).
#[allow(clippy::too_many_arguments)]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_hybrid_track(
    h: *const BelHybrid,
    engine: *const BelEngine,
    method: *const c_char,
    seed: u64,
    sequences: usize,
    steps: usize,
    discrete: *const i64,
    continuous: *const f64,
    marginals: *mut f64,
    marginals_len: usize,
    means: *mut f64,
    variances: *mut f64,
    log_likelihood: *mut f64,
) -> BelStatus {
    guard(|| {
        // SAFETY: as documented.
        let (h, method) = unsafe { (hybrid(h)?, text(method, "method")?) };
        let method: Method = method.parse().map_err(bel_error)?;
        let (nd, nc) = (h.discrete.len(), h.continuous.len());
        let per_step: usize = h.discrete[..h.variables].iter().map(|(_, s)| s.len()).sum();
        let overflow = || (BelStatus::TooLarge, "sequences x steps overflows".to_string());
        let slices = sequences.checked_mul(steps).ok_or_else(overflow)?;
        let need = slices.checked_mul(per_step).ok_or_else(overflow)?;
        let values = slices.checked_mul(nc).ok_or_else(overflow)?;
        if marginals_len < need {
            return Err((
                BelStatus::InvalidInput,
                format!("marginals holds {marginals_len} entries; {sequences} sequences of {steps} steps need {need}"),
            ));
        }
        // SAFETY: the caller passes arrays of the documented sizes; each is checked non-null
        // where it must hold entries.
        let (d_in, c_in, m_out, mean_out, var_out, logs) = unsafe {
            (
                input(discrete, slices * nd)?,
                input(continuous, values)?,
                output(marginals, need)?,
                output(means, values)?,
                output(variances, values)?,
                output(log_likelihood, sequences)?,
            )
        };
        let seqs: Vec<HybridSequence> = (0..sequences)
            .map(|i| {
                let d = &d_in[i * steps * nd..(i + 1) * steps * nd];
                let c = &c_in[i * steps * nc..(i + 1) * steps * nc];
                let evidence = sequences::from_arrays(&h.net, steps, d, c).map_err(|e| {
                    bel_error(if sequences > 1 {
                        bel::runtime::invalid(format!("sequence {i}: {}", e.detail()))
                    } else {
                        e
                    })
                })?;
                let truth = vec![HybridSlice::default(); steps];
                Ok(HybridSequence { evidence, truth })
            })
            .collect::<Result<_, _>>()?;
        let cpu = Engine::cpu();
        // SAFETY: as documented.
        let e = unsafe { engine.as_ref() }.map_or(&cpu, |e| &e.engine);
        let tracks = hybrid_run::track_many(&h.net, &method, e, seed, &seqs).map_err(bel_error)?;
        let mut at = 0;
        for (i, track) in tracks.iter().enumerate() {
            logs[i] = track.log_likelihood;
            for t in 0..steps {
                for p in &track.marginals[t] {
                    m_out[at..at + p.len()].copy_from_slice(p);
                    at += p.len();
                }
                let row = (i * steps + t) * nc;
                mean_out[row..row + nc].copy_from_slice(&track.means[t]);
                var_out[row..row + nc].copy_from_slice(&track.variances[t]);
            }
        }
        Ok(())
    })
}

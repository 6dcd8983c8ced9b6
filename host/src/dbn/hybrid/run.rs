//! One entry point for every hybrid tracker: a [`Method`] parsed from the CLI's spelling, run
//! over a sequence into a [`Track`] (every step's marginals and moments, the hypotheses held,
//! the seconds), and the measures that hold one track to another ([`Agreement`]: to the exact
//! filter) or to the sampled truth ([`Accuracy`]).

use std::fmt;
use std::str::FromStr;
use std::time::Instant;

use rayon::prelude::*;

use super::factored::subsystems_from_structure;
use super::hypothesis::assignments;
use super::sequences::HybridSequence;
use super::systems::Systems;
use super::{
    FactoredFilter, HistoryFilter, HybridDbn, HybridSlice, HybridTracker, Imm, Rbpf, Reduction, SmoothedFilter,
};
use crate::runtime::{Backend, BelError, Engine, Result, invalid};

/// `decompose=auto`: the subsystems found from the 2TBN's structure.
pub const AUTO: &str = "auto";

/// Histories the exact filter may hold before it stops with an error.
pub const EXACT_HISTORIES: usize = 1 << 20;

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Method {
    /// Every discrete history ([`HistoryFilter::new`], capped at [`EXACT_HISTORIES`]).
    Exact,
    /// At most `K` hypotheses ([`Reduction::Prune`] or [`Reduction::Collapse`]), the
    /// reductions ranked by weights smoothed over `lag` steps (0: filtered weights), each
    /// hypothesis expanded into its `successors` most probable successors (`None`: all); with
    /// `subsystems` (variable names; the one name [`AUTO`]: found from the structure by
    /// [`subsystems_from_structure`]), the factored belief state, `K` per subsystem.
    Bounded {
        reduction: Reduction,
        lag: usize,
        successors: Option<usize>,
        subsystems: Option<Vec<Vec<String>>>,
    },
    /// GPB2: collapse to one hypothesis per joint discrete assignment.
    Gpb2,
    Imm,
    /// `particles` Rao-Blackwellised particles.
    Rbpf {
        particles: usize,
    },
}

impl FromStr for Method {
    type Err = BelError;

    /// `exact`, `prune:K`, `collapse:K` or `hybrid:K` (the same: Lerner's tracker), each
    /// with optional `:lag=L`, `:succ=M` and `:decompose=A+B/C+D` (subsystems of variable
    /// names, or `auto` to find them from the structure); `gpb2`, `imm`,
    /// `rbpf:N`.
    fn from_str(text: &str) -> Result<Method> {
        let bad = || {
            invalid(format!(
                "unknown hybrid method {text:?}: exact, prune:K, collapse:K or hybrid:K (each with optional \
                 :lag=L, :succ=M and :decompose=A+B/C+D or auto), gpb2, imm or rbpf:N"
            ))
        };
        let count = |k: &str| k.parse::<usize>().ok().filter(|&k| k > 0).ok_or_else(bad);
        let parts: Vec<&str> = text.split(':').collect();
        match parts.as_slice() {
            ["exact"] => Ok(Method::Exact),
            ["gpb2"] => Ok(Method::Gpb2),
            ["imm"] => Ok(Method::Imm),
            ["rbpf", n] => Ok(Method::Rbpf { particles: count(n)? }),
            [kind @ ("prune" | "collapse" | "hybrid"), k, rest @ ..] => {
                let k = count(k)?;
                let reduction = if *kind == "prune" { Reduction::Prune(k) } else { Reduction::Collapse(k) };
                let (mut lag, mut successors, mut subsystems) = (None, None, None);
                for option in rest {
                    match option.split_once('=') {
                        Some(("lag", l)) if lag.is_none() => lag = Some(l.parse().map_err(|_| bad())?),
                        Some(("succ", m)) if successors.is_none() => successors = Some(count(m)?),
                        Some(("decompose", d)) if subsystems.is_none() && !d.is_empty() => {
                            subsystems = Some(d.split('/').map(|s| s.split('+').map(String::from).collect()).collect())
                        }
                        _ => return Err(bad()),
                    }
                }
                Ok(Method::Bounded { reduction, lag: lag.unwrap_or(0), successors, subsystems })
            }
            _ => Err(bad()),
        }
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Method::Exact => write!(f, "exact"),
            Method::Gpb2 => write!(f, "gpb2"),
            Method::Imm => write!(f, "imm"),
            Method::Rbpf { particles } => write!(f, "rbpf:{particles}"),
            Method::Bounded { reduction, lag, successors, ref subsystems } => {
                match reduction {
                    Reduction::Prune(k) => write!(f, "prune:{k}")?,
                    Reduction::Collapse(k) => write!(f, "hybrid:{k}")?,
                    Reduction::Exact { cap } => write!(f, "exact:{cap}")?,
                }
                if lag > 0 {
                    write!(f, ":lag={lag}")?;
                }
                if let Some(m) = successors {
                    write!(f, ":succ={m}")?;
                }
                match subsystems {
                    Some(s) => {
                        let parts: Vec<String> = s.iter().map(|p| p.join("+")).collect();
                        write!(f, ":decompose={}", parts.join("/"))
                    }
                    None => Ok(()),
                }
            }
        }
    }
}

/// The tracker `method` names; `engine` and `seed` serve the particle filter.
pub fn tracker<'n>(
    net: &'n HybridDbn,
    method: &Method,
    engine: &Engine,
    seed: u64,
) -> Result<Box<dyn HybridTracker + 'n>> {
    Ok(match *method {
        Method::Exact | Method::Gpb2 | Method::Bounded { lag: 0, subsystems: None, .. } => {
            Box::new(history_filter(net, method)?)
        }
        Method::Bounded { subsystems: Some(_), .. } => Box::new(factored_filter(net, method)?),
        Method::Bounded { .. } => Box::new(smoothed_filter(net, method)?),
        Method::Imm => Box::new(Imm::new(net)?),
        Method::Rbpf { particles } => Box::new(Rbpf::new(net, engine.clone(), particles, seed)?),
    })
}

/// Whether `method` is a [`HistoryFilter`]: exact, GPB2, or bounded without a lag or
/// subsystems (the trackers [`track_many`] batches on a GPU engine).
pub fn is_history(method: &Method) -> bool {
    matches!(method, Method::Exact | Method::Gpb2 | Method::Bounded { lag: 0, subsystems: None, .. })
}

/// The [`HistoryFilter`] `method` names; errors on a method of another tracker.
fn history_filter<'n>(net: &'n HybridDbn, method: &Method) -> Result<HistoryFilter<'n>> {
    Ok(match *method {
        Method::Exact => HistoryFilter::new(net, EXACT_HISTORIES)?,
        Method::Gpb2 => {
            let all = assignments(&net.discrete.cardinalities(), &vec![None; net.discrete.variables.len()]);
            HistoryFilter::with_reduction(net, Reduction::Collapse(all.len()))?
        }
        Method::Bounded { reduction, lag: 0, successors, subsystems: None } => {
            let f = HistoryFilter::with_reduction(net, reduction)?;
            match successors {
                Some(m) => f.with_successors(m)?,
                None => f,
            }
        }
        _ => return Err(invalid(format!("{method} is not a history filter"))),
    })
}

/// The [`FactoredFilter`] `method` names (`decompose=auto` finds its subsystems); errors on a
/// method of another tracker.
fn factored_filter<'n>(net: &'n HybridDbn, method: &Method) -> Result<FactoredFilter<'n>> {
    let Method::Bounded { reduction, lag, successors, subsystems: Some(ref parts) } = *method else {
        return Err(invalid(format!("{method} is not a factored filter")));
    };
    let found;
    let parts = if *parts == [vec![AUTO.to_string()]] {
        found = subsystems_from_structure(net);
        &found
    } else {
        parts
    };
    let f = FactoredFilter::new(net, reduction, parts)?.with_lag(lag);
    match successors {
        Some(m) => f.with_successors(m),
        None => Ok(f),
    }
}

/// The [`SmoothedFilter`] `method` names (bounded with a lag, no subsystems); errors on a
/// method of another tracker.
fn smoothed_filter<'n>(net: &'n HybridDbn, method: &Method) -> Result<SmoothedFilter<'n>> {
    let Method::Bounded { reduction, lag, successors, subsystems: None } = *method else {
        return Err(invalid(format!("{method} is not a smoothed filter")));
    };
    let f = SmoothedFilter::new(net, reduction, lag)?;
    match successors {
        Some(m) => f.with_successors(m),
        None => Ok(f),
    }
}

/// Every step's answer of one tracker over one sequence.
#[derive(Clone, Debug, Default)]
pub struct Track {
    /// `marginals[t][v][s]`.
    pub marginals: Vec<Vec<Vec<f64>>>,
    /// `sensors[t][j][class]`: softmax sensor `j`'s distribution, one-hot where step `t`
    /// read it ([`HybridTracker::sensor_marginals`]).
    pub sensors: Vec<Vec<Vec<f64>>>,
    /// `means[t][c]` and `variances[t][c]` of every continuous variable.
    pub means: Vec<Vec<f64>>,
    pub variances: Vec<Vec<f64>>,
    pub hypotheses: Vec<usize>,
    pub log_likelihood: f64,
    pub seconds: f64,
}

/// An input error located at step `t`.
fn at_step(t: usize) -> impl FnOnce(BelError) -> BelError {
    move |e| match e {
        BelError::InvalidInput(m) => invalid(format!("step {t}: {m}")),
        other => other,
    }
}

/// Runs `method` over `slices`. Errors name the step.
pub fn track(net: &HybridDbn, method: &Method, engine: &Engine, seed: u64, slices: &[HybridSlice]) -> Result<Track> {
    let start = Instant::now();
    let mut filter = tracker(net, method, engine, seed)?;
    let mut out = Track::default();
    for (t, slice) in slices.iter().enumerate() {
        out.log_likelihood += filter.step(slice).map_err(at_step(t))?;
        out.marginals.push(filter.discrete_marginals());
        out.sensors.push(filter.sensor_marginals(slice).map_err(at_step(t))?);
        let (mean, variance) = filter.continuous_moments();
        out.means.push(mean);
        out.variances.push(variance);
        out.hypotheses.push(filter.hypotheses());
    }
    out.seconds = start.elapsed().as_secs_f64();
    Ok(out)
}

/// Exact fixed-lag smoothing over a sequence: entry `t` is `P(discrete state at t | evidence
/// up to t + lag)`, `[v][s]`, for every step that has `lag` steps after it.
pub fn smooth_exact(net: &HybridDbn, slices: &[HybridSlice], lag: usize) -> Result<Vec<Vec<Vec<f64>>>> {
    let mut filter = HistoryFilter::new(net, EXACT_HISTORIES)?.with_smoothing_lag(lag);
    let mut out = Vec::with_capacity(slices.len().saturating_sub(lag));
    for (t, slice) in slices.iter().enumerate() {
        filter.step(slice).map_err(at_step(t))?;
        out.extend(filter.smoothed_marginals());
    }
    Ok(out)
}

/// How close an approximate track is to the exact one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Agreement {
    /// Mean and largest L1 distance between the discrete marginals, per variable and step.
    pub mean_l1: f64,
    pub max_l1: f64,
    /// Mean `KL(exact || approximate)` per variable and step, the approximate probabilities
    /// floored at 1e-12 so that a state a reduction dropped costs a finite amount.
    pub mean_kl: f64,
    /// Root mean square difference of the hidden continuous variables' means.
    pub rms_mean: f64,
}

/// `approximate` held to `exact`, over the steps and variables both have.
pub fn agreement(net: &HybridDbn, exact: &Track, approximate: &Track) -> Agreement {
    let (mut l1, mut max_l1, mut kl, mut n) = (0.0, 0.0f64, 0.0, 0usize);
    for (e, a) in exact.marginals.iter().zip(&approximate.marginals) {
        for (pe, pa) in e.iter().zip(a) {
            let d: f64 = pe.iter().zip(pa).map(|(x, y)| (x - y).abs()).sum();
            l1 += d;
            max_l1 = max_l1.max(d);
            // (rounding can take an exact agreement a hair below 0)
            kl += pe
                .iter()
                .zip(pa)
                .filter(|(x, _)| **x > 0.0)
                .map(|(x, y)| x * (x / y.max(1e-12)).ln())
                .sum::<f64>()
                .max(0.0);
            n += 1;
        }
    }
    let hidden: Vec<usize> = (0..net.continuous.len()).filter(|&c| !net.continuous[c].observed).collect();
    let (mut sq, mut m) = (0.0, 0usize);
    for (e, a) in exact.means.iter().zip(&approximate.means) {
        for &c in &hidden {
            sq += (e[c] - a[c]).powi(2);
            m += 1;
        }
    }
    let per = |x: f64, k: usize| if k > 0 { x / k as f64 } else { 0.0 };
    Agreement { mean_l1: per(l1, n), max_l1, mean_kl: per(kl, n), rms_mean: per(sq, m).sqrt() }
}

/// How well a track follows the sampled truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Accuracy {
    /// Mean probability given to each hidden discrete variable's true state.
    pub p_true: f64,
    /// Root mean square error of the hidden continuous variables' means.
    pub rms_truth: f64,
}

/// `track` against `truth` (one slice per step, `None` where no truth is known).
pub fn accuracy(track: &Track, truth: &[HybridSlice]) -> Accuracy {
    let (mut p, mut n, mut sq, mut m) = (0.0, 0usize, 0.0, 0usize);
    for (t, slice) in truth.iter().enumerate().take(track.marginals.len()) {
        // A softmax sensor's truth (after the 2TBN's variables) has no marginal to score.
        for (s, marginal) in slice.discrete.iter().zip(&track.marginals[t]) {
            if let Some(s) = *s {
                p += marginal[s];
                n += 1;
            }
        }
        for (c, x) in slice.continuous.iter().enumerate() {
            if let Some(x) = *x {
                sq += (track.means[t][c] - x).powi(2);
                m += 1;
            }
        }
    }
    let per = |x: f64, k: usize| if k > 0 { x / k as f64 } else { f64::NAN };
    Accuracy { p_true: per(p, n), rms_truth: per(sq, m).sqrt() }
}

/// Runs `method` on every sequence, in parallel (the particle filter's seed is `seed + i` for
/// sequence `i`); errors name the sequence when there are several. The particle filter runs
/// the sequences in lockstep, one Kalman batch per step on `engine`; so do the history filters
/// (exact, `prune:K`, `hybrid:K`, GPB2), the smoothed ones (`:lag=L`), the factored filter
/// (with a lag or without) and IMM on a GPU engine and a linear model, where on the CPU they
/// stay in f64 on the host, the reference's precision.
pub fn track_many(
    net: &HybridDbn,
    method: &Method,
    engine: &Engine,
    seed: u64,
    sequences: &[HybridSequence],
) -> Result<Vec<Track>> {
    if let Method::Rbpf { particles } = *method {
        let filters = (0..sequences.len())
            .map(|i| Rbpf::new(net, engine.clone(), particles, seed + i as u64))
            .collect::<Result<Vec<_>>>()?;
        return lockstep(filters, sequences, super::rbpf::step_batch);
    }
    let batched = engine.backend() == Backend::Gpu && !net.continuous.is_empty() && Systems::of(net).is_some();
    if batched && is_history(method) {
        let filters = (0..sequences.len()).map(|_| history_filter(net, method)).collect::<Result<Vec<_>>>()?;
        return lockstep(filters, sequences, |fs, e| super::exact::step_batch(engine, fs, e));
    }
    if batched && matches!(method, Method::Bounded { subsystems: None, .. }) {
        let filters = (0..sequences.len()).map(|_| smoothed_filter(net, method)).collect::<Result<Vec<_>>>()?;
        return lockstep(filters, sequences, |fs, e| super::smooth::step_batch(engine, fs, e));
    }
    if batched && matches!(method, Method::Bounded { subsystems: Some(_), .. }) {
        let filters = (0..sequences.len()).map(|_| factored_filter(net, method)).collect::<Result<Vec<_>>>()?;
        return lockstep(filters, sequences, |fs, e| super::factored::step_batch(engine, fs, e));
    }
    if batched && *method == Method::Imm {
        let filters = (0..sequences.len()).map(|_| Imm::new(net)).collect::<Result<Vec<_>>>()?;
        return lockstep(filters, sequences, |fs, e| super::imm::step_batch(engine, fs, e));
    }
    sequences
        .par_iter()
        .enumerate()
        .map(|(i, s)| {
            track(net, method, engine, seed + i as u64, &s.evidence).map_err(|e| match e {
                BelError::InvalidInput(m) if sequences.len() > 1 => {
                    BelError::InvalidInput(format!("sequence {i}: {m}"))
                }
                other => other,
            })
        })
        .collect()
}

/// Every sequence through its own filter (`filters[i]` for sequence `i`) in lockstep: at each
/// step the filters of every sequence still running advance together through `step` (one
/// Kalman batch on the engine: [`super::rbpf::step_batch`] for the particle filter, on any
/// engine; [`super::exact::step_batch`], [`super::smooth::step_batch`],
/// [`super::factored::step_batch`] and [`super::imm::step_batch`] for the hypothesis trackers
/// on a GPU). The answers are
/// each filter's own, as [`track`] gives them; each track's seconds are its share of the wall
/// time.
fn lockstep<F: HybridTracker>(
    mut filters: Vec<F>,
    sequences: &[HybridSequence],
    mut step: impl FnMut(&mut [&mut F], &[&HybridSlice]) -> std::result::Result<Vec<f64>, (usize, BelError)>,
) -> Result<Vec<Track>> {
    let start = Instant::now();
    let mut tracks = vec![Track::default(); sequences.len()];
    let longest = sequences.iter().map(|s| s.evidence.len()).max().unwrap_or(0);
    for t in 0..longest {
        let active: Vec<usize> = (0..sequences.len()).filter(|&i| sequences[i].evidence.len() > t).collect();
        let evidence: Vec<&HybridSlice> = active.iter().map(|&i| &sequences[i].evidence[t]).collect();
        let mut running: Vec<&mut F> =
            filters.iter_mut().enumerate().filter(|(i, _)| sequences[*i].evidence.len() > t).map(|(_, f)| f).collect();
        let logs = step(&mut running, &evidence).map_err(|(k, e)| {
            let e = at_step(t)(e);
            match e {
                BelError::InvalidInput(m) if sequences.len() > 1 => invalid(format!("sequence {}: {m}", active[k])),
                other => other,
            }
        })?;
        for (((f, &i), log), e) in running.iter().zip(&active).zip(logs).zip(&evidence) {
            let out = &mut tracks[i];
            out.log_likelihood += log;
            out.marginals.push(f.discrete_marginals());
            out.sensors.push(f.sensor_marginals(e).map_err(at_step(t))?);
            let (mean, variance) = f.continuous_moments();
            out.means.push(mean);
            out.variances.push(variance);
            out.hypotheses.push(f.hypotheses());
        }
    }
    let share = start.elapsed().as_secs_f64() / sequences.len().max(1) as f64;
    tracks.iter_mut().for_each(|t| t.seconds = share);
    Ok(tracks)
}

/// The mean over sequences of each measure of [`agreement`] (the largest L1 is
/// the largest of all).
pub fn mean_agreement(net: &HybridDbn, exact: &[Track], tracks: &[Track]) -> Agreement {
    let all: Vec<Agreement> = exact.iter().zip(tracks).map(|(e, t)| agreement(net, e, t)).collect();
    let n = all.len().max(1) as f64;
    Agreement {
        mean_l1: all.iter().map(|a| a.mean_l1).sum::<f64>() / n,
        max_l1: all.iter().map(|a| a.max_l1).fold(0.0, f64::max),
        mean_kl: all.iter().map(|a| a.mean_kl).sum::<f64>() / n,
        rms_mean: (all.iter().map(|a| a.rms_mean.powi(2)).sum::<f64>() / n).sqrt(),
    }
}

/// The mean over the sequences with truth of [`accuracy`].
pub fn mean_accuracy(tracks: &[Track], seqs: &[HybridSequence]) -> Accuracy {
    let all: Vec<Accuracy> =
        tracks.iter().zip(seqs).filter(|(_, s)| s.has_truth()).map(|(t, s)| accuracy(t, &s.truth)).collect();
    let n = all.len().max(1) as f64;
    let finite = |x: f64| if x.is_finite() { x } else { 0.0 };
    Accuracy {
        p_true: all.iter().map(|a| finite(a.p_true)).sum::<f64>() / n,
        rms_truth: (all.iter().map(|a| finite(a.rms_truth).powi(2)).sum::<f64>() / n).sqrt(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::builders::manoeuvring_target;

    #[test]
    fn methods_parse_print_and_refuse_bad_spellings() {
        for text in [
            "exact",
            "prune:3",
            "hybrid:20",
            "hybrid:20:lag=4",
            "prune:5:lag=2",
            "hybrid:5:succ=2",
            "hybrid:5:lag=1:succ=3",
            "hybrid:4:decompose=A+B/C",
            "hybrid:3:lag=2:decompose=auto",
        ]
        .into_iter()
        .chain(["gpb2", "imm", "rbpf:100"])
        {
            let m: Method = text.parse().unwrap();
            assert_eq!(m.to_string(), text);
        }
        assert_eq!("collapse:7".parse::<Method>().unwrap().to_string(), "hybrid:7");
        assert_eq!("hybrid:7:succ=2:lag=1".parse::<Method>().unwrap().to_string(), "hybrid:7:lag=1:succ=2");
        for bad in [
            "",
            "prune",
            "prune:0",
            "hybrid:3:lag",
            "hybrid:3:lag=x",
            "hybrid:3:succ=0",
            "hybrid:3:lag=1:lag=2",
            "hybrid:3:decompose=",
            "rbpf:-1",
        ]
        .into_iter()
        .chain(["imm:2", "bk"])
        {
            assert!(bad.parse::<Method>().is_err(), "{bad}");
        }
    }

    /// A track agrees with itself exactly; the measures see a pruned track's loss.
    #[test]
    fn agreement_and_accuracy_measure_what_they_say() {
        let net = manoeuvring_target();
        let run = net.sample(5, 8).unwrap();
        let slices: Vec<HybridSlice> = run
            .iter()
            .map(|(_, x)| HybridSlice { discrete: vec![None], continuous: vec![None, None, Some(x[2])] })
            .collect();
        let truth: Vec<HybridSlice> = run
            .iter()
            .map(|(d, x)| HybridSlice { discrete: vec![Some(d[0])], continuous: vec![Some(x[0]), Some(x[1]), None] })
            .collect();
        let engine = Engine::cpu();
        let exact = track(&net, &Method::Exact, &engine, 1, &slices).unwrap();
        let same = agreement(&net, &exact, &exact);
        assert_eq!((same.mean_l1, same.max_l1, same.mean_kl, same.rms_mean), (0.0, 0.0, 0.0, 0.0));
        let pruned = track(&net, &"prune:1".parse().unwrap(), &engine, 1, &slices).unwrap();
        let a = agreement(&net, &exact, &pruned);
        assert!(a.mean_l1 > 0.0 && a.max_l1 >= a.mean_l1 && a.mean_kl > 0.0 && a.rms_mean > 0.0, "{a:?}");
        assert_eq!(pruned.hypotheses, vec![1; 8]);
        let acc = accuracy(&exact, &truth);
        assert!(acc.p_true > 0.0 && acc.p_true <= 1.0 && acc.rms_truth.is_finite(), "{acc:?}");
        // Against its own most probable modes and its own means: at least 1/3 and no error.
        let own: Vec<HybridSlice> = (0..8)
            .map(|t| {
                let p = &exact.marginals[t][0];
                let best = (0..3).max_by(|&a, &b| p[a].total_cmp(&p[b])).unwrap();
                HybridSlice {
                    discrete: vec![Some(best)],
                    continuous: exact.means[t].iter().map(|&m| Some(m)).collect(),
                }
            })
            .collect();
        let acc = accuracy(&exact, &own);
        assert!(acc.p_true >= 1.0 / 3.0 && acc.rms_truth == 0.0, "{acc:?}");
        let bad = [HybridSlice { discrete: vec![None], continuous: vec![None] }];
        let err = track(&net, &Method::Imm, &engine, 1, &bad).unwrap_err().to_string();
        assert!(err.contains("step 0"), "{err}");
    }

    /// An unread softmax sensor's distribution is the likelihood that reading each state would
    /// add: `P(S_t = c | y_..t) = P(y_..t, S_t = c) / P(y_..t)`, both from the exact filter.
    #[test]
    fn an_unread_softmax_sensor_gets_the_distribution_reading_it_would_weigh() {
        let net = crate::dbn::builders::float_switch();
        let run = net.sample(4, 24).unwrap();
        let unread = |t: usize| t % 3 == 2;
        let slice = |t: usize, switch: Option<usize>| HybridSlice {
            discrete: vec![None, switch],
            continuous: vec![None, Some(run[t].1[1])],
        };
        let slices: Vec<HybridSlice> = (0..run.len()).map(|t| slice(t, (!unread(t)).then_some(run[t].0[1]))).collect();
        let engine = Engine::cpu();
        let exact = track(&net, &Method::Exact, &engine, 1, &slices).unwrap();
        let mut moved = 0.0f64;
        for t in 0..run.len() {
            let p = &exact.sensors[t][0];
            assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9, "step {t}: {p:?}");
            if !unread(t) {
                assert_eq!(p[run[t].0[1]], 1.0, "step {t}: a read sensor is one-hot");
                continue;
            }
            let base = track(&net, &Method::Exact, &engine, 1, &slices[..=t]).unwrap().log_likelihood;
            for (c, &pc) in p.iter().enumerate() {
                let mut read = slices[..=t].to_vec();
                read[t] = slice(t, Some(c));
                let with = track(&net, &Method::Exact, &engine, 1, &read).unwrap().log_likelihood;
                assert!(
                    (pc - (with - base).exp()).abs() < 1e-9,
                    "step {t}, state {c}: {pc} vs {}",
                    (with - base).exp()
                );
            }
            moved = moved.max(p[0].min(p[1]));
        }
        assert!(moved > 0.05, "every unread switch was certain: the test saw no prediction");
        // Trackers that keep every history, factored into one subsystem or not, agree with it;
        // a particle filter is near it.
        for method in ["hybrid:64", "hybrid:64:decompose=auto", "imm"] {
            let t = track(&net, &method.parse().unwrap(), &engine, 1, &slices).unwrap();
            let tol = if method == "imm" { 0.2 } else { 1e-9 };
            for (a, b) in t.sensors.iter().zip(&exact.sensors) {
                assert!((a[0][1] - b[0][1]).abs() < tol, "{method}: {a:?} vs {b:?}");
            }
        }
        let particles = track(&net, &Method::Rbpf { particles: 4000 }, &engine, 3, &slices).unwrap();
        for (a, b) in particles.sensors.iter().zip(&exact.sensors) {
            assert!((a[0][1] - b[0][1]).abs() < 0.1, "rbpf: {a:?} vs {b:?}");
        }
    }
}

//! One Kalman batch over many filters: the particle filter's particles and the hypothesis
//! trackers' successors, of every sequence of a step, gathered into one
//! [`Engine::kalman_step`] (the `kalman` kernel on a GPU, its f32 twin on the CPU) and read
//! back as f64 Gaussians with the evidence's log-density formed in f64 from the innovations.
//! Each group (one filter's items) brings its own table of systems ([`Systems`]), appended
//! whole with its offset, and all of a group's items observe its slice's continuous values.

use bel_kernels::kalman::{EMPTY, state_len, system_len};
use rayon::prelude::*;

use super::hypothesis::{Expansion, Hypothesis, assemble, successors, tilt_slice};
use super::model::{HybridDbn, HybridSlice};
use super::systems::Systems;
use crate::ops::{KalmanBatch, KalmanOut};
use crate::runtime::{BelError, Engine, Result, invalid};

/// One item's Gaussian after the step (mean, covariance row-major) and its evidence's
/// log-density.
pub(crate) type Conditioned = (Vec<f64>, Vec<f64>, f64);

/// The inputs of one Kalman batch.
pub(crate) struct Gathered {
    slots: usize,
    systems: Vec<f32>,
    system_of: Vec<u32>,
    states: Vec<f32>,
    obs_index: Vec<u32>,
    obs_value: Vec<f32>,
}

impl Gathered {
    /// An empty batch of `slots` observation slots per item, room for `items` items of `nc`
    /// continuous variables.
    pub fn new(slots: usize, items: usize, nc: usize) -> Gathered {
        Gathered {
            slots,
            systems: Vec::new(),
            system_of: Vec::with_capacity(items),
            states: Vec::with_capacity(items * state_len(nc)),
            obs_index: Vec::with_capacity(items * slots),
            obs_value: Vec::with_capacity(items * slots),
        }
    }

    /// The slots a batch over `evidence` needs: the most continuous values one slice holds.
    pub fn slots_for(evidence: &[&HybridSlice]) -> usize {
        evidence.iter().map(|e| e.continuous.iter().flatten().count()).max().unwrap_or(0)
    }

    /// Appends one group's items: item `i` runs the system of the discrete states `items[i].0`
    /// (the prior's CPDs unless `transition`) from the Gaussian `items[i].1` (mean and
    /// covariance of the previous slice; zeros at slice 0), observing `evidence`.
    pub fn push<'a>(
        &mut self,
        net: &HybridDbn,
        systems: &mut Systems,
        evidence: &HybridSlice,
        transition: bool,
        items: impl Iterator<Item = Item<'a>>,
    ) {
        let nc = net.continuous.len();
        let offset = (self.systems.len() / system_len(nc)) as u32;
        let mut observed: Vec<(u32, f32)> =
            evidence.continuous.iter().enumerate().filter_map(|(c, v)| v.map(|v| (c as u32, v as f32))).collect();
        observed.resize(self.slots, (EMPTY, 0.0));
        for (d, start) in items {
            self.system_of.push(offset + systems.index_of_states(net, d, transition));
            match start {
                Some((mean, cov)) => self.states.extend(mean.iter().chain(cov).map(|&x| x as f32)),
                None => self.states.extend(std::iter::repeat_n(0.0, state_len(nc))),
            }
            self.obs_index.extend(observed.iter().map(|o| o.0));
            self.obs_value.extend(observed.iter().map(|o| o.1));
        }
        // The systems met in this step were built above: append the group's whole table.
        self.systems.extend_from_slice(systems.packed());
    }

    /// Runs the batch on `engine`.
    pub fn run(&self, engine: &Engine, nc: usize) -> Result<KalmanOut> {
        engine.kalman_step(&KalmanBatch {
            dim: nc,
            systems: &self.systems,
            system_of: &self.system_of,
            states: &self.states,
            observed: self.slots,
            obs_index: &self.obs_index,
            obs_value: &self.obs_value,
        })
    }
}

/// One group's items out of a batch's output, items `first..first + live.len()` with
/// `slots` slots each; `None` for an item not `live` (whose result is not wanted). A slice
/// that reads softmax sensors then tilts each item's Gaussian on the host in f64
/// ([`tilt_slice`]; item `i`'s discrete states are `states[i]`, under the transition's CPDs
/// when `transition`), as the host's step does after its updates. Errors on an observed
/// variable whose predicted variance is not positive.
pub(crate) fn unpack(
    net: &HybridDbn,
    (live, states, transition): (&[bool], &[&[usize]], bool),
    evidence: &HybridSlice,
    (out, first, slots): (&KalmanOut, usize, usize),
) -> Result<Vec<Option<Conditioned>>> {
    let nc = net.continuous.len();
    let st = state_len(nc);
    let observed: Vec<usize> = evidence.continuous.iter().enumerate().filter_map(|(c, v)| v.map(|_| c)).collect();
    let ln_2pi = (2.0 * std::f64::consts::PI).ln();
    live.par_iter()
        .enumerate()
        .map(|(i, &live)| {
            if !live {
                return Ok(None);
            }
            let item = first + i;
            let state = &out.states[item * st..(item + 1) * st];
            let mut log_density = 0.0;
            for (k, &c) in observed.iter().enumerate() {
                let [r, s] = out.innovations[item * slots + k].map(f64::from);
                if !(s > 0.0 && s.is_finite()) {
                    return Err(invalid(format!(
                        "{} is observed but has variance {s} under a history: its density is not defined",
                        net.continuous[c].name
                    )));
                }
                log_density += -0.5 * (r * r / s + s.ln() + ln_2pi);
            }
            let mut mean: Vec<f64> = state[..nc].iter().map(|&x| f64::from(x)).collect();
            let mut cov: Vec<f64> = state[nc..].iter().map(|&x| f64::from(x)).collect();
            if !net.softmax.is_empty() {
                log_density += tilt_slice(net, states[i], evidence, transition, (&mut mean, &mut cov))?;
            }
            Ok(Some((mean, cov, log_density)))
        })
        .collect()
}

/// A result whose error names the position of the filter (or request) whose input caused it.
pub(crate) type Positioned<T> = std::result::Result<T, (usize, BelError)>;

/// One item of a batch: the discrete states whose system it runs and the Gaussian (mean,
/// covariance) it starts from, `None` at slice 0.
pub(crate) type Item<'a> = (&'a [usize], Option<(&'a [f64], &'a [f64])>);

/// One hypothesis tracker's part of a [`condition`] batch: its table of systems (made on
/// first use), whether this step is a transition, and its items.
pub(crate) struct Group<'a> {
    pub systems: &'a mut Option<Systems>,
    pub transition: bool,
    pub items: Vec<Item<'a>>,
}

/// Every group's items, group `k` observing `evidence[k]`, as one Kalman batch on `engine`:
/// each group's conditioned items in order. An error comes with the position of the group whose
/// input caused it (0 for the engine's own and for a model without a fixed linear system,
/// which `tracker` names).
pub(crate) fn condition(
    engine: &Engine,
    net: &HybridDbn,
    tracker: &str,
    evidence: &[&HybridSlice],
    groups: Vec<Group<'_>>,
) -> Positioned<Vec<Vec<Conditioned>>> {
    let slots = Gathered::slots_for(evidence);
    let nc = net.continuous.len();
    let mut batch = Gathered::new(slots, groups.iter().map(|g| g.items.len()).sum(), nc);
    let mut spans = Vec::with_capacity(groups.len());
    let mut tilts = Vec::with_capacity(groups.len());
    for (g, e) in groups.into_iter().zip(evidence) {
        if g.systems.is_none() {
            let missing = || (0, invalid(format!("{tracker} needs a model without nonlinear terms")));
            *g.systems = Some(Systems::of(net).ok_or_else(missing)?);
        }
        let systems = g.systems.as_mut().expect("set above");
        spans.push((batch.system_of.len(), g.items.len()));
        tilts.push((g.items.iter().map(|i| i.0).collect::<Vec<&[usize]>>(), g.transition));
        batch.push(net, systems, e, g.transition, g.items.into_iter());
    }
    let out = batch.run(engine, nc).map_err(|e| (0, e))?;
    spans
        .into_iter()
        .zip(evidence)
        .zip(tilts)
        .enumerate()
        .map(|(k, (((first, n), e), (states, transition)))| {
            let each = (&vec![true; n][..], &states[..], transition);
            let conditioned = unpack(net, each, e, (&out, first, slots)).map_err(|e| (k, e))?;
            Ok(conditioned.into_iter().map(|c| c.expect("every item is live")).collect())
        })
        .collect()
}

/// One [`expand_all`] request: `expand(net, previous, slice, evidence, how)` for a filter whose
/// table of systems is `systems`.
pub(crate) struct Expand<'a> {
    pub systems: &'a mut Option<Systems>,
    pub previous: &'a [Hypothesis],
    pub slice: usize,
    pub evidence: &'a HybridSlice,
    pub how: Expansion,
}

/// `expand` for every request, the Kalman steps of all their successors in one batch on
/// `engine` ([`condition`]): each request's successors and the log of their total weight. An
/// error comes with the position of the request whose input caused it.
pub(crate) fn expand_all(
    engine: &Engine,
    net: &HybridDbn,
    tracker: &str,
    requests: Vec<Expand<'_>>,
) -> Positioned<Vec<(Vec<Hypothesis>, f64)>> {
    let plans = requests
        .iter()
        .enumerate()
        .map(|(k, r)| successors(net, r.previous, r.slice, r.evidence, r.how).map_err(|e| (k, e)))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let evidence: Vec<&HybridSlice> = requests.iter().map(|r| r.evidence).collect();
    let starts: Vec<(&[Hypothesis], usize)> = requests.iter().map(|r| (r.previous, r.slice)).collect();
    let groups = requests
        .into_iter()
        .zip(&plans)
        .map(|(r, plan)| {
            let transition = r.slice > 0;
            let items = plan
                .iter()
                .map(|s| {
                    let h = transition.then(|| &r.previous[s.parent]);
                    (s.states.as_slice(), h.map(|h| (h.mean.as_slice(), h.cov.as_slice())))
                })
                .collect();
            Group { systems: r.systems, transition, items }
        })
        .collect();
    let conditioned = condition(engine, net, tracker, &evidence, groups)?;
    plans
        .into_iter()
        .zip(conditioned)
        .zip(starts)
        .enumerate()
        .map(|(k, ((plan, c), (previous, slice)))| assemble(previous, slice, plan, c).map_err(|e| (k, e)))
        .collect()
}

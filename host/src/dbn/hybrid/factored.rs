//! The factored hybrid belief state, the continuous extension of Boyen-Koller (Lerner, Parr,
//! Koller and Biswas, AAAI 2000, "decomposition"): the variables are split into subsystems, and
//! each keeps its own bounded mixture of hypotheses over its discrete variables and a Gaussian
//! over its continuous ones. A step multiplies the subsystems' mixtures into joint hypotheses
//! (block-diagonal Gaussians: the weak links between subsystems are what the last projection
//! dropped), expands and conditions them exactly, then projects the result back onto each
//! subsystem: the successors restricted to the subsystem's variables, those that share the
//! subsystem's new assignment and its hypothesis they came from merged by moment matching
//! (which sums out the other subsystems, exactly in weight and moments), and the rest reduced
//! to `K` as the unfactored filter reduces. `K` per subsystem represents up to `K^S` joint
//! hypotheses; the product a step expands is capped at [`PRODUCT_CAP`]. The subsystems are
//! given by the user, or found from the 2TBN's structure ([`subsystems_from_structure`]).
//!
//! With a lag ([`FactoredFilter::with_lag`]) each subsystem's reduction is decided by weights
//! smoothed over the later evidence, as [`super::smooth`] does for the unfactored filter: the
//! reduction of step `t - L` waits until step `t`, and each projected hypothesis of a
//! subsystem is ranked by its weight times the likelihood of the window's evidence under its
//! descendants in a factored forward run over the window (each subsystem bounded to as many
//! hypotheses as its projection had). A projected hypothesis has one parent in its subsystem,
//! so its descendants are well defined through later projections.

use std::borrow::Cow;
use std::collections::HashMap;

use super::HybridTracker;
use super::hypothesis::{self, Expansion, Hypothesis, Reduction, check_gaussians, expand, moment_match};
use super::kalman_batch::{Expand, expand_all};
use super::model::{HybridDbn, HybridSlice};
use super::smooth::{Joint, Mixture, Window, Windowed, on_host, step_all};
use super::systems::Systems;
use crate::runtime::{BelError, Engine, Result, invalid};

/// The most joint hypotheses a step multiplies out of the subsystems' mixtures.
pub const PRODUCT_CAP: usize = 1 << 16;

/// Subsystems read off the 2TBN's graph, one per observable unit: each hidden continuous
/// variable with a sensor of its own (an observed continuous child in the same slice) seeds a
/// subsystem; every other hidden continuous variable joins the seed nearest to it in the
/// continuous graph (parents in the same and the previous slice, either direction; ties to
/// the lower index), since a state no sensor sees is known only through the states it drives
/// or follows; each sensor joins its first hidden parent; each discrete variable joins the
/// first continuous variable that has it as a parent (a fault goes with what it acts on),
/// else the first subsystem. Without any sensor everything is one subsystem. On the two tanks
/// this is one subsystem per tank, the valve with the first (the split the README measures);
/// on the manoeuvring target and the delayed fault, whose one sensor sees a chain of hidden
/// states, it is the unfactored filter. Returns variable names, as `decompose=` takes them.
pub fn subsystems_from_structure(net: &HybridDbn) -> Vec<Vec<String>> {
    let nc = net.continuous.len();
    let cpds = |c: usize| [&net.continuous[c].prior, &net.continuous[c].transition];
    let hidden = |c: usize| !net.continuous[c].observed;
    // Undirected continuous graph.
    let mut adjacent = vec![Vec::new(); nc];
    for c in 0..nc {
        for cpd in cpds(c) {
            for &p in cpd.previous.iter().chain(&cpd.current) {
                if p != c {
                    adjacent[c].push(p);
                    adjacent[p].push(c);
                }
            }
        }
    }
    let seeds: Vec<usize> = (0..nc)
        .filter(|&c| hidden(c) && (0..nc).any(|o| !hidden(o) && cpds(o).iter().any(|cpd| cpd.current.contains(&c))))
        .collect();
    // Each continuous variable's unit: breadth-first from every seed at once, lower seeds
    // first, over hidden variables; sensors after, by their first hidden parent.
    let mut unit = vec![usize::MAX; nc];
    let mut queue: std::collections::VecDeque<usize> = seeds.iter().copied().collect();
    for (u, &c) in seeds.iter().enumerate() {
        unit[c] = u;
    }
    while let Some(c) = queue.pop_front() {
        let mut next: Vec<usize> =
            adjacent[c].iter().copied().filter(|&p| hidden(p) && unit[p] == usize::MAX).collect();
        next.sort_unstable();
        next.dedup();
        for p in next {
            unit[p] = unit[c];
            queue.push_back(p);
        }
    }
    for c in 0..nc {
        if unit[c] == usize::MAX {
            let parent =
                cpds(c).iter().flat_map(|cpd| cpd.current.iter()).find(|&&p| unit[p] != usize::MAX && hidden(p));
            unit[c] = parent.map_or(0, |&p| unit[p]);
        }
    }
    let units = seeds.len().max(1);
    let mut out: Vec<Vec<String>> = vec![Vec::new(); units];
    for (v, var) in net.discrete.variables.iter().enumerate() {
        let child = (0..nc).find(|&c| cpds(c).iter().any(|cpd| cpd.discrete.contains(&v)));
        out[child.map_or(0, |c| unit[c].min(units - 1))].push(var.name.clone());
    }
    for (c, var) in net.continuous.iter().enumerate() {
        out[unit[c].min(units - 1)].push(var.name.clone());
    }
    out.retain(|u| !u.is_empty());
    out
}

pub struct FactoredFilter<'n> {
    net: &'n HybridDbn,
    reduction: Reduction,
    how: Expansion,
    layout: Layout,
    steps: usize,
    /// Each subsystem's hypotheses, full-length with the other subsystems' entries 0: the
    /// belief now (`window.current`), and with a lag the steps whose reductions wait.
    window: Window<Vec<Vec<Hypothesis>>>,
    /// The linear-Gaussian systems this filter's batches have met ([`step_batch`]).
    systems: Option<Systems>,
}

/// The subsystem of each discrete variable and of each continuous one.
#[derive(Clone, Debug)]
pub(super) struct Layout {
    discrete_of: Vec<usize>,
    continuous_of: Vec<usize>,
}

impl<'n> FactoredFilter<'n> {
    /// `subsystems` lists variable names (discrete or continuous); each variable must be in
    /// exactly one. `reduction` (prune or collapse) bounds each subsystem's mixture.
    pub fn new(net: &'n HybridDbn, reduction: Reduction, subsystems: &[Vec<String>]) -> Result<FactoredFilter<'n>> {
        net.validate()?;
        reduction.check_bounded("a factored filter")?;
        let (nd, nc) = (net.discrete.variables.len(), net.continuous.len());
        let (mut discrete_of, mut continuous_of) = (vec![usize::MAX; nd], vec![usize::MAX; nc]);
        for (s, names) in subsystems.iter().enumerate() {
            for name in names {
                let slot = match (net.discrete.variable_index(name), net.continuous_index(name)) {
                    (Some(v), _) => &mut discrete_of[v],
                    (None, Some(c)) => &mut continuous_of[c],
                    (None, None) => {
                        return Err(invalid(format!(
                            "subsystem {s}: {name:?} is not a variable of {}",
                            net.discrete.name
                        )));
                    }
                };
                if *slot != usize::MAX {
                    return Err(invalid(format!("{name} is in two subsystems")));
                }
                *slot = s;
            }
        }
        let missing = discrete_of
            .iter()
            .zip(&net.discrete.variables)
            .map(|(&s, v)| (s, &v.name))
            .chain(continuous_of.iter().zip(&net.continuous).map(|(&s, v)| (s, &v.name)))
            .find(|(s, _)| *s == usize::MAX);
        if let Some((_, name)) = missing {
            return Err(invalid(format!("{name} is in no subsystem: every variable needs one")));
        }
        Ok(FactoredFilter {
            net,
            reduction,
            how: Expansion::default(),
            layout: Layout { discrete_of, continuous_of },
            steps: 0,
            window: Window::new(0, vec![Vec::new(); subsystems.len()]),
            systems: None,
        })
    }

    /// Decides each reduction with `lag` steps of later evidence (weight smoothing); 0 is the
    /// plain factored filter. Set before the first step.
    pub fn with_lag(mut self, lag: usize) -> Self {
        self.window = Window::new(lag, self.window.current.clone());
        self
    }

    /// Expands each joint hypothesis into at most `m` successors ([`Expansion`]); errors on 0.
    pub fn with_successors(mut self, m: usize) -> Result<Self> {
        self.how = self.how.with_successors(m)?;
        Ok(self)
    }

    /// `ln P(evidence so far)` as the factored filter estimates it.
    pub fn log_likelihood(&self) -> f64 {
        self.window.log_likelihood
    }

    fn windowed(&mut self) -> Windowed<'_, Vec<Vec<Hypothesis>>> {
        Windowed {
            cx: &self.layout,
            window: &mut self.window,
            systems: &mut self.systems,
            how: self.how,
            reduction: self.reduction,
        }
    }

    /// Each subsystem's mixture after one more step without a lag, reduced, and the log of
    /// the successors' total weight.
    fn reduced(&self, evidence: &HybridSlice) -> Result<(Vec<Vec<Hypothesis>>, f64)> {
        let parts = &self.window.current;
        let (joint, picks) = parts.joint(&self.layout, self.steps)?;
        let (next, log_total) = expand(self.net, &joint, self.steps, evidence, self.how)?;
        let mut next = parts.project(&self.layout, next, &picks);
        next.reduce(self.reduction, self.net.continuous.len());
        Ok((next, log_total))
    }
}

impl Layout {
    /// Every combination of one hypothesis per subsystem, as a joint hypothesis with a
    /// block-diagonal Gaussian whose `root` is its combination's index, and each combination's
    /// pick (the subsystems' hypotheses it took).
    fn product(&self, parts: &[Vec<Hypothesis>]) -> Result<(Vec<Hypothesis>, Vec<Vec<usize>>)> {
        let sizes: Vec<usize> = parts.iter().map(Vec::len).collect();
        let total = sizes.iter().try_fold(1usize, |a, &b| a.checked_mul(b)).unwrap_or(usize::MAX);
        if total > PRODUCT_CAP {
            return Err(BelError::TooLarge {
                what: "joint hypotheses of the factored hybrid filter's subsystems".into(),
                needed: total as u64,
                limit: PRODUCT_CAP as u64,
            });
        }
        let nc = self.continuous_of.len();
        check_gaussians(total, nc, "the factored filter's joint hypotheses")?;
        let mut out = Vec::with_capacity(total);
        let mut picks = Vec::with_capacity(total);
        let mut pick = vec![0usize; sizes.len()];
        for index in 0..total {
            let part = |s: usize| &parts[s][pick[s]];
            let states = self.discrete_of.iter().enumerate().map(|(v, &s)| part(s).states[v]).collect();
            let mean = self.continuous_of.iter().enumerate().map(|(c, &s)| part(s).mean[c]).collect();
            let cov = (0..nc * nc)
                .map(|ij| {
                    let (i, j) = (ij / nc, ij % nc);
                    let s = self.continuous_of[i];
                    if self.continuous_of[j] == s { part(s).cov[ij] } else { 0.0 }
                })
                .collect();
            let log_weight: f64 = (0..sizes.len()).map(|s| part(s).log_weight).sum();
            out.push(Hypothesis { states, log_weight, rank: log_weight, root: index, mean, cov });
            picks.push(pick.clone());
            // The next combination, the last subsystem fastest.
            for s in (0..sizes.len()).rev() {
                pick[s] += 1;
                if pick[s] < sizes[s] {
                    break;
                }
                pick[s] = 0;
            }
        }
        Ok((out, picks))
    }

    /// Subsystem `s`'s projection of the successors `next` of the combinations `picks` of
    /// `parts`: each restricted to `s`, and those with one assignment of `s` and one parent in
    /// `s` merged; each keeps its parent's `root`.
    fn project(
        &self,
        next: &[Hypothesis],
        picks: &[Vec<usize>],
        parts: &[Vec<Hypothesis>],
        s: usize,
    ) -> Vec<Hypothesis> {
        let nc = self.continuous_of.len();
        let mut groups: HashMap<(Vec<usize>, usize), Vec<usize>> = HashMap::new();
        let mut order = Vec::new();
        for (i, h) in next.iter().enumerate() {
            let own: Vec<usize> =
                h.states.iter().zip(&self.discrete_of).map(|(&x, &o)| if o == s { x } else { 0 }).collect();
            let parent = picks.get(h.root).map_or(0, |p| p[s]);
            let key = (own, parent);
            if !groups.contains_key(&key) {
                order.push(key.clone());
            }
            groups.entry(key).or_default().push(i);
        }
        order
            .into_iter()
            .map(|key| {
                let members = &groups[&key];
                let top = members.iter().map(|&i| next[i].log_weight).fold(f64::NEG_INFINITY, f64::max);
                let weighted: Vec<(f64, &Hypothesis)> =
                    members.iter().map(|&i| ((next[i].log_weight - top).exp(), &next[i])).collect();
                let (w, mean, cov) = moment_match(&weighted, nc);
                let log_weight = top + w.ln();
                let root = parts[s].get(key.1).map_or(0, |p| p.root);
                let h =
                    self.restrict(&Hypothesis { states: key.0, log_weight, rank: log_weight, root: 0, mean, cov }, s);
                Hypothesis { root, ..h }
            })
            .collect()
    }

    /// `h` restricted to subsystem `s`: the other subsystems' states, means and covariances 0.
    fn restrict(&self, h: &Hypothesis, s: usize) -> Hypothesis {
        let nc = self.continuous_of.len();
        let own = |c: usize| self.continuous_of[c] == s;
        Hypothesis {
            states: h.states.iter().zip(&self.discrete_of).map(|(&x, &o)| if o == s { x } else { 0 }).collect(),
            log_weight: h.log_weight,
            rank: h.rank,
            root: 0,
            mean: h.mean.iter().enumerate().map(|(c, &m)| if own(c) { m } else { 0.0 }).collect(),
            cov: (0..nc * nc).map(|ij| if own(ij / nc) && own(ij % nc) { h.cov[ij] } else { 0.0 }).collect(),
        }
    }
}

/// The factored belief: one mixture per subsystem. A step multiplies them out, and each
/// subsystem's projection of the successors is its next mixture; pruning, reducing, numbering
/// and ranking act on each subsystem's mixture alone (a projected hypothesis has one parent in
/// its subsystem, so its descendants are well defined through later projections).
impl Mixture for Vec<Vec<Hypothesis>> {
    type Context = Layout;

    fn joint(&self, layout: &Layout, steps: usize) -> Result<Joint<'_>> {
        if steps == 0 {
            return Ok((Cow::Owned(Vec::new()), Vec::new()));
        }
        let (joint, picks) = layout.product(self)?;
        Ok((Cow::Owned(joint), picks))
    }

    fn project(&self, layout: &Layout, next: Vec<Hypothesis>, picks: &[Vec<usize>]) -> Self {
        (0..self.len()).map(|s| layout.project(&next, picks, self, s)).collect()
    }

    fn prune_like(&mut self, like: &Self) {
        self.iter_mut().zip(like).for_each(|(part, own)| part.prune_like(own));
    }

    fn reduce(&mut self, reduction: Reduction, nc: usize) {
        self.iter_mut().for_each(|part| part.reduce(reduction, nc));
    }

    fn number(&mut self) {
        self.iter_mut().for_each(Mixture::number);
    }

    fn rank(&mut self, ahead: &Self) {
        self.iter_mut().zip(ahead).for_each(|(part, later)| part.rank(later));
    }
}

impl HybridTracker for FactoredFilter<'_> {
    fn step(&mut self, evidence: &HybridSlice) -> Result<f64> {
        if self.window.lag() == 0 {
            let (parts, log_total) = self.reduced(evidence)?;
            self.window.current = parts;
            self.window.log_likelihood += log_total;
            self.steps += 1;
            return Ok(log_total);
        }
        let net = self.net;
        let mut host = |requests: Vec<Expand<'_>>| on_host(net, requests);
        let logs = step_all(net, &mut [self.windowed()], &[evidence], &mut host).map_err(|(_, e)| e)?;
        self.steps += 1;
        Ok(logs[0])
    }

    fn hypotheses(&self) -> usize {
        self.window.current.iter().map(Vec::len).sum()
    }

    fn discrete_marginals(&self) -> Vec<Vec<f64>> {
        let cards = self.net.discrete.cardinalities();
        let each: Vec<Vec<Vec<f64>>> =
            self.window.current.iter().map(|p| hypothesis::discrete_marginals(&cards, p)).collect();
        self.layout.discrete_of.iter().enumerate().map(|(v, &s)| each[s][v].clone()).collect()
    }

    fn continuous_moments(&self) -> (Vec<f64>, Vec<f64>) {
        let nc = self.net.continuous.len();
        let each: Vec<(Vec<f64>, Vec<f64>)> =
            self.window.current.iter().map(|p| hypothesis::continuous_moments(nc, p)).collect();
        self.layout.continuous_of.iter().enumerate().map(|(c, &s)| (each[s].0[c], each[s].1[c])).unzip()
    }

    fn sensor_marginals(&self, evidence: &HybridSlice) -> Result<Vec<Vec<f64>>> {
        let parts: Vec<&[Hypothesis]> = self.window.current.iter().map(Vec::as_slice).collect();
        let layout = Some((&self.layout.discrete_of[..], &self.layout.continuous_of[..]));
        hypothesis::sensor_marginals(self.net, &parts, layout, evidence)
    }
}

/// Advances every filter (all of one linear model) by one slice, `evidence[i]` for
/// `filters[i]`, with the Kalman steps of every joint successor of every filter as one batch
/// on `engine` ([`Engine::kalman_step`]: f32, the kernel on a GPU, its twin on the CPU); the
/// product, the projection onto the subsystems and the reductions stay on the host in f64.
/// Filters with a lag step as the lagged filter does ([`super::smooth::step_all`]: each round
/// of the window's runs one batch); one call takes filters with a lag or filters without,
/// not both (a filter keeps its window's committed belief only on the lagged path). Returns
/// each filter's `ln P(slice | earlier evidence)`; an error comes with the position of the
/// filter whose input caused it (0 for the engine's own). Errors on a model without a fixed
/// linear system and on a call that mixes lags.
pub fn step_batch(
    engine: &Engine,
    filters: &mut [&mut FactoredFilter<'_>],
    evidence: &[&HybridSlice],
) -> std::result::Result<Vec<f64>, (usize, BelError)> {
    assert_eq!(filters.len(), evidence.len(), "one slice per filter");
    let at = |k: usize| move |e: BelError| (k, e);
    let Some(net) = filters.first().map(|f| f.net) else { return Ok(Vec::new()) };
    let what = "the factored filter's Kalman batch";
    if let Some(k) = filters.iter().position(|f| (f.window.lag() > 0) != (filters[0].window.lag() > 0)) {
        return Err((k, invalid("one factored batch takes filters with a lag or filters without one, not both")));
    }
    if filters[0].window.lag() > 0 {
        let mut windows: Vec<Windowed<'_, _>> = filters.iter_mut().map(|f| f.windowed()).collect();
        let logs = step_all(net, &mut windows, evidence, &mut |requests| expand_all(engine, net, what, requests))?;
        filters.iter_mut().for_each(|f| f.steps += 1);
        return Ok(logs);
    }
    // Each filter's joint hypotheses (the subsystems' product; none at slice 0) and which
    // subsystem hypotheses each combines.
    let joints: Vec<(Vec<Hypothesis>, Vec<Vec<usize>>)> = filters
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let (joint, picks) = f.window.current.joint(&f.layout, f.steps).map_err(at(k))?;
            Ok((joint.into_owned(), picks))
        })
        .collect::<std::result::Result<_, _>>()?;
    let requests = filters
        .iter_mut()
        .zip(&joints)
        .zip(evidence)
        .map(|((f, (joint, _)), e)| Expand {
            systems: &mut f.systems,
            previous: joint,
            slice: f.steps,
            evidence: e,
            how: f.how,
        })
        .collect();
    let expanded = expand_all(engine, net, what, requests)?;
    let nc = net.continuous.len();
    let mut logs = Vec::with_capacity(filters.len());
    for ((f, (_, picks)), (next, log_total)) in filters.iter_mut().zip(joints).zip(expanded) {
        let mut parts = f.window.current.project(&f.layout, next, &picks);
        parts.reduce(f.reduction, nc);
        f.window.current = parts;
        f.window.log_likelihood += log_total;
        f.steps += 1;
        logs.push(log_total);
    }
    Ok(logs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::builders::two_tanks;
    use crate::dbn::hybrid::HistoryFilter;

    fn names(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    /// The leaking tanks' levels (leak from step 4) as 14 slices of sensor readings.
    fn leaking() -> Vec<HybridSlice> {
        let (mut h1, mut h2) = (2.0f64, 1.0f64);
        (0..14)
            .map(|t| {
                if t > 0 {
                    let drain = if t >= 4 { 0.15 } else { 0.05 };
                    let flow = 0.1 * (h1 - h2);
                    (h1, h2) = (h1 + 0.2 - flow, h2 + flow - drain * h2);
                }
                HybridSlice { discrete: vec![None; 5], continuous: vec![None, None, Some(h1), Some(h2)] }
            })
            .collect()
    }

    /// One subsystem holding every variable is the unfactored filter.
    /// The structure gives the tanks one subsystem per tank (the valve with the first) and the
    /// single-sensor models one subsystem; `decompose=auto` runs the same filter as naming
    /// those subsystems.
    #[test]
    fn subsystems_are_found_from_the_structure() {
        let tanks = two_tanks();
        let found = subsystems_from_structure(&tanks);
        assert_eq!(
            found,
            vec![
                names(&["Pump", "Valve", "Bias1", "Level1", "Sensor1"]),
                names(&["Leak", "Stuck2", "Level2", "Sensor2"])
            ]
        );
        for net in [crate::dbn::builders::manoeuvring_target(), crate::dbn::builders::delayed_fault(3)] {
            assert_eq!(subsystems_from_structure(&net).len(), 1, "{}", net.discrete.name);
        }
        let auto: crate::dbn::hybrid::run::Method = "hybrid:3:decompose=auto".parse().unwrap();
        let given: crate::dbn::hybrid::run::Method =
            format!("hybrid:3:decompose={}", found.iter().map(|u| u.join("+")).collect::<Vec<_>>().join("/"))
                .parse()
                .unwrap();
        let engine = crate::runtime::Engine::cpu();
        let a = crate::dbn::hybrid::run::track(&tanks, &auto, &engine, 1, &leaking()).unwrap();
        let b = crate::dbn::hybrid::run::track(&tanks, &given, &engine, 1, &leaking()).unwrap();
        assert_eq!(a.marginals, b.marginals);
        assert_eq!(auto.to_string(), "hybrid:3:decompose=auto");
    }

    #[test]
    fn one_subsystem_is_the_unfactored_filter() {
        let net = two_tanks();
        let all = names(&["Pump", "Valve", "Leak", "Bias1", "Stuck2", "Level1", "Level2", "Sensor1", "Sensor2"]);
        for reduction in [Reduction::Prune(8), Reduction::Collapse(8)] {
            let mut plain = HistoryFilter::with_reduction(&net, reduction).unwrap();
            let mut factored = FactoredFilter::new(&net, reduction, std::slice::from_ref(&all)).unwrap();
            for slice in &leaking() {
                assert_eq!(plain.step(slice).unwrap(), factored.step(slice).unwrap());
                assert_eq!(plain.discrete_marginals(), factored.discrete_marginals());
                assert_eq!(plain.continuous_moments(), factored.continuous_moments());
            }
        }
    }

    /// Two subsystems, one per tank with its faults and sensor (the valve, which couples them,
    /// with the first), keep 8 hypotheses each and still diagnose the leak; bad subsystem lists
    /// are errors.
    #[test]
    fn two_subsystems_diagnose_the_leak() {
        let net = two_tanks();
        let split =
            [names(&["Pump", "Valve", "Bias1", "Level1", "Sensor1"]), names(&["Leak", "Stuck2", "Level2", "Sensor2"])];
        let mut f = FactoredFilter::new(&net, Reduction::Collapse(8), &split).unwrap();
        for slice in &leaking() {
            f.step(slice).unwrap();
            assert!(f.hypotheses() <= 16);
        }
        let m = f.discrete_marginals();
        assert!(m[2][1] > 0.9, "P(Leak) = {}", m[2][1]);
        for v in [0, 1, 3, 4] {
            assert!(m[v][1] < 0.1, "P(fault {v}) = {}", m[v][1]);
        }
        let err = |s: &[Vec<String>]| FactoredFilter::new(&net, Reduction::Prune(2), s).err().unwrap().to_string();
        assert!(err(&[names(&["Pump", "Pump"])]).contains("Pump is in two subsystems"));
        assert!(err(&[names(&["Pmp"])]).contains("\"Pmp\" is not a variable"));
        assert!(err(&split[..1]).contains("Leak is in no subsystem"));
    }

    /// One subsystem with a lag is the smoothed unfactored filter.
    #[test]
    fn one_subsystem_with_a_lag_is_the_smoothed_filter() {
        let net = two_tanks();
        let all = names(&["Pump", "Valve", "Leak", "Bias1", "Stuck2", "Level1", "Level2", "Sensor1", "Sensor2"]);
        for reduction in [Reduction::Prune(3), Reduction::Collapse(4)] {
            let mut smoothed = crate::dbn::hybrid::SmoothedFilter::new(&net, reduction, 2).unwrap();
            let mut factored = FactoredFilter::new(&net, reduction, std::slice::from_ref(&all)).unwrap().with_lag(2);
            for slice in &leaking() {
                assert!((smoothed.step(slice).unwrap() - factored.step(slice).unwrap()).abs() < 1e-9);
                let (a, b) = (smoothed.discrete_marginals(), factored.discrete_marginals());
                for (x, y) in a.iter().flatten().zip(b.iter().flatten()) {
                    assert!((x - y).abs() < 1e-12, "{a:?} {b:?}");
                }
                let ((ma, va), (mb, vb)) = (smoothed.continuous_moments(), factored.continuous_moments());
                for (x, y) in ma.iter().chain(&va).zip(mb.iter().chain(&vb)) {
                    assert!((x - y).abs() < 1e-9 * (1.0 + x.abs()), "{x} {y}");
                }
            }
        }
    }

    /// The delayed-evidence case (see `smooth`'s test) with the sensor in a subsystem of its
    /// own: at the step the fault's signature shows, the factored filter pruned to 2 hypotheses
    /// per subsystem has dropped the onset (P(fault) at most 0.1), and with a lag of the delay it
    /// kept it (at least 0.9).
    #[test]
    fn a_lag_keeps_a_delayed_fault_in_the_factored_filter() {
        let (delay, onset) = (3, 6);
        let net = crate::dbn::builders::delayed_fault(delay);
        let sensor = net.continuous_index("Sensor").unwrap();
        let nc = net.continuous.len();
        let slices: Vec<HybridSlice> = (0..=onset + delay)
            .map(|t| {
                let mut continuous = vec![None; nc];
                continuous[sensor] = Some(if t >= onset + delay { 1.0 } else { 0.0 });
                HybridSlice { discrete: vec![None], continuous }
            })
            .collect();
        let split = [names(&["Fault", "Stage0", "Stage1", "Stage2", "Stage3"]), names(&["Sensor"])];
        let fault_at_end = |lag: usize| {
            let mut f = FactoredFilter::new(&net, Reduction::Prune(2), &split).unwrap().with_lag(lag);
            for s in &slices {
                f.step(s).unwrap();
            }
            f.discrete_marginals()[0][1]
        };
        let (plain, smoothed) = (fault_at_end(0), fault_at_end(delay));
        assert!(plain <= 0.1, "without a lag {plain}");
        assert!(smoothed >= 0.9, "with a lag of {delay}: {smoothed}");
    }
}

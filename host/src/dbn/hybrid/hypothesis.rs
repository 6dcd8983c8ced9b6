//! The belief state the hybrid filters share: weighted hypotheses, each a slice's discrete
//! assignment with the joint Gaussian of the slice's continuous variables given its history
//! and the evidence; one step's exact expansion of a set of them under a slice's evidence
//! ([`expand`]); and the reductions that bound the set ([`Reduction`], [`reduce`]).

use super::model::{HybridDbn, HybridSlice, SoftmaxSensor};
use crate::dbn::model::TemporalCpt;
use crate::pgm::model::clg::LinearGaussian;
use crate::pgm::model::expression::Expr;
use crate::quadrature::{Gaussian, Rule, nonlinear_joint, tilt_log};
use crate::runtime::{BelError, Result, invalid, limits};

/// A history's end: its slice's discrete assignment, log-weight, and the Gaussian of the
/// slice's continuous variables (covariance row-major).
#[derive(Clone, Debug)]
pub(crate) struct Hypothesis {
    pub states: Vec<usize>,
    pub log_weight: f64,
    /// The log-weight a reduction ranks by and merges by: the filtered weight unless a
    /// smoother ([`super::smooth`]) replaced it with one that has seen later evidence.
    pub rank: f64,
    /// Which hypothesis of the set it was expanded from descends from: [`expand`] copies it,
    /// so a smoother can sum a hypothesis' descendants.
    pub root: usize,
    pub mean: Vec<f64>,
    pub cov: Vec<f64>,
}

impl Hypothesis {
    /// The one hypothesis before slice 0: no assignment, no continuous variables.
    pub(crate) fn empty() -> Hypothesis {
        Hypothesis { states: Vec::new(), log_weight: 0.0, rank: 0.0, root: 0, mean: Vec::new(), cov: Vec::new() }
    }
}

/// What a step does when it holds more hypotheses than its bound.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reduction {
    /// Keep every history; more than `cap` is an error.
    Exact { cap: usize },
    /// Keep the `K` heaviest.
    Prune(usize),
    /// Merge same-assignment hypotheses, cheapest first, down to `K` (pruning the lightest when
    /// more than `K` distinct assignments remain).
    Collapse(usize),
}

impl Reduction {
    /// Errors on a bound of 0.
    pub(crate) fn check(self) -> Result<()> {
        if matches!(self, Reduction::Prune(0) | Reduction::Collapse(0) | Reduction::Exact { cap: 0 }) {
            return Err(invalid("a hybrid filter keeps at least one hypothesis"));
        }
        Ok(())
    }

    /// [`Self::check`], and errors on the exact filter: `what` bounds the hypotheses.
    pub(crate) fn check_bounded(self, what: &str) -> Result<()> {
        self.check()?;
        if matches!(self, Reduction::Exact { .. }) {
            return Err(invalid(format!("{what} bounds the hypotheses: prune or collapse, not exact")));
        }
        Ok(())
    }
}

/// Errors unless `evidence` has an entry per variable and its discrete states are in range.
pub(crate) fn check_slice(net: &HybridDbn, evidence: &HybridSlice) -> Result<()> {
    let cards = net.evidence_cardinalities();
    let nc = net.continuous.len();
    if evidence.discrete.len() != cards.len() || evidence.continuous.len() != nc {
        return Err(invalid(format!(
            "a hybrid slice needs {} discrete and {nc} continuous entries, got {} and {}",
            cards.len(),
            evidence.discrete.len(),
            evidence.continuous.len()
        )));
    }
    if let Some((v, s)) =
        evidence.discrete.iter().enumerate().find_map(|(v, s)| s.filter(|&s| s >= cards[v]).map(|s| (v, s)))
    {
        return Err(invalid(format!("state {s} of {} is out of range", net.evidence_entry(v).0)));
    }
    Ok(())
}

/// `ln P(d | previous)` of a slice's discrete assignment `d` under `cpts` (the prior's, with
/// `previous` empty, or the transition's).
pub(crate) fn assignment_log_p(cpts: &[TemporalCpt], cards: &[usize], previous: &[usize], d: &[usize]) -> f64 {
    cpts.iter()
        .enumerate()
        .map(|(v, cpt)| {
            let row = cpt.previous.iter().map(|&p| (p, previous[p])).chain(cpt.current.iter().map(|&p| (p, d[p])));
            let at = row.fold(0, |i, (p, s)| i * cards[p] + s) * cards[v] + d[v];
            cpt.table[at].ln()
        })
        .sum()
}

/// How a step expands: at most `successors` successors of each hypothesis, its most probable
/// ones under the prior given its past (the transition's CPTs at its assignment: the seed's
/// footnote 1), or all; and at most `cap` in all, beyond which it is an error (the exact
/// filter's guard).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Expansion {
    pub cap: Option<usize>,
    pub successors: Option<usize>,
}

impl Expansion {
    /// The same with at most `m` successors per hypothesis; errors on 0.
    pub fn with_successors(self, m: usize) -> Result<Expansion> {
        if m == 0 {
            return Err(invalid("a bounded filter expands each hypothesis into at least one successor"));
        }
        Ok(Expansion { successors: Some(m), ..self })
    }
}

/// The successors of every hypothesis in `previous` (ignored at slice 0) that `how` allows,
/// under the slice's evidence, with weights normalised in log space, and `ln P(this slice's
/// evidence | the earlier evidence)` (over the successors kept). Successors inherit their
/// parent's `root`; their `rank` is their weight. The prior of every assignment is evaluated;
/// the Kalman steps, the cost, only for those kept. Errors on a bad slice, on evidence
/// impossible under every successor, on an observed variable with variance 0, and past the cap.
pub(crate) fn expand(
    net: &HybridDbn,
    previous: &[Hypothesis],
    slice: usize,
    evidence: &HybridSlice,
    how: Expansion,
) -> Result<(Vec<Hypothesis>, f64)> {
    let successors = successors(net, previous, slice, evidence, how)?;
    let transition = slice > 0;
    let order = net.continuous_order(transition);
    let root = Hypothesis::empty();
    let conditioned = successors
        .iter()
        .map(|s| {
            let h = if transition { &previous[s.parent] } else { &root };
            continuous_step(net, h, &s.states, &order, evidence, transition)
        })
        .collect::<Result<Vec<_>>>()?;
    assemble(previous, slice, successors, conditioned)
}

/// A successor [`successors`] keeps: the hypothesis it extends (its index; 0 at slice 0), the
/// slice's discrete assignment and its log prior given that hypothesis' past.
pub(crate) struct Successor {
    pub parent: usize,
    pub states: Vec<usize>,
    pub log_p: f64,
}

/// The first half of [`expand`]: the successors `how` allows, before any Kalman step. Errors
/// on a bad slice and past the cap.
pub(crate) fn successors(
    net: &HybridDbn,
    previous: &[Hypothesis],
    slice: usize,
    evidence: &HybridSlice,
    how: Expansion,
) -> Result<Vec<Successor>> {
    check_slice(net, evidence)?;
    let cards = net.discrete.cardinalities();
    let transition = slice > 0;
    let root = [Hypothesis::empty()];
    let previous: &[Hypothesis] = if transition { previous } else { &root };
    let cpts = if transition { &net.discrete.transition } else { &net.discrete.prior };
    let assignments = assignments(&cards, &evidence.discrete[..cards.len()]);
    // Sized before allocating: every successor holds a Gaussian of `nc (nc + 1)` entries.
    let per_parent = how.successors.map_or(assignments.len(), |m| m.min(assignments.len()));
    let most = how.cap.map_or(usize::MAX, |c| c.saturating_add(1)).min(previous.len().saturating_mul(per_parent));
    check_gaussians(most, net.continuous.len(), "a hybrid filter step's successors")?;
    let mut out = Vec::new();
    for (parent, h) in previous.iter().enumerate() {
        let mut kept: Vec<(&Vec<usize>, f64)> = assignments
            .iter()
            .map(|d| (d, assignment_log_p(cpts, &cards, &h.states, d)))
            .filter(|(_, log_p)| *log_p > f64::NEG_INFINITY)
            .collect();
        if let Some(m) = how.successors
            && kept.len() > m
        {
            // The most probable under the prior given the past, ties in enumeration order.
            kept.sort_by(|a, b| b.1.total_cmp(&a.1));
            kept.truncate(m);
        }
        out.extend(kept.into_iter().map(|(d, log_p)| Successor { parent, states: d.clone(), log_p }));
        if let Some(cap) = how.cap
            && out.len() > cap
        {
            return Err(BelError::TooLarge {
                what: "discrete histories of the exact hybrid filter".into(),
                needed: (previous.len() * assignments.len()) as u64,
                limit: cap as u64,
            });
        }
    }
    Ok(out)
}

/// The second half of [`expand`]: the successors of `previous` with their Gaussians and
/// evidence densities `conditioned`, weighted and normalised. Errors on evidence impossible
/// under every successor.
pub(crate) fn assemble(
    previous: &[Hypothesis],
    slice: usize,
    successors: Vec<Successor>,
    conditioned: Vec<(Vec<f64>, Vec<f64>, f64)>,
) -> Result<(Vec<Hypothesis>, f64)> {
    let root = Hypothesis::empty();
    let mut next: Vec<Hypothesis> = successors
        .into_iter()
        .zip(conditioned)
        .map(|(s, (mean, cov, log_density))| {
            let h = if slice > 0 { &previous[s.parent] } else { &root };
            let log_weight = h.log_weight + s.log_p + log_density;
            Hypothesis { states: s.states, log_weight, rank: log_weight, root: h.root, mean, cov }
        })
        .collect();
    next.retain(|h| h.log_weight > f64::NEG_INFINITY);
    if next.is_empty() {
        return Err(invalid(format!("slice {slice}: the evidence is impossible under every history")));
    }
    let log_total = renormalise(&mut next);
    Ok((next, log_total))
}

/// Errors unless `count` Gaussians over `nc` variables (mean and covariance) fit the table
/// limit ([`limits::TABLE_ENTRIES`]).
pub(crate) fn check_gaussians(count: usize, nc: usize, what: &str) -> Result<()> {
    let entries = limits::checked_product([count, nc * nc + nc]).and_then(|e| usize::try_from(e).ok());
    limits::TABLE_ENTRIES.check_usize(entries.unwrap_or(usize::MAX), &format!("the Gaussians of {what}"))
}

/// The slice's continuous Gaussian under history `h` extended by `d` (the prior's CPDs unless
/// `transition`), conditioned on the slice's continuous evidence, and that evidence's
/// log-density: one Kalman prediction and one scalar update per observed variable.
///
/// An observed variable that is no variable's current parent and has no previous-slice
/// parent (a plain sensor reading) is not predicted into the joint: it is applied as a
/// measurement of its parents, whose block is all its update touches. On a plant whose slice is
/// half sensors this halves the Gaussian the updates run over, a quarter of the work; the
/// result is the same (the sensor's own entries are its value, with no variance).
pub(crate) fn continuous_step(
    net: &HybridDbn,
    h: &Hypothesis,
    d: &[usize],
    order: &[usize],
    evidence: &HybridSlice,
    transition: bool,
) -> Result<(Vec<f64>, Vec<f64>, f64)> {
    let cards = net.discrete.cardinalities();
    let nc = net.continuous.len();
    let cpd_of = |c: usize| net.continuous[c].cpd(transition);
    let readings_mask = readings(net, evidence, transition);
    let reading = |c: usize| readings_mask[c];
    // The joint over (previous slice, this slice's variables but the readings): previous first.
    let m = 2 * nc;
    let mut mean = vec![0.0; m];
    let mut cov = vec![0.0; m * m];
    if transition {
        for i in 0..nc {
            mean[i] = h.mean[i];
            cov[i * m..i * m + nc].copy_from_slice(&h.cov[i * nc..(i + 1) * nc]);
        }
    }
    let regression = |c: usize, mean: &[f64], cov: &[f64]| -> Result<(LinearGaussian, Vec<usize>)> {
        let cpd = cpd_of(c);
        let row = cpd.row(&cards, d);
        let parents: Vec<usize> = cpd.previous.iter().copied().chain(cpd.current.iter().map(|&p| nc + p)).collect();
        let lg = match cpd.nonlinear_term(row) {
            Some(f) => linearise(&cpd.table[row], f, &parents, (mean, cov, m))
                .map_err(|e| invalid(format!("{}'s nonlinear term: {}", net.continuous[c].name, e.detail())))?,
            None => cpd.table[row].clone(),
        };
        Ok((lg, parents))
    };
    let mut readings = Vec::new();
    for &c in order {
        if reading(c) {
            readings.push(c);
            continue;
        }
        let (lg, parents) = regression(c, &mean, &cov)?;
        let x = nc + c;
        mean[x] = lg.intercept + parents.iter().zip(&lg.coefficients).map(|(&p, a)| a * mean[p]).sum::<f64>();
        for j in 0..m {
            if j == x {
                continue;
            }
            let v: f64 = parents.iter().zip(&lg.coefficients).map(|(&p, a)| a * cov[p * m + j]).sum();
            cov[x * m + j] = v;
            cov[j * m + x] = v;
        }
        let own: f64 = parents.iter().zip(&lg.coefficients).map(|(&p, a)| a * cov[p * m + x]).sum();
        cov[x * m + x] = own + lg.variance;
    }
    // The readings' regressions at the predicted moments (as for the variables in the joint,
    // whose nonlinear terms are linearised before any evidence), over slice positions.
    let measurements: Vec<(usize, LinearGaussian, Vec<usize>)> = readings
        .iter()
        .map(|&c| regression(c, &mean, &cov).map(|(lg, parents)| (c, lg, parents.iter().map(|p| p - nc).collect())))
        .collect::<Result<_>>()?;
    // The evidence is on this slice only: condition the block of the variables kept.
    let (kept, at) = block_of(&readings_mask);
    let k = kept.len();
    let mut block_mean: Vec<f64> = kept.iter().map(|&c| mean[nc + c]).collect();
    let mut block: Vec<f64> =
        kept.iter().flat_map(|&i| kept.iter().map(move |&j| (i, j))).map(|(i, j)| cov[(nc + i) * m + nc + j]).collect();
    drop(cov);
    let mut log_density = 0.0;
    let undefined = |c: usize, s: f64| {
        invalid(format!(
            "{} is observed but has variance {s} under a history: its density is not defined",
            net.continuous[c].name
        ))
    };
    // One scalar update: `gain_row` is Cov(block, y), `s` Var(y), `r` the innovation.
    let mut update = |block_mean: &mut [f64], block: &mut [f64], gain_row: &[f64], s: f64, r: f64| {
        log_density += -0.5 * (r * r / s + s.ln() + (2.0 * std::f64::consts::PI).ln());
        for i in 0..k {
            let g = gain_row[i] / s;
            block_mean[i] += g * r;
            let row = &mut block[i * k..(i + 1) * k];
            for (b, c) in row.iter_mut().zip(gain_row) {
                *b -= g * c;
            }
        }
    };
    for (&c, value) in kept.iter().zip(kept.iter().map(|&c| evidence.continuous[c])) {
        let Some(value) = value else { continue };
        let x = at[c];
        let s = block[x * k + x];
        if s.is_nan() || s <= 0.0 {
            return Err(undefined(c, s));
        }
        let row: Vec<f64> = block[x * k..(x + 1) * k].to_vec();
        let r = value - block_mean[x];
        update(&mut block_mean, &mut block, &row, s, r);
    }
    for (c, lg, parents) in &measurements {
        let value = evidence.continuous[*c].expect("a reading has a value");
        let mut gain_row = vec![0.0; k];
        let mut predicted = lg.intercept;
        for (&p, a) in parents.iter().zip(&lg.coefficients) {
            let i = at[p];
            predicted += a * block_mean[i];
            for (g, b) in gain_row.iter_mut().zip(&block[i * k..(i + 1) * k]) {
                *g += a * b;
            }
        }
        let s = lg.variance + parents.iter().zip(&lg.coefficients).map(|(&p, a)| a * gain_row[at[p]]).sum::<f64>();
        if s.is_nan() || s <= 0.0 {
            return Err(undefined(*c, s));
        }
        update(&mut block_mean, &mut block, &gain_row, s, value - predicted);
    }
    log_density += tilt_by_sensors(net, d, &at, evidence, (&mut block_mean, &mut block))?;
    let mut slice_mean = vec![0.0; nc];
    let mut slice_cov = vec![0.0; nc * nc];
    for c in 0..nc {
        slice_mean[c] = if at[c] == usize::MAX { evidence.continuous[c].unwrap_or(0.0) } else { block_mean[at[c]] };
    }
    for (i, &a) in kept.iter().enumerate() {
        for (j, &b) in kept.iter().enumerate() {
            slice_cov[a * nc + b] = block[i * k + j];
        }
    }
    Ok((slice_mean, slice_cov, log_density))
}

/// Which continuous variables [`continuous_step`] applies as plain readings rather than
/// predicting them into the joint: observed in `evidence`, no variable's current parent, and
/// no previous-slice parent (the prior's CPDs unless `transition`).
fn readings(net: &HybridDbn, evidence: &HybridSlice, transition: bool) -> Vec<bool> {
    let nc = net.continuous.len();
    let cpd_of = |c: usize| net.continuous[c].cpd(transition);
    let mut is_parent = vec![false; nc];
    for c in 0..nc {
        for &p in &cpd_of(c).current {
            is_parent[p] = true;
        }
    }
    (0..nc)
        .map(|c| {
            net.continuous[c].observed
                && evidence.continuous[c].is_some()
                && !is_parent[c]
                && cpd_of(c).previous.is_empty()
        })
        .collect()
}

/// The block of a slice's conditioning: the variables that are not `reading`, and each
/// variable's position among them (`usize::MAX` for a reading).
fn block_of(reading: &[bool]) -> (Vec<usize>, Vec<usize>) {
    let kept: Vec<usize> = (0..reading.len()).filter(|&c| !reading[c]).collect();
    let mut at = vec![usize::MAX; reading.len()];
    for (i, &c) in kept.iter().enumerate() {
        at[c] = i;
    }
    (kept, at)
}

/// Every softmax sensor `evidence` reads, under the slice's discrete states `d`, tilting the
/// block (`at[c]`: variable `c`'s position, `usize::MAX` for a reading) in turn
/// ([`tilt_by_sensor`]); the log-likelihood they add.
fn tilt_by_sensors(
    net: &HybridDbn,
    d: &[usize],
    at: &[usize],
    evidence: &HybridSlice,
    (block_mean, block): (&mut [f64], &mut [f64]),
) -> Result<f64> {
    let cards = net.discrete.cardinalities();
    let nd = cards.len();
    let mut log_likelihood = 0.0;
    for (s, sensor) in net.softmax.iter().enumerate() {
        let Some(class) = evidence.discrete[nd + s] else { continue };
        let row = sensor.row(&cards, d);
        log_likelihood += tilt_by_sensor(sensor, (row, class), at, evidence, (&mut *block_mean, &mut *block))
            .map_err(|e| invalid(format!("softmax sensor {}: {}", sensor.name, e.detail())))?;
    }
    Ok(log_likelihood)
}

/// The softmax sensors `evidence` reads applied to a slice's Gaussian that is already
/// conditioned on the slice's continuous readings (`mean`, `cov` over every continuous
/// variable, as a Kalman batch gives it back; `d` the slice's discrete states): the tilt
/// [`continuous_step`] makes after its updates, over the same block (the readings left out),
/// written back into `mean` and `cov`. Returns the log-likelihood the sensors add (0 without
/// any).
pub(crate) fn tilt_slice(
    net: &HybridDbn,
    d: &[usize],
    evidence: &HybridSlice,
    transition: bool,
    (mean, cov): (&mut [f64], &mut [f64]),
) -> Result<f64> {
    let nd = net.discrete.variables.len();
    if evidence.discrete[nd..].iter().all(Option::is_none) {
        return Ok(0.0);
    }
    let nc = net.continuous.len();
    let (kept, at) = block_of(&readings(net, evidence, transition));
    let k = kept.len();
    let mut block_mean: Vec<f64> = kept.iter().map(|&c| mean[c]).collect();
    let full: &[f64] = cov;
    let mut block: Vec<f64> = kept.iter().flat_map(|&i| kept.iter().map(move |&j| full[i * nc + j])).collect();
    // A batch's Gaussian is f32 arithmetic: an observed variable kept in the block has a
    // variance of a few 1e-7 of either sign where the host's update leaves 0 (which the
    // sensor's quadrature can take), and the block is symmetric only to rounding. Both as the
    // host has them.
    for (i, &c) in kept.iter().enumerate() {
        if let Some(v) = evidence.continuous[c] {
            block_mean[i] = v;
            (0..k).for_each(|j| (block[i * k + j], block[j * k + i]) = (0.0, 0.0));
        }
    }
    for i in 0..k {
        for j in 0..i {
            let m = 0.5 * (block[i * k + j] + block[j * k + i]);
            (block[i * k + j], block[j * k + i]) = (m, m);
        }
    }
    let log_likelihood = tilt_by_sensors(net, d, &at, evidence, (&mut block_mean, &mut block))?;
    for (i, &a) in kept.iter().enumerate() {
        mean[a] = block_mean[i];
        for (j, &b) in kept.iter().enumerate() {
            cov[a * nc + b] = block[i * k + j];
        }
    }
    Ok(log_likelihood)
}

/// A softmax sensor's continuous parents with the slice's readings in place (0 where a
/// parent is in the block instead).
fn parents_read(sensor: &SoftmaxSensor, evidence: &HybridSlice) -> Vec<f64> {
    sensor.continuous.iter().map(|&c| evidence.continuous[c].unwrap_or(0.0)).collect()
}

/// What the quadrature of a softmax sensor integrates over: its parents in a Gaussian block
/// (`inside`: position among the sensor's parents, position in the block), their mean `mu`
/// and covariance `p` (with 1e-12, relative, on the diagonal, so that a parent known exactly
/// keeps the factorisation), and the parents read from the evidence in `x`. Reading a sensor
/// ([`tilt_by_sensor`]) and predicting an unread one ([`sensor_marginals`]) take the same
/// integral, so that a prediction is exactly the likelihood that reading the state would add.
struct SensorParents {
    x: Vec<f64>,
    inside: Vec<(usize, usize)>,
    mu: Vec<f64>,
    p: Vec<f64>,
    gauss: Gaussian,
}

impl SensorParents {
    /// `None` when no parent is in the block (every parent read).
    fn new(
        sensor: &SoftmaxSensor,
        at: &[usize],
        evidence: &HybridSlice,
        (block_mean, block): (&[f64], &[f64]),
    ) -> Result<Option<SensorParents>> {
        let k = block_mean.len();
        let inside: Vec<(usize, usize)> = sensor
            .continuous
            .iter()
            .enumerate()
            .filter(|&(_, &c)| at[c] != usize::MAX)
            .map(|(j, &c)| (j, at[c]))
            .collect();
        if inside.is_empty() {
            return Ok(None);
        }
        let q = inside.len();
        let mu: Vec<f64> = inside.iter().map(|&(_, i)| block_mean[i]).collect();
        let mut p: Vec<f64> =
            inside.iter().flat_map(|&(_, i)| inside.iter().map(move |&(_, j)| block[i * k + j])).collect();
        let scale = (0..q).map(|i| p[i * q + i]).fold(1.0, f64::max);
        for i in 0..q {
            p[i * q + i] += 1e-12 * scale;
        }
        let gauss = Gaussian::new(mu.clone(), &p)?;
        Ok(Some(SensorParents { x: parents_read(sensor, evidence), inside, mu, p, gauss }))
    }

    /// The Gaussian tilted by `P(class | parents)` under row `row` (Gauss-Hermite, 7 points
    /// per parent up to 3 parents, degree 13; a level-3 Smolyak grid above); its `log_z` is
    /// `ln E[P(class | parents)]`.
    fn tilt(&self, sensor: &SoftmaxSensor, row: usize, class: usize) -> Result<crate::quadrature::Tilted> {
        let rule = if self.inside.len() <= 3 { Rule::GaussHermite { n: 7 } } else { Rule::Smolyak { level: 3 } };
        tilt_log(&self.gauss, &rule, |y| {
            let mut x = self.x.clone();
            for (&(j, _), v) in self.inside.iter().zip(y) {
                x[j] = *v;
            }
            sensor.log_prob(row, class, &x)
        })
    }
}

/// Every softmax sensor's distribution given the evidence so far, `[sensor][class]`: one-hot
/// where `evidence` reads it, else `E[P(class | parents)]` under the mixture, each
/// hypothesis's Gaussian integrated as reading the sensor would ([`SensorParents`]). The
/// belief is the product of the mixtures `parts` (one for an unfactored filter); `part_of`
/// gives the part of each discrete and each continuous variable (`None`: all in part 0).
/// Parents in different parts are independent, as the factored belief has them.
pub(crate) fn sensor_marginals(
    net: &HybridDbn,
    parts: &[&[Hypothesis]],
    part_of: Option<(&[usize], &[usize])>,
    evidence: &HybridSlice,
) -> Result<Vec<Vec<f64>>> {
    if net.softmax.is_empty() {
        return Ok(Vec::new());
    }
    let nd = net.discrete.variables.len();
    let cards = net.discrete.cardinalities();
    let discrete_part = |v: usize| part_of.map_or(0, |(d, _)| d[v]);
    let continuous_part = |c: usize| part_of.map_or(0, |(_, c2)| c2[c]);
    let mut out = Vec::with_capacity(net.softmax.len());
    for (j, sensor) in net.softmax.iter().enumerate() {
        let classes = sensor.states.len();
        if let Some(read) = evidence.discrete.get(nd + j).copied().flatten() {
            out.push((0..classes).map(|c| f64::from(u8::from(c == read))).collect());
            continue;
        }
        // The block is the sensor's own parents: hidden ones at their position among them,
        // read ones values.
        let m = sensor.continuous.len();
        let mut at = vec![usize::MAX; net.continuous.len()];
        for (i, &c) in sensor.continuous.iter().enumerate() {
            if evidence.continuous[c].is_none() {
                at[c] = i;
            }
        }
        let mut needed: Vec<usize> = sensor
            .discrete
            .iter()
            .map(|&v| discrete_part(v))
            .chain(sensor.continuous.iter().map(|&c| continuous_part(c)))
            .collect();
        needed.sort_unstable();
        needed.dedup();
        if needed.is_empty() {
            needed.push(0);
        }
        let combinations = needed.iter().try_fold(1usize, |n, &q| n.checked_mul(parts[q].len()));
        if combinations.is_none_or(|n| n > super::factored::PRODUCT_CAP) {
            return Err(invalid(format!(
                "softmax sensor {}: its parents' subsystems hold more than {} joint hypotheses",
                sensor.name,
                super::factored::PRODUCT_CAP
            )));
        }
        let mut p = vec![0.0; classes];
        let mut pick = vec![0usize; needed.len()];
        'combinations: loop {
            let chosen: Vec<&Hypothesis> = needed.iter().zip(&pick).map(|(&q, &i)| &parts[q][i]).collect();
            let weight: f64 = chosen.iter().map(|h| h.log_weight).sum::<f64>().exp();
            let of = |part: usize| chosen[needed.iter().position(|&q| q == part).unwrap_or(0)];
            let mut d = vec![0usize; cards.len()];
            for &v in &sensor.discrete {
                d[v] = of(discrete_part(v)).states[v];
            }
            let row = sensor.row(&cards, &d);
            // The parents' joint: each part's own moments, 0 across parts.
            let nc = net.continuous.len();
            let mut mean = vec![0.0; m];
            let mut cov = vec![0.0; m * m];
            for (i, &a) in sensor.continuous.iter().enumerate() {
                let h = of(continuous_part(a));
                mean[i] = h.mean[a];
                for (k, &b) in sensor.continuous.iter().enumerate() {
                    if continuous_part(b) == continuous_part(a) {
                        cov[i * m + k] = h.cov[a * nc + b];
                    }
                }
            }
            match SensorParents::new(sensor, &at, evidence, (&mean, &cov))? {
                None => {
                    let x = parents_read(sensor, evidence);
                    for (c, p) in p.iter_mut().enumerate() {
                        *p += weight * sensor.log_prob(row, c, &x).exp();
                    }
                }
                Some(parents) => {
                    for (c, p) in p.iter_mut().enumerate() {
                        *p += weight * parents.tilt(sensor, row, c)?.log_z.exp();
                    }
                }
            }
            for (i, &q) in needed.iter().enumerate() {
                pick[i] += 1;
                if pick[i] < parts[q].len() {
                    continue 'combinations;
                }
                pick[i] = 0;
            }
            break;
        }
        out.push(p);
    }
    Ok(out)
}

/// Tilts the slice's Gaussian (`block_mean`, `block`: the variables `kept`, position `at[c]`
/// of variable `c`, `usize::MAX` for a reading known from `evidence`) by softmax sensor
/// `sensor`'s probability of its observed `class` under row `row`, and returns its log
/// likelihood `ln E[P(class | x)]`. The tilt is by quadrature over the sensor's parents in the
/// block (Gauss-Hermite, 7 points per parent up to 3 parents, degree 13; a level-3 Smolyak
/// grid above), replaced by the Gaussian of the same moments, and carried to the rest of the
/// block through its linear-Gaussian dependence on those parents (`K = Cov(block, p) P^-1`:
/// mean `+= K (m' - m)`, covariance `+= K (P' - P) K^T`), so the joint's first two moments are
/// those of the tilted density, as the augmented CLG enumeration tilts
/// ([`crate::pgm::infer::augmented`]). Parents known exactly (readings) enter as their values.
fn tilt_by_sensor(
    sensor: &SoftmaxSensor,
    (row, class): (usize, usize),
    at: &[usize],
    evidence: &HybridSlice,
    (block_mean, block): (&mut [f64], &mut [f64]),
) -> Result<f64> {
    let k = block_mean.len();
    let Some(parents) = SensorParents::new(sensor, at, evidence, (block_mean, block))? else {
        return Ok(sensor.log_prob(row, class, &parents_read(sensor, evidence)));
    };
    let tilted = parents.tilt(sensor, row, class)?;
    let SensorParents { inside, mu, p, .. } = parents;
    let q = inside.len();
    let dims: Vec<usize> = (0..q).collect();
    let (l, _) =
        cholesky(&p, q, &dims).ok_or_else(|| invalid("a softmax sensor's parents have no positive covariance"))?;
    // K's rows: g_i = P^-1 Cov(p, block_i).
    let gains: Vec<Vec<f64>> =
        (0..k).map(|i| solve(&l, q, &inside.iter().map(|&(_, j)| block[j * k + i]).collect::<Vec<f64>>())).collect();
    let shift: Vec<f64> = tilted.mean.iter().zip(&mu).map(|(a, b)| a - b).collect();
    let change: Vec<f64> = (0..q * q).map(|ab| tilted.cov[ab] - p[ab]).collect();
    for i in 0..k {
        block_mean[i] += gains[i].iter().zip(&shift).map(|(g, s)| g * s).sum::<f64>();
        // (P' - P) g_i, then g_j . that for every j.
        let dg: Vec<f64> = (0..q).map(|a| (0..q).map(|b| change[a * q + b] * gains[i][b]).sum()).collect();
        for j in 0..k {
            block[i * k + j] += gains[j].iter().zip(&dg).map(|(g, v)| g * v).sum::<f64>();
        }
    }
    Ok(tilted.log_z)
}

/// The regression that stands for `lg` plus the nonlinear term `f` under the parents' Gaussian
/// (their entries `parents` of the joint `(mean, cov, m)`): statistical linearisation, with
/// `E[f]`, `Cov(parents, f)` and `Var(f)` by quadrature (Gauss-Hermite with 5 points per
/// parent up to 3 parents, degree 9; a level-2 Smolyak grid, degree 5, above). The slope is
/// `B = P^-1 Cov(parents, f)` and what `B` leaves of `Var(f)` joins the noise, so the joint of
/// the parents and the child has the moments the quadrature found. A block with a parent known
/// exactly gets a diagonal of 1e-12 (relative) to keep its factorisation.
fn linearise(
    lg: &LinearGaussian,
    f: &Expr,
    parents: &[usize],
    joint: (&[f64], &[f64], usize),
) -> Result<LinearGaussian> {
    let (mean, cov, m) = joint;
    let k = parents.len();
    if k == 0 {
        let value = f.eval(&[]);
        if !value.is_finite() {
            return Err(invalid(format!("f() = {value} is not finite")));
        }
        return Ok(LinearGaussian { intercept: lg.intercept + value, ..lg.clone() });
    }
    let mu: Vec<f64> = parents.iter().map(|&p| mean[p]).collect();
    let mut block: Vec<f64> = parents.iter().flat_map(|&i| parents.iter().map(move |&j| cov[i * m + j])).collect();
    let scale = (0..k).map(|i| block[i * k + i]).fold(1.0, f64::max);
    for i in 0..k {
        block[i * k + i] += 1e-12 * scale;
    }
    let gauss = Gaussian::new(mu.clone(), &block)?;
    let rule = if k <= 3 { Rule::GaussHermite { n: 5 } } else { Rule::Smolyak { level: 2 } };
    let j = nonlinear_joint(&gauss, &rule, 1, |x, y| y[0] = f.eval(x), &[0.0])?;
    let n = k + 1;
    let c_pf: Vec<f64> = (0..k).map(|i| j.cov[i * n + k]).collect();
    let dims: Vec<usize> = (0..k).collect();
    let (l, _) = cholesky(&block, k, &dims).ok_or_else(|| invalid("the parents' covariance is not positive"))?;
    let slope = solve(&l, k, &c_pf);
    let explained: f64 = slope.iter().zip(&c_pf).map(|(b, c)| b * c).sum();
    let offset: f64 = slope.iter().zip(&mu).map(|(b, x)| b * x).sum();
    Ok(LinearGaussian {
        intercept: lg.intercept + j.mean[k] - offset,
        coefficients: lg.coefficients.iter().zip(&slope).map(|(a, b)| a + b).collect(),
        variance: lg.variance + (j.cov[k * n + k] - explained).max(0.0),
    })
}

/// Bounds `hs` as `reduction` says (the exact filter's cap is checked by [`expand`]).
pub(crate) fn reduce(hs: &mut Vec<Hypothesis>, reduction: Reduction, n: usize) {
    match reduction {
        Reduction::Exact { .. } => {}
        Reduction::Prune(k) => prune(hs, k),
        Reduction::Collapse(k) => collapse(hs, k, n),
    }
}

/// Keeps the `k` of highest rank, renormalised.
pub(crate) fn prune(hs: &mut Vec<Hypothesis>, k: usize) {
    if hs.len() <= k {
        return;
    }
    hs.sort_by(|a, b| b.rank.total_cmp(&a.rank));
    hs.truncate(k);
    renormalise(hs);
}

/// Normalises the log-weights in log space; returns the log of their former total.
pub(crate) fn renormalise(hs: &mut [Hypothesis]) -> f64 {
    let top = hs.iter().map(|h| h.log_weight).fold(f64::NEG_INFINITY, f64::max);
    let log_total = top + hs.iter().map(|h| (h.log_weight - top).exp()).sum::<f64>().ln();
    for h in hs {
        h.log_weight -= log_total;
    }
    log_total
}

/// The weight, mean and covariance of the mixture of `parts` (weight, hypothesis), exactly:
/// moment matching.
pub(crate) fn moment_match(parts: &[(f64, &Hypothesis)], n: usize) -> (f64, Vec<f64>, Vec<f64>) {
    let w: f64 = parts.iter().map(|p| p.0).sum();
    let mean: Vec<f64> = (0..n).map(|i| parts.iter().map(|(wh, h)| wh * h.mean[i]).sum::<f64>() / w).collect();
    let cov = (0..n * n)
        .map(|ij| {
            let (i, j) = (ij / n, ij % n);
            let term = |h: &Hypothesis| h.cov[ij] + (h.mean[i] - mean[i]) * (h.mean[j] - mean[j]);
            parts.iter().map(|(wh, h)| wh * term(h)).sum::<f64>() / w
        })
        .collect();
    (w, mean, cov)
}

/// `(e^(a - top), e^(b - top), top)` with `top` the larger: two log-weights as weights that
/// cannot both underflow.
fn relative(a: f64, b: f64) -> (f64, f64, f64) {
    let top = a.max(b);
    if top == f64::NEG_INFINITY { (0.0, 0.0, top) } else { ((a - top).exp(), (b - top).exp(), top) }
}

/// The moment-matched merge of two hypotheses of one assignment: the Gaussian from their
/// filtered weights, the rank the sum of their ranks (both summed in log space).
fn merged(a: &Hypothesis, b: &Hypothesis, n: usize) -> Hypothesis {
    let (wa, wb, top) = relative(a.log_weight, b.log_weight);
    let (w, mean, cov) = if wa + wb > 0.0 {
        moment_match(&[(wa, a), (wb, b)], n)
    } else {
        // Both weightless: any Gaussian of the two serves, and the rank decides its fate.
        (0.0, a.mean.clone(), a.cov.clone())
    };
    let (ra, rb, rank_top) = relative(a.rank, b.rank);
    let rank = rank_top + (ra + rb).ln();
    Hypothesis { states: a.states.clone(), log_weight: top + w.ln(), rank, root: a.root, mean, cov }
}

/// The Cholesky factor (row-major, lower) of the covariance's block over `dims` and its
/// `ln det`; `None` when the block is not positive definite.
fn cholesky(cov: &[f64], n: usize, dims: &[usize]) -> Option<(Vec<f64>, f64)> {
    let k = dims.len();
    let mut l = vec![0.0; k * k];
    let mut log_det = 0.0;
    for j in 0..k {
        let d = cov[dims[j] * n + dims[j]] - (0..j).map(|p| l[j * k + p] * l[j * k + p]).sum::<f64>();
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        l[j * k + j] = d.sqrt();
        log_det += d.ln();
        for i in j + 1..k {
            let v = cov[dims[i] * n + dims[j]] - (0..j).map(|p| l[i * k + p] * l[j * k + p]).sum::<f64>();
            l[i * k + j] = v / l[j * k + j];
        }
    }
    Some((l, log_det))
}

/// `x` with `L L^T x = rhs`.
fn solve(l: &[f64], k: usize, rhs: &[f64]) -> Vec<f64> {
    let mut y = rhs.to_vec();
    for i in 0..k {
        y[i] = (y[i] - (0..i).map(|p| l[i * k + p] * y[p]).sum::<f64>()) / l[i * k + i];
    }
    for i in (0..k).rev() {
        y[i] = (y[i] - (i + 1..k).map(|p| l[p * k + i] * y[p]).sum::<f64>()) / l[i * k + i];
    }
    y
}

/// `KL(N(mean_h, cov_h) || N(mean_m, l l^T))` over `dims`, with `l` the Cholesky factor of the
/// second's covariance; `None` when the first's block is not positive definite.
fn gaussian_kl(h: &Hypothesis, m: &Hypothesis, (l, log_det_m): (&[f64], f64), n: usize, dims: &[usize]) -> Option<f64> {
    let k = dims.len();
    let (_, log_det_h) = cholesky(&h.cov, n, dims)?;
    let mut trace = 0.0;
    for j in 0..k {
        let column: Vec<f64> = dims.iter().map(|&i| h.cov[i * n + dims[j]]).collect();
        trace += solve(l, k, &column)[j];
    }
    let d: Vec<f64> = dims.iter().map(|&i| m.mean[i] - h.mean[i]).collect();
    let quad: f64 = d.iter().zip(solve(l, k, &d)).map(|(a, b)| a * b).sum();
    Some(0.5 * (trace + quad - k as f64 + log_det_m - log_det_h))
}

/// What merging `a` and `b` costs: `ra KL(a || m) + rb KL(b || m)`, with `m` their merge (the
/// moment match by filtered weight) and `ra`, `rb` their rank weights, an upper bound on the
/// KL divergence the merge adds to the mixture weighted by rank (KL is jointly convex). With
/// ranks equal to the weights it is Runnalls' (2007) bound
/// `((wa + wb) ln det P - wa ln det Pa - wb ln det Pb) / 2`; with smoothed ranks it also counts how far a merge with a hypothesis
/// the later evidence discredits moves one it supports. Over the variables with variance in
/// either (an observed variable has none).
fn merge_cost(a: &Hypothesis, b: &Hypothesis, n: usize) -> f64 {
    let (wa, wb, top) = relative(a.rank, b.rank);
    let (wa, wb) = (wa * top.exp(), wb * top.exp());
    if wa + wb == 0.0 || !(wa + wb).is_finite() {
        // Neither has weight left given the later evidence: merging them loses nothing.
        return 0.0;
    }
    let m = merged(a, b, n);
    let dims: Vec<usize> = (0..n).filter(|&i| a.cov[i * n + i].max(b.cov[i * n + i]) > 1e-12).collect();
    let kl = cholesky(&m.cov, n, &dims).and_then(|(l, log_det)| {
        let to = |h| gaussian_kl(h, &m, (&l, log_det), n, &dims);
        Some(wa * to(a)? + wb * to(b)?)
    });
    match kl {
        Some(kl) => kl.max(0.0),
        // A degenerate block: fall back to the weighted distance between the means.
        None => {
            let d2: f64 = dims.iter().map(|&i| (a.mean[i] - b.mean[i]).powi(2)).sum();
            0.5 * wa * wb / (wa + wb) * d2
        }
    }
}

/// A candidate merge in [`collapse`]'s queue: its cost, the pair, and the pair's versions
/// when it was costed (a merge bumps the survivor's version, so stale entries are skipped).
struct Candidate {
    cost: f64,
    pair: (usize, usize),
    versions: (u32, u32),
}

impl PartialEq for Candidate {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == std::cmp::Ordering::Equal
    }
}
impl Eq for Candidate {}
impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Candidate {
    /// Reversed, so that the standard max-heap pops the cheapest merge (then the lowest pair).
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        other.cost.total_cmp(&self.cost).then_with(|| other.pair.cmp(&self.pair))
    }
}

/// Merges same-assignment pairs, cheapest first, until at most `k` hypotheses remain; then
/// prunes the lowest-ranked if distinct assignments alone are more than `k`. The pair costs
/// sit in a priority queue: each merge costs the survivor against the rest of its group only,
/// so a reduction from `m` hypotheses in groups of `g` costs `O(m g log m)` pair costs rather
/// than a scan of every pair per merge.
fn collapse(hs: &mut Vec<Hypothesis>, k: usize, n: usize) {
    if hs.len() <= k {
        return;
    }
    let mut groups: std::collections::HashMap<&[usize], Vec<usize>> = std::collections::HashMap::new();
    for (i, h) in hs.iter().enumerate() {
        groups.entry(h.states.as_slice()).or_default().push(i);
    }
    let mut group_of = vec![0; hs.len()];
    let members: Vec<Vec<usize>> = groups.into_values().collect();
    for (g, m) in members.iter().enumerate() {
        for &i in m {
            group_of[i] = g;
        }
    }
    let mut heap = std::collections::BinaryHeap::new();
    for m in &members {
        for (a, &i) in m.iter().enumerate() {
            for &j in &m[a + 1..] {
                heap.push(Candidate { cost: merge_cost(&hs[i], &hs[j], n), pair: (i, j), versions: (0, 0) });
            }
        }
    }
    let (mut alive, mut version) = (vec![true; hs.len()], vec![0u32; hs.len()]);
    let mut count = hs.len();
    while count > k {
        let Some(Candidate { pair: (i, j), versions, .. }) = heap.pop() else { break };
        if !(alive[i] && alive[j]) || versions != (version[i], version[j]) {
            continue;
        }
        hs[i] = merged(&hs[i], &hs[j], n);
        alive[j] = false;
        version[i] += 1;
        count -= 1;
        for &o in &members[group_of[i]] {
            if o != i && alive[o] {
                let (a, b) = (i.min(o), i.max(o));
                heap.push(Candidate {
                    cost: merge_cost(&hs[a], &hs[b], n),
                    pair: (a, b),
                    versions: (version[a], version[b]),
                });
            }
        }
    }
    let mut at = 0;
    hs.retain(|_| {
        at += 1;
        alive[at - 1]
    });
    renormalise(hs);
    prune(hs, k);
}

/// Every joint assignment of the slice's discrete variables that agrees with the observed ones.
pub(crate) fn assignments(cards: &[usize], observed: &[Option<usize>]) -> Vec<Vec<usize>> {
    let mut out = vec![Vec::new()];
    for (v, &k) in cards.iter().enumerate() {
        let states: Vec<usize> = match observed[v] {
            Some(s) => vec![s],
            None => (0..k).collect(),
        };
        out = out.into_iter().flat_map(|a| states.iter().map(move |&s| [a.clone(), vec![s]].concat())).collect();
    }
    out
}

/// `P(discrete variable v = s)` under the mixture `hs`, `[v][s]`.
pub(crate) fn discrete_marginals(cards: &[usize], hs: &[Hypothesis]) -> Vec<Vec<f64>> {
    let mut out: Vec<Vec<f64>> = cards.iter().map(|&k| vec![0.0; k]).collect();
    for h in hs {
        let w = h.log_weight.exp();
        for (v, &s) in h.states.iter().enumerate() {
            out[v][s] += w;
        }
    }
    out
}

/// The mixture's mean and variance of each of the `nc` continuous variables.
pub(crate) fn continuous_moments(nc: usize, hs: &[Hypothesis]) -> (Vec<f64>, Vec<f64>) {
    let (mut mean, mut second) = (vec![0.0; nc], vec![0.0; nc]);
    for h in hs {
        let w = h.log_weight.exp();
        for c in 0..nc {
            mean[c] += w * h.mean[c];
            second[c] += w * (h.cov[c * nc + c] + h.mean[c] * h.mean[c]);
        }
    }
    let variance = (0..nc).map(|c| (second[c] - mean[c] * mean[c]).max(0.0)).collect();
    (mean, variance)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A merge keeps the mixture's weight, mean and variances; merging a hypothesis with itself
    /// costs nothing and two different ones cost something.
    #[test]
    fn a_merge_keeps_the_mixture_s_moments() {
        let n = 3;
        let h = |w: f64, mean: Vec<f64>, cov: Vec<f64>| Hypothesis {
            states: vec![0],
            log_weight: w.ln(),
            rank: w.ln(),
            root: 0,
            mean,
            cov,
        };
        let a = h(0.3, vec![1.0, 0.0, 0.0], vec![1.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0]);
        let b = h(0.5, vec![-1.0, 2.0, 0.0], vec![0.5, 0.1, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0, 0.0]);
        let m = merged(&a, &b, n);
        let (wa, wb) = (0.3, 0.5);
        for i in 0..n {
            let mean = (wa * a.mean[i] + wb * b.mean[i]) / (wa + wb);
            assert!((m.mean[i] - mean).abs() < 1e-12);
            let second =
                (wa * (a.cov[i * n + i] + a.mean[i].powi(2)) + wb * (b.cov[i * n + i] + b.mean[i].powi(2))) / (wa + wb);
            assert!((m.cov[i * n + i] - (second - mean * mean)).abs() < 1e-12);
        }
        assert!((m.log_weight.exp() - 0.8).abs() < 1e-12 && (m.rank.exp() - 0.8).abs() < 1e-12);
        assert!(merge_cost(&a, &b, n) > 0.0 && merge_cost(&a, &a, n).abs() < 1e-12);
        // With ranks equal to the weights the cost is Runnalls' bound, over the two variables
        // with variance.
        let dims = [0, 1];
        let ld = |h: &Hypothesis| cholesky(&h.cov, n, &dims).unwrap().1;
        let runnalls = 0.5 * ((wa + wb) * ld(&m) - wa * ld(&a) - wb * ld(&b));
        assert!((merge_cost(&a, &b, n) - runnalls).abs() < 1e-12, "{} vs {runnalls}", merge_cost(&a, &b, n));
    }

    /// Two hypotheses whose weights underflow `exp` merge in log space into a finite
    /// Gaussian of their summed weight (this gave a NaN variance on the two tanks before).
    #[test]
    fn weights_below_exp_s_range_merge_finitely() {
        let h = |mean: f64| Hypothesis {
            states: vec![0],
            log_weight: -1000.0,
            rank: -1000.0,
            root: 0,
            mean: vec![mean],
            cov: vec![1.0],
        };
        let m = merged(&h(0.0), &h(2.0), 1);
        assert!((m.log_weight - (-1000.0 + 2f64.ln())).abs() < 1e-9 && (m.rank - m.log_weight).abs() < 1e-9);
        assert!((m.mean[0] - 1.0).abs() < 1e-12 && (m.cov[0] - 2.0).abs() < 1e-12, "{m:?}");
        assert!(merge_cost(&h(0.0), &h(2.0), 1).is_finite());
    }

    /// `X` starts at N(1, 0.25) and stays (noise 0.01); `Z` is `f(previous X)` plus noise 0.01,
    /// `Y` a sensor of `X` (noise 0.04); one discrete variable that nothing depends on.
    fn squared(f: &str) -> HybridDbn {
        use crate::dbn::hybrid::ContinuousVar;
        use crate::dbn::hybrid::model::GaussianCpd;
        use crate::dbn::{Dbn, SliceVar, TemporalCpt};
        let lg = |intercept: f64, coefficients: Vec<f64>, variance: f64| LinearGaussian {
            intercept,
            coefficients,
            variance,
        };
        let cpd = |previous: Vec<usize>, current: Vec<usize>, lg: LinearGaussian, f: Option<&str>| {
            let names: Vec<String> =
                previous.iter().map(|_| "prev_X".to_string()).chain(current.iter().map(|_| "X".into())).collect();
            GaussianCpd {
                discrete: vec![],
                nonlinear: f.map(|f| vec![Some(Expr::parse(f, &names).unwrap())]).unwrap_or_default(),
                previous,
                current,
                table: vec![lg],
            }
        };
        let var =
            |name: &str, observed, prior, transition| ContinuousVar { name: name.into(), observed, prior, transition };
        HybridDbn {
            discrete: Dbn {
                name: "squared".into(),
                variables: vec![SliceVar { name: "D".into(), states: vec!["a".into(), "b".into()], observed: false }],
                prior: vec![TemporalCpt { previous: vec![], current: vec![], table: vec![1.0, 0.0] }],
                transition: vec![TemporalCpt { previous: vec![0], current: vec![], table: vec![1.0, 0.0, 0.0, 1.0] }],
            },
            continuous: vec![
                var(
                    "X",
                    false,
                    cpd(vec![], vec![], lg(1.0, vec![], 0.25), None),
                    cpd(vec![0], vec![], lg(0.0, vec![1.0], 0.01), None),
                ),
                var(
                    "Z",
                    false,
                    cpd(vec![], vec![], lg(0.0, vec![], 1.0), None),
                    cpd(vec![0], vec![], lg(0.0, vec![0.0], 0.01), Some(f)),
                ),
                var(
                    "Y",
                    true,
                    cpd(vec![], vec![0], lg(0.0, vec![1.0], 0.04), None),
                    cpd(vec![], vec![0], lg(0.0, vec![1.0], 0.04), None),
                ),
            ],
            softmax: Vec::new(),
        }
    }

    /// A nonlinear term's prediction has the exact moments of a polynomial under the
    /// quadrature's degree: Z = X^2 + e with X ~ N(1, 0.25) has mean 1.25 and variance
    /// 2 (0.25)^2 + 4 (0.25) + 0.01 = 1.135. A linear term written as an expression gives the
    /// linear regression's answers to 1e-9, with evidence.
    #[test]
    fn nonlinear_terms_are_linearised_by_quadrature() {
        let net = squared("prev_X^2");
        net.validate().unwrap();
        let none = HybridSlice { discrete: vec![None], continuous: vec![None; 3] };
        let (h, _) = expand(&net, &[], 0, &none, Expansion::default()).unwrap();
        let (h, _) = expand(&net, &h, 1, &none, Expansion::default()).unwrap();
        let (mean, var) = continuous_moments(3, &h);
        // (to 1e-9: the factorisation's 1e-12 diagonal)
        assert!((mean[1] - 1.25).abs() < 1e-9 && (var[1] - 1.135).abs() < 1e-9, "{mean:?} {var:?}");
        let linear = {
            let mut n = squared("0");
            n.continuous[1].transition.nonlinear.clear();
            n.continuous[1].transition.table[0] =
                LinearGaussian { intercept: 1.0, coefficients: vec![2.0], variance: 0.01 };
            n
        };
        let as_expression = squared("2 * prev_X + 1");
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for t in 0..4 {
            let seen = HybridSlice { discrete: vec![None], continuous: vec![None, None, Some(0.9 + 0.1 * t as f64)] };
            let (na, la) = expand(&linear, &a, t, &seen, Expansion::default()).unwrap();
            let (nb, lb) = expand(&as_expression, &b, t, &seen, Expansion::default()).unwrap();
            assert!((la - lb).abs() < 1e-9);
            let (ma, va) = continuous_moments(3, &na);
            let (mb, vb) = continuous_moments(3, &nb);
            for c in 0..3 {
                assert!((ma[c] - mb[c]).abs() < 1e-9 && (va[c] - vb[c]).abs() < 1e-9, "t {t} c {c}");
            }
            (a, b) = (na, nb);
        }
        // Sampling evaluates the term; the unrolled CLG network refuses it.
        let noiseless = {
            let mut n = squared("prev_X^2");
            n.continuous[1].transition.table[0].variance = 0.0;
            n
        };
        let run = noiseless.sample(3, 4).unwrap();
        for w in run.windows(2) {
            assert!((w[1].1[1] - w[0].1[0].powi(2)).abs() < 1e-12);
        }
        let err = net.unroll(2).unwrap_err().to_string();
        assert!(err.contains("Z has a nonlinear term"), "{err}");
        // A term that is not finite under the quadrature is an error naming the variable.
        let (h, _) = expand(&squared("1 / (prev_X - prev_X)"), &[], 0, &none, Expansion::default()).unwrap();
        let err =
            expand(&squared("1 / (prev_X - prev_X)"), &h, 1, &none, Expansion::default()).unwrap_err().to_string();
        assert!(err.contains("Z's nonlinear term") && err.contains("not finite"), "{err}");
    }
}

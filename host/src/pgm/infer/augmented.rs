//! Augmented CLG networks (Lerner, Segal & Koller, "Exact inference in networks with discrete
//! children of continuous parents", UAI 2001): a CLG network plus discrete nodes whose CPD is
//! a softmax (multinomial logistic) of continuous parents, its weights chosen by discrete
//! parents. No exact algorithm is known for them; the paper's is exact in the CLG sense up to
//! numerical integration: each product of a Gaussian and a softmax is replaced by the
//! Gaussian with the same first two moments, computed by quadrature.
//!
//! Two inference paths share the tilting code here. [`crate::pgm::AugmentedJunctionTree`] does it
//! inside the strong junction tree, as the paper does: the softmax factors are multiplied in at
//! the root clique that holds their continuous parents. [`infer`] does it on the anytime
//! enumeration of [`Enumerator`]: each hypothesis (a joint state of the ordinary discrete
//! variables) makes the continuous variables one Gaussian given the continuous evidence; each
//! observed softmax node then tilts that Gaussian over its hidden continuous parents
//! (quadrature gives `Z = E[softmax]`, which multiplies the hypothesis's weight, and the tilted
//! mean and covariance), and the rest of the joint follows through its linear-Gaussian
//! dependence on those parents, which keeps the joint's first two moments exact. So with every
//! hypothesis enumerated and one observed softmax node the discrete posteriors and the first and
//! second moments are exact up to the quadrature error (tested against brute-force
//! integration), and equal to the tree's; with several, they are tilted one after another
//! (assumed-density filtering, as the paper's message passing also approximates). An
//! unobserved softmax node's posterior is `E[softmax]` under each hypothesis's final Gaussian.
//! The enumeration's cost is the number of hypotheses, so it suits networks of few discrete
//! variables, or a truncated enumeration (`stop`); the tree's is its root clique's.
//!
//! Nonlinear continuous nodes (`x = f(parents) + noise`, `f` an [`Expr`] or a closure) are
//! made CLG nodes before either path runs, by [`linearize`]: the prior of a node's parents goes
//! through `f` by quadrature (not linearisation at the mean) to give the Gaussian of the
//! family's joint, and the node becomes the linear regression with those moments; then
//! everything is conditioned on the evidence at once, as an unscented or cubature filter does.
//! Nonlinear nodes may be parents of any continuous node, linear or nonlinear, and of softmax
//! nodes.
//!
//! On a GPU engine, each softmax node's tilts over all hypotheses at once are one batch of the
//! `moments` kernel (hypotheses x quadrature points, f32); on the CPU they are f64
//! [`tilt_log_with`] calls, hypotheses in parallel.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use rayon::prelude::*;

use crate::ops::{MomentsComponent, SoftmaxBatch};
use crate::pgm::infer::enumerate::{Conditioned, Enumerator, Stop};
use crate::pgm::infer::linearize::linearize;
use crate::pgm::model::augmented::{AugmentedClg, SoftmaxNode};
use crate::pgm::model::evidence::ClgEvidence;
use crate::pgm::model::factor::row_of;
use crate::quadrature::{Gaussian, Rule, softmax_log_prob, tilt_log_with};
use crate::runtime::{Engine, Result, invalid};

/// The posterior of one evidence case.
#[derive(Clone, Debug, PartialEq)]
pub struct AugmentedPosterior {
    /// `ln P(evidence)` over the hypotheses enumerated (all of them unless stopped early).
    pub log_prob_evidence: f64,
    /// The ordinary discrete variables' marginals.
    pub marginals: Vec<Vec<f64>>,
    /// Each softmax node's marginal (one-hot when observed).
    pub softmax_marginals: Vec<Vec<f64>>,
    /// Mean and variance of every continuous variable: the CLG network's, then the nonlinear
    /// nodes'.
    pub mean: Vec<f64>,
    pub variance: Vec<f64>,
    pub hypotheses: usize,
    /// Every hypothesis of nonzero prior was enumerated.
    pub exhausted: bool,
}

/// A softmax node's CPD with its observed continuous parents folded into the bias, over its
/// hidden parents only.
pub(crate) struct Reduced {
    pub hidden: Vec<usize>,
    /// Per discrete parent state: weights over `hidden` (states x hidden) and the bias.
    pub rows: Vec<(Vec<f64>, Vec<f64>)>,
}

impl Reduced {
    /// The same CPD with its hidden parents renumbered by `index` (a variable's place in the
    /// Gaussians it will tilt).
    pub(crate) fn localized(&self, index: impl Fn(usize) -> usize) -> Reduced {
        Reduced { hidden: self.hidden.iter().map(|&h| index(h)).collect(), rows: self.rows.clone() }
    }
}

pub(crate) fn reduce(node: &SoftmaxNode, observed: &[Option<f64>]) -> Reduced {
    let k = node.states.len();
    let p = node.continuous_parents.len();
    let at: Vec<usize> = (0..p).filter(|&j| observed[node.continuous_parents[j]].is_none()).collect();
    let hidden: Vec<usize> = at.iter().map(|&j| node.continuous_parents[j]).collect();
    let rows = node
        .table
        .iter()
        .map(|s| {
            let w: Vec<f64> = (0..k).flat_map(|c| at.iter().map(move |&j| s.weights[c * p + j])).collect();
            let b = (0..k)
                .map(|c| {
                    s.bias[c]
                        + (0..p)
                            .filter_map(|j| observed[node.continuous_parents[j]].map(|x| s.weights[c * p + j] * x))
                            .sum::<f64>()
                })
                .collect();
            (w, b)
        })
        .collect();
    Reduced { hidden, rows }
}

/// One Gaussian component being tilted: the discrete states it is conditioned on (indexed by
/// discrete variable; only those of the softmax nodes' discrete parents are read), its
/// log-weight and its Gaussian.
pub(crate) struct Track {
    pub states: Vec<usize>,
    pub log_weight: f64,
    pub gauss: Conditioned,
}

/// The Gaussian of `gauss` over `vars` (mean and covariance), for a tilt.
fn marginal(gauss: &Conditioned, vars: &[usize]) -> (Vec<f64>, Vec<f64>) {
    let nc = gauss.mean.len();
    let mean = vars.iter().map(|&v| gauss.mean[v]).collect();
    let cov = vars.iter().flat_map(|&a| vars.iter().map(move |&b| gauss.cov[a * nc + b])).collect();
    (mean, cov)
}

/// Replaces the marginal over `vars` of `gauss` by (`mean`, `cov`) and carries the change to
/// every other variable through its linear regression on `vars`.
pub(crate) fn update(gauss: &mut Conditioned, vars: &[usize], mean: &[f64], cov: &[f64]) -> Result<()> {
    let nc = gauss.mean.len();
    let p = vars.len();
    let (m0, s0) = marginal(gauss, vars);
    let s = Mat::<f64>::from_fn(p, p, |i, j| s0[i * p + j]);
    let llt = s.llt(Side::Lower).map_err(|e| invalid(format!("softmax parents' covariance is singular ({e:?})")))?;
    let c = Mat::<f64>::from_fn(nc, p, |r, j| gauss.cov[r * nc + vars[j]]);
    // G = C S^-1 (nc x p): solve S G^T = C^T.
    let gt = llt.solve(c.transpose());
    let shift: Vec<f64> = (0..p).map(|j| mean[j] - m0[j]).collect();
    for r in 0..nc {
        gauss.mean[r] += (0..p).map(|j| gt[(j, r)] * shift[j]).sum::<f64>();
    }
    let delta: Vec<f64> = (0..p * p).map(|i| cov[i] - s0[i]).collect();
    let mut next = gauss.cov.clone();
    for r in 0..nc {
        for q in 0..nc {
            let mut add = 0.0;
            for a in 0..p {
                let ga = gt[(a, r)];
                if ga == 0.0 {
                    continue;
                }
                for b in 0..p {
                    add += ga * delta[a * p + b] * gt[(b, q)];
                }
            }
            next[r * nc + q] += add;
        }
    }
    gauss.cov = next;
    Ok(())
}

/// `(log Z, tilted mean, tilted covariance)` over a softmax node's hidden parents.
type TiltedParents = (f64, Vec<f64>, Vec<f64>);

/// `(log Z, tilted mean, tilted cov)` of every track's Gaussian over `reduced.hidden` (indices
/// into the tracks' Gaussians) times the softmax probability of `class`, on `engine`.
fn tilts(
    engine: &Engine,
    reduced: &Reduced,
    node: &SoftmaxNode,
    tracks: &[&Track],
    class: usize,
    rule: &Rule,
    cards: &[usize],
) -> Result<Vec<TiltedParents>> {
    let row = |t: &Track| row_of(&node.discrete_parents, cards, &t.states);
    let d = reduced.hidden.len();
    if d == 0 {
        // Every parent observed: the factor is a constant per hypothesis.
        return Ok(tracks
            .iter()
            .map(|t| {
                let (_, b) = &reduced.rows[row(t)];
                (softmax_log_prob(&[], b, class, &[]), Vec::new(), Vec::new())
            })
            .collect());
    }
    let gaussians: Vec<Gaussian> = tracks
        .iter()
        .map(|t| {
            let (m, c) = marginal(&t.gauss, &reduced.hidden);
            Gaussian::new(m, &c)
        })
        .collect::<Result<_>>()?;
    if engine.device().is_none() {
        let (points, weights) = rule.points_and_weights(d)?;
        return engine.on_cpu(|| {
            tracks
                .par_iter()
                .zip(&gaussians)
                .map(|(t, g)| {
                    let (w, b) = &reduced.rows[row(t)];
                    let tilted = tilt_log_with(g, &points, &weights, |x| softmax_log_prob(w, b, class, x))?;
                    Ok((tilted.log_z, tilted.mean, tilted.cov))
                })
                .collect()
        });
    }
    let classes = node.states.len();
    let means: Vec<f32> = gaussians.iter().flat_map(|g| g.mean().iter().map(|&v| v as f32)).collect();
    let chols: Vec<f32> = gaussians
        .iter()
        .flat_map(|g| {
            let l = g.chol();
            (0..d).flat_map(move |i| (0..=i).map(move |j| l[i * d + j] as f32))
        })
        .collect();
    let families: Vec<f32> = reduced.rows.iter().flat_map(|(w, b)| w.iter().chain(b).map(|&v| v as f32)).collect();
    let components: Vec<MomentsComponent> =
        tracks.iter().map(|t| MomentsComponent { family: row(t) as u32, observed: class as u32 }).collect();
    let batch =
        SoftmaxBatch { dim: d, classes, means: &means, chols: &chols, components: &components, families: &families };
    let out = engine.softmax_moments(&batch, rule)?;
    (0..tracks.len())
        .map(|c| {
            if let Some(f) = out.failure(c) {
                return Err(invalid(format!("softmax node {}: quadrature failed on the GPU ({f:?})", node.name)));
            }
            let mean = out.mean(c).iter().map(|&v| f64::from(v)).collect();
            let cov = out.cov(c).iter().map(|&v| f64::from(v)).collect();
            Ok((f64::from(out.log_z[c]), mean, cov))
        })
        .collect()
}

/// The observed softmax nodes of a case, in the network's order: index, observed class and
/// the CPD reduced to the hidden parents.
pub(crate) fn observed_softmax(
    net: &AugmentedClg,
    classes: &[Option<usize>],
    observed: &[Option<f64>],
) -> Vec<(usize, usize, Reduced)> {
    net.softmax.iter().enumerate().filter_map(|(i, node)| classes[i].map(|c| (i, c, reduce(node, observed)))).collect()
}

/// Multiplies each live track (log weight above -inf) by the softmax factors of `seen`, one
/// after another: the log-weight gains `log Z`, the Gaussian is replaced by the tilted one
/// over the hidden parents and the rest follows by regression. `index` maps a continuous
/// variable to its place in the tracks' Gaussians.
pub(crate) fn tilt_tracks(
    engine: &Engine,
    net: &AugmentedClg,
    tracks: &mut [Track],
    seen: &[(usize, usize, Reduced)],
    index: impl Fn(usize) -> usize,
    rule: &Rule,
) -> Result<()> {
    let cards = net.clg.discrete.cardinalities();
    for (i, class, reduced) in seen {
        let local = reduced.localized(&index);
        let live: Vec<usize> = (0..tracks.len()).filter(|&t| tracks[t].log_weight > f64::NEG_INFINITY).collect();
        let refs: Vec<&Track> = live.iter().map(|&t| &tracks[t]).collect();
        let tilted = tilts(engine, &local, &net.softmax[*i], &refs, *class, rule, &cards)?;
        for (&t, (log_z, mean, cov)) in live.iter().zip(tilted) {
            let track = &mut tracks[t];
            track.log_weight += log_z;
            if !local.hidden.is_empty() {
                update(&mut track.gauss, &local.hidden, &mean, &cov)?;
            }
        }
    }
    Ok(())
}

/// The marginal of unobserved softmax node `i`, whose CPD `local` is reduced to the hidden
/// parents and renumbered for the tracks: `E[softmax]` under each track's Gaussian, averaged
/// with the tracks' posterior `weights` (summing to 1).
pub(crate) fn softmax_marginal(
    engine: &Engine,
    net: &AugmentedClg,
    i: usize,
    local: &Reduced,
    tracks: &[Track],
    weights: &[f64],
    rule: &Rule,
) -> Result<Vec<f64>> {
    let node = &net.softmax[i];
    let cards = net.clg.discrete.cardinalities();
    let live: Vec<usize> = (0..tracks.len()).filter(|&t| weights[t] > 0.0).collect();
    let refs: Vec<&Track> = live.iter().map(|&t| &tracks[t]).collect();
    let mut m = Vec::with_capacity(node.states.len());
    for s in 0..node.states.len() {
        let z = tilts(engine, local, node, &refs, s, rule, &cards)?;
        m.push(z.iter().zip(&live).map(|((log_z, _, _), &t)| weights[t] * log_z.exp()).sum::<f64>());
    }
    let sum: f64 = m.iter().sum();
    m.iter_mut().for_each(|p| *p /= sum);
    Ok(m)
}

/// Evidence sorted for an augmented network: the CLG part's, each softmax node's observed
/// state and each nonlinear node's observed value.
pub(crate) struct Split {
    pub ordinary: ClgEvidence,
    pub softmax: Vec<Option<usize>>,
    pub nonlinear: Vec<Option<f64>>,
}

/// Sorts `evidence`: entries on softmax nodes (by state name) and on nonlinear nodes (given
/// among the continuous values, or as a number among the discrete entries, as the command line
/// does) come out of the CLG part. Errors on a state a softmax node does not have, a value that
/// is not a finite number and soft evidence on a softmax node.
pub(crate) fn split_evidence(net: &AugmentedClg, evidence: &ClgEvidence) -> Result<Split> {
    let mut ordinary = evidence.clone();
    let mut softmax: Vec<Option<usize>> = vec![None; net.softmax.len()];
    let mut nonlinear: Vec<Option<f64>> = vec![None; net.nonlinear.len()];
    let mut fault = None;
    ordinary.discrete.retain(|(name, state)| {
        if let Some(i) = net.nonlinear_index(name) {
            match state.parse::<f64>().ok().filter(|x| x.is_finite()) {
                Some(x) => nonlinear[i] = Some(x),
                None => {
                    fault = Some(format!("evidence {name}={state}: {name} is continuous and {state:?} is not a number"))
                }
            }
            return false;
        }
        let Some(i) = net.softmax_index(name) else { return true };
        softmax[i] = net.softmax[i].states.iter().position(|s| s == state);
        if softmax[i].is_none() {
            let node = &net.softmax[i];
            fault = Some(format!("evidence on {}: no such state (states: {})", node.name, node.states.join(", ")));
        }
        false
    });
    ordinary.continuous.retain(|(name, x)| match net.nonlinear_index(name) {
        Some(i) => {
            nonlinear[i] = Some(*x);
            false
        }
        None => true,
    });
    if let Some(f) = fault {
        return Err(invalid(f));
    }
    if let Some((name, _)) = ordinary.soft.iter().find(|(n, _)| net.softmax_index(n).is_some()) {
        return Err(invalid(format!("soft evidence on softmax node {name} is not supported")));
    }
    Ok(Split { ordinary, softmax, nonlinear })
}

/// `ordinary` with the nonlinear nodes' observed values added to its continuous evidence, for
/// inference on the [`linearize`]d network, where they are continuous nodes like the others.
pub(crate) fn with_nonlinear_evidence(net: &AugmentedClg, split: &Split) -> ClgEvidence {
    let mut ordinary = split.ordinary.clone();
    for (node, value) in net.nonlinear.iter().zip(&split.nonlinear) {
        if let Some(x) = value {
            ordinary.continuous.push((node.name.clone(), *x));
        }
    }
    ordinary
}

/// Inference in `net` given `evidence` (whose discrete entries may name softmax nodes) with the
/// quadrature `rule`, enumerating hypotheses until `stop` (`Stop::default()`: all of them) on
/// the [`linearize`]d network. Errors on bad evidence, impossible evidence and a singular
/// covariance of a softmax node's parents. [`crate::pgm::AugmentedJunctionTree`] does the same on
/// the strong junction tree.
pub fn infer(
    engine: &Engine,
    net: &AugmentedClg,
    evidence: &ClgEvidence,
    rule: &Rule,
    stop: Stop,
) -> Result<AugmentedPosterior> {
    let linear = linearize(net, rule)?;
    let split = split_evidence(net, evidence)?;
    let ordinary = with_nonlinear_evidence(net, &split);
    let mut e = Enumerator::new(&linear, &ordinary)?;
    e.run(stop)?;
    let enumerated = e.posterior()?;
    let observed = e.observed().to_vec();
    let cards = net.clg.discrete.cardinalities();
    let conditioned: Vec<Conditioned> =
        e.hypotheses().iter().map(|h| e.conditioned(&h.states)).collect::<Result<_>>()?;
    // Densities relative to the largest before the priors are added (see `Enumerator::posterior`).
    let shift = conditioned.iter().map(|g| g.log_likelihood).fold(f64::NEG_INFINITY, f64::max);
    if shift == f64::NEG_INFINITY {
        return Err(invalid("the evidence is impossible: every hypothesis gives it probability 0"));
    }
    let mut tracks: Vec<Track> = e
        .hypotheses()
        .iter()
        .zip(conditioned)
        .map(|(h, gauss)| Track {
            states: h.states.clone(),
            log_weight: h.log_prior + (gauss.log_likelihood - shift),
            gauss,
        })
        .collect();
    let seen = observed_softmax(net, &split.softmax, &observed);
    tilt_tracks(engine, net, &mut tracks, &seen, |x| x, rule)?;
    let top = tracks.iter().map(|t| t.log_weight).fold(f64::NEG_INFINITY, f64::max);
    if top == f64::NEG_INFINITY {
        return Err(invalid("the evidence is impossible: every hypothesis gives it probability 0"));
    }
    let mut weights: Vec<f64> = tracks.iter().map(|t| (t.log_weight - top).exp()).collect();
    let total: f64 = weights.iter().sum();
    weights.iter_mut().for_each(|w| *w /= total);
    let nc = net.continuous_len();
    let mut marginals: Vec<Vec<f64>> = cards.iter().map(|&k| vec![0.0; k]).collect();
    let (mut mean, mut second) = (vec![0.0; nc], vec![0.0; nc]);
    for (t, &w) in tracks.iter().zip(&weights) {
        for (v, &s) in t.states.iter().enumerate() {
            marginals[v][s] += w;
        }
        for x in 0..nc {
            let (m, v) = (t.gauss.mean[x], t.gauss.cov[x * nc + x].max(0.0));
            mean[x] += w * m;
            second[x] += w * (v + m * m);
        }
    }
    let variance = (0..nc).map(|x| (second[x] - mean[x] * mean[x]).max(0.0)).collect();
    let softmax_marginals = (0..net.softmax.len())
        .map(|i| match split.softmax[i] {
            Some(s) => Ok((0..net.softmax[i].states.len()).map(|k| if k == s { 1.0 } else { 0.0 }).collect()),
            None => softmax_marginal(engine, net, i, &reduce(&net.softmax[i], &observed), &tracks, &weights, rule),
        })
        .collect::<Result<_>>()?;
    Ok(AugmentedPosterior {
        log_prob_evidence: e.log_discrete_evidence() + shift + top + total.ln(),
        marginals,
        softmax_marginals,
        mean,
        variance,
        hypotheses: enumerated.hypotheses,
        exhausted: enumerated.exhausted,
    })
}

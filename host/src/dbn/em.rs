//! Learning every CPT of a 2TBN (prior and transition) from partially observed sequences by
//! expectation-maximisation, the structure being given.
//!
//! The E-step is exact forward-backward ([`super::exact::expected_counts`]): the posterior
//! family marginal of every CPT at every slice, summed, is the expected count table. The M-step
//! normalises each row of `counts + pseudo_count`, the MAP estimate under a Dirichlet prior
//! with exponents `pseudo_count`: a row never seen stays a distribution and no entry becomes 0,
//! which a later E-step would otherwise be unable to leave.
//!
//! Because of that prior, the quantity batch EM provably never decreases is the penalised
//! log-likelihood `log P(data) + pseudo_count * sum log theta` ([`EmResult::objective`]); with
//! a small pseudo-count the log-likelihood itself follows it closely.
//!
//! Online EM is stepwise EM slice by slice ([`super::online::OnlineEm`]): the filter's
//! fixed-lag smoothed family tables of each slice move the running statistics by a step
//! `eta_k = (k + 2)^-decay` and the parameters are re-estimated after every slice, so a pass
//! over the data makes as many updates as it has slices.

use bel_kernels::philox;

use super::boyen_koller::{self, BkFilter, Clusters};
use super::exact::expected_counts;
use super::model::{Dbn, TemporalCpt};
use super::online::OnlineEm;
use crate::runtime::{Result, invalid, limits};

/// Options of [`batch_em`] and [`online_em`].
#[derive(Clone, Debug, PartialEq)]
pub struct EmOptions {
    /// Most iterations (batch) or passes over the data (online).
    pub iterations: usize,
    /// Batch EM stops when an iteration raises the objective by less than this, relative to
    /// the number of observed values (a per-value gain).
    pub tolerance: f64,
    /// Dirichlet pseudo-count added to every expected count.
    pub pseudo_count: f64,
    /// Online EM's step exponent: `eta_k = (k + 2)^-decay`, in (0.5, 1] for convergence.
    pub decay: f64,
    /// Online EM: the slices after a slice that its statistics are smoothed over before it is
    /// counted (0: filtered statistics, biased where variables are hidden).
    pub lag: usize,
    /// Online EM: transition slices counted before the transition's tables are first
    /// re-estimated (the first statistics are one slice's, too noisy to act on).
    pub burn_in: usize,
    /// Batch EM's E-step: [`Clusters::Whole`] is exact forward-backward; any other split is
    /// Boyen-Koller smoothing on those clusters ([`boyen_koller::expected_counts`]), for
    /// networks whose exact belief state is too large, and then the log-likelihoods recorded
    /// are Boyen-Koller's approximation and the objective need not rise every iteration.
    pub clusters: Clusters,
}

impl Default for EmOptions {
    fn default() -> Self {
        EmOptions {
            iterations: 100,
            tolerance: 1e-7,
            pseudo_count: 1e-3,
            decay: 0.6,
            lag: 4,
            burn_in: 20,
            clusters: Clusters::Whole,
        }
    }
}

/// What EM learned and how it got there.
#[derive(Clone, Debug, PartialEq)]
pub struct EmResult {
    pub dbn: Dbn,
    /// `log P(data)` under the parameters at the start of each iteration (batch) or at the
    /// end of each pass (online), then under the final parameters: one more entry than
    /// iterations run.
    pub log_likelihood: Vec<f64>,
    /// The penalised log-likelihood batch EM increases, at the same points.
    pub objective: Vec<f64>,
}

/// The network's structure with every row of every CPT drawn from Dirichlet(1, .., 1) by
/// Philox keyed by `seed` (stream 3 for the prior, 4 for the transition, counter = variable):
/// EM's usual random start, the same on every machine.
pub fn random_cpts(dbn: &Dbn, seed: u64) -> Result<Dbn> {
    dbn.validate()?;
    let cards = dbn.cardinalities();
    let key = philox::key(seed);
    let mut out = dbn.clone();
    for (stream, cpts) in [(3u32, &mut out.prior), (4u32, &mut out.transition)] {
        for (v, cpt) in cpts.iter_mut().enumerate() {
            let k = cards[v];
            for (row, p) in cpt.table.chunks_exact_mut(k).enumerate() {
                for (j, x) in p.iter_mut().enumerate() {
                    let bits = philox::draw(key, stream, philox::counter_words(v as u64), (row * k + j) as u32)[0];
                    *x = -((f64::from(bits) + 0.5) / 4294967296.0).ln();
                }
                let total: f64 = p.iter().sum();
                p.iter_mut().for_each(|x| *x /= total);
            }
        }
    }
    Ok(out)
}

fn check(dbn: &Dbn, data: &[Vec<Vec<Option<usize>>>], opts: &EmOptions) -> Result<usize> {
    dbn.validate()?;
    if data.is_empty() || data.iter().any(|s| s.is_empty()) {
        return Err(invalid("EM needs at least one sequence, and no empty ones"));
    }
    if !(opts.pseudo_count > 0.0 && opts.pseudo_count.is_finite()) {
        return Err(invalid(format!("pseudo-count {} must be positive", opts.pseudo_count)));
    }
    if !(opts.decay > 0.5 && opts.decay <= 1.0) {
        return Err(invalid(format!("online EM's decay {} must lie in (0.5, 1]", opts.decay)));
    }
    let mut observed = 0;
    for (i, s) in data.iter().enumerate() {
        dbn.check_observations(s).map_err(|e| invalid(format!("sequence {i}: {}", e.detail())))?;
        observed += s.iter().flatten().filter(|x| x.is_some()).count();
    }
    if observed == 0 {
        // EM would return its random starting tables as if it had learned them.
        return Err(invalid("every value of the data is missing: EM has nothing to learn from"));
    }
    limits::ITERATIONS.check_usize(opts.iterations, "EM")?;
    Ok(observed)
}

/// `counts + pseudo` normalised row by row into `cpts`.
pub(super) fn m_step(cpts: &mut [TemporalCpt], counts: &[Vec<f64>], cards: &[usize], pseudo: f64) {
    for ((cpt, c), &k) in cpts.iter_mut().zip(counts).zip(cards) {
        for (p, c) in cpt.table.chunks_exact_mut(k).zip(c.chunks_exact(k)) {
            let total: f64 = c.iter().sum::<f64>() + pseudo * k as f64;
            p.iter_mut().zip(c).for_each(|(p, c)| *p = (c + pseudo) / total);
        }
    }
}

fn log_prior(dbn: &Dbn, pseudo: f64) -> f64 {
    pseudo * dbn.prior.iter().chain(&dbn.transition).flat_map(|c| &c.table).map(|p| p.ln()).sum::<f64>()
}

/// Count tables laid out as a network's CPTs, one per variable.
type Tables = Vec<Vec<f64>>;

/// Summed expected counts (prior, transition) and log-likelihood of every sequence, exact or
/// by Boyen-Koller on `clusters`.
fn e_step(dbn: &Dbn, data: &[Vec<Vec<Option<usize>>>], clusters: &Clusters) -> Result<(Tables, Tables, f64)> {
    let mut total: Option<(Tables, Tables, f64)> = None;
    for (i, s) in data.iter().enumerate() {
        let c = match clusters {
            Clusters::Whole => expected_counts(dbn, s),
            split => boyen_koller::expected_counts(dbn, s, split),
        }
        .map_err(|e| invalid(format!("sequence {i}: {e}")))?;
        match &mut total {
            None => total = Some((c.prior, c.transition, c.log_likelihood)),
            Some((p, t, ll)) => {
                add(p, &c.prior, 1.0);
                add(t, &c.transition, 1.0);
                *ll += c.log_likelihood;
            }
        }
    }
    total.ok_or_else(|| invalid("no sequences"))
}

/// `acc = acc + scale * x`, table by table.
fn add(acc: &mut [Vec<f64>], x: &[Vec<f64>], scale: f64) {
    for (a, x) in acc.iter_mut().zip(x) {
        a.iter_mut().zip(x).for_each(|(a, x)| *a += scale * x);
    }
}

/// `log P(data)` summed over the sequences. Errors on data the network makes impossible.
pub fn log_likelihood(dbn: &Dbn, data: &[Vec<Vec<Option<usize>>>]) -> Result<f64> {
    data.iter().map(|s| super::exact::filter(dbn, s).map(|f| f.log_likelihood)).sum()
}

/// [`log_likelihood`], or Boyen-Koller's approximation of it on `clusters`.
fn log_likelihood_on(dbn: &Dbn, data: &[Vec<Vec<Option<usize>>>], clusters: &Clusters) -> Result<f64> {
    if *clusters == Clusters::Whole {
        return log_likelihood(dbn, data);
    }
    let mut total = 0.0;
    for s in data {
        let mut f = BkFilter::new(dbn, clusters)?;
        for obs in s {
            f.step(obs)?;
        }
        total += f.log_likelihood();
    }
    Ok(total)
}

/// Batch EM from `init` (its CPTs are the starting point; [`random_cpts`] gives a random one)
/// until an iteration gains less than `tolerance` per observed value or `iterations` run out.
/// Errors on bad data (naming the sequence) and on a network too large for exact inference.
pub fn batch_em(init: &Dbn, data: &[Vec<Vec<Option<usize>>>], opts: &EmOptions) -> Result<EmResult> {
    batch_em_with(init, data, opts, |_| {})
}

/// [`batch_em`], calling `each` with the log-likelihood after every iteration (for a
/// progress bar).
pub fn batch_em_with(
    init: &Dbn,
    data: &[Vec<Vec<Option<usize>>>],
    opts: &EmOptions,
    mut each: impl FnMut(f64),
) -> Result<EmResult> {
    let observed = check(init, data, opts)? as f64;
    let cards = init.cardinalities();
    let mut dbn = init.clone();
    let mut lls = Vec::new();
    let mut objective = Vec::new();
    for _ in 0..opts.iterations {
        let (prior, transition, ll) = e_step(&dbn, data, &opts.clusters)?;
        let obj = ll + log_prior(&dbn, opts.pseudo_count);
        let converged = objective.last().is_some_and(|&last: &f64| obj - last < opts.tolerance * observed);
        lls.push(ll);
        objective.push(obj);
        each(ll);
        if converged {
            return Ok(EmResult { dbn, log_likelihood: lls, objective });
        }
        m_step(&mut dbn.prior, &prior, &cards, opts.pseudo_count);
        m_step(&mut dbn.transition, &transition, &cards, opts.pseudo_count);
    }
    let ll = log_likelihood_on(&dbn, data, &opts.clusters)?;
    lls.push(ll);
    objective.push(ll + log_prior(&dbn, opts.pseudo_count));
    Ok(EmResult { dbn, log_likelihood: lls, objective })
}

/// Stepwise online EM slice by slice ([`OnlineEm`]): `iterations` passes over the sequences in
/// order, the parameters re-estimated after every slice. The log-likelihood is recorded at the
/// start and after each pass.
pub fn online_em(init: &Dbn, data: &[Vec<Vec<Option<usize>>>], opts: &EmOptions) -> Result<EmResult> {
    online_em_with(init, data, opts, |_| {})
}

/// [`online_em`], calling `each` with the log-likelihood after every pass.
pub fn online_em_with(
    init: &Dbn,
    data: &[Vec<Vec<Option<usize>>>],
    opts: &EmOptions,
    mut each: impl FnMut(f64),
) -> Result<EmResult> {
    check(init, data, opts)?;
    let mut learner = OnlineEm::new(init, opts)?;
    let mut lls = vec![log_likelihood(init, data)?];
    let mut objective = vec![lls[0] + log_prior(init, opts.pseudo_count)];
    for _ in 0..opts.iterations {
        for (i, s) in data.iter().enumerate() {
            let with_sequence = |e: crate::runtime::BelError| invalid(format!("sequence {i}: {}", e.detail()));
            for observation in s {
                learner.step(observation).map_err(with_sequence)?;
            }
            learner.end_sequence().map_err(with_sequence)?;
        }
        let ll = log_likelihood(learner.dbn(), data)?;
        lls.push(ll);
        objective.push(ll + log_prior(learner.dbn(), opts.pseudo_count));
        each(ll);
    }
    Ok(EmResult { dbn: learner.dbn().clone(), log_likelihood: lls, objective })
}

/// The mean absolute difference between the CPT entries of two networks of one structure.
pub fn mean_cpt_error(a: &Dbn, b: &Dbn) -> Result<f64> {
    let ta = a.prior.iter().chain(&a.transition).map(|c| c.table.len());
    let tb = b.prior.iter().chain(&b.transition).map(|c| c.table.len());
    if !ta.eq(tb) {
        return Err(invalid("the two networks do not have the same CPT shapes"));
    }
    let (sum, n) = a
        .prior
        .iter()
        .chain(&a.transition)
        .zip(b.prior.iter().chain(&b.transition))
        .flat_map(|(x, y)| x.table.iter().zip(&y.table))
        .fold((0.0, 0usize), |(s, n), (p, q)| (s + (p - q).abs(), n + 1));
    Ok(sum / n.max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::builders::from_structure;
    use crate::dbn::exact::tests::tiny;

    /// `count` sequences of `steps` slices from `dbn`, every variable kept but a fraction
    /// `missing` of all values (and every value of the variables in `hidden`) removed, chosen
    /// by Philox.
    fn sequences(
        dbn: &Dbn,
        count: usize,
        steps: usize,
        missing: f64,
        hidden: &[usize],
    ) -> Vec<Vec<Vec<Option<usize>>>> {
        let key = philox::key(99);
        (0..count)
            .map(|i| {
                let traj = dbn.sample(1000 + i as u64, steps).unwrap();
                traj.iter()
                    .enumerate()
                    .map(|(t, x)| {
                        x.iter()
                            .enumerate()
                            .map(|(v, &s)| {
                                let u = f64::from(
                                    philox::draw(key, i as u32, philox::counter_words(t as u64), v as u32)[0],
                                ) / 4294967296.0;
                                (u >= missing && !hidden.contains(&v)).then_some(s)
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect()
    }

    /// Every variable observed 80% of the time: EM from random CPTs recovers the truth.
    #[test]
    fn batch_em_recovers_the_parameters_and_never_decreases_the_objective() {
        let truth = tiny(21);
        let data = sequences(&truth, 200, 50, 0.2, &[]);
        let init = random_cpts(&truth, 5).unwrap();
        let start = mean_cpt_error(&init, &truth).unwrap();
        let r = batch_em(&init, &data, &EmOptions::default()).unwrap();
        let err = mean_cpt_error(&r.dbn, &truth).unwrap();
        let truth_ll = log_likelihood(&truth, &data).unwrap();
        println!(
            "EM on tiny, 200 x 50 slices, 20% missing: {} iterations, mean abs CPT error {start:.4} -> {err:.4} \
             over the prior and transition tables, log-likelihood {:.2} -> {:.2} (truth {truth_ll:.2})",
            r.log_likelihood.len() - 1,
            r.log_likelihood[0],
            r.log_likelihood.last().unwrap()
        );
        assert!(err < 0.05, "{err}");
        for w in r.objective.windows(2) {
            assert!(w[1] >= w[0] - 1e-9, "objective decreased: {w:?}");
        }
        for w in r.log_likelihood.windows(2) {
            assert!(w[1] >= w[0] - 1e-9, "log-likelihood decreased: {w:?}");
        }
        assert!(*r.log_likelihood.last().unwrap() >= truth_ll, "EM ends below the truth on its own training data");
    }

    /// A hidden two-state chain H with two sensors.
    const HMM2: &str = r#"{
      "name": "hmm2",
      "nodes_per_slice": ["H", "O1", "O2"],
      "arity": {"H": 2, "O1": 3, "O2": 2},
      "observed": ["O1", "O2"],
      "intra_slice_edges": [["H", "O1"], ["H", "O2"]],
      "inter_slice_edges_from_t_to_t_plus_1": [["H", "H"]]
    }"#;

    /// With a hidden variable the states can be relabelled, so recovery is judged by the
    /// observed-data log-likelihood: EM reaches (at least) the truth's on the training data.
    /// Online EM climbs too, in fewer passes.
    #[test]
    fn with_hidden_variables_em_reaches_the_truths_likelihood_and_online_em_improves() {
        let truth = from_structure(HMM2, "hmm2", 4).unwrap();
        let data = sequences(&truth, 200, 50, 0.2, &[0]);
        let truth_ll = log_likelihood(&truth, &data).unwrap();
        let init = random_cpts(&truth, 8).unwrap();
        let batch = batch_em(&init, &data, &EmOptions { iterations: 200, ..EmOptions::default() }).unwrap();
        let online = online_em(&init, &data, &EmOptions { iterations: 3, ..EmOptions::default() }).unwrap();
        let (b, o) = (*batch.log_likelihood.last().unwrap(), *online.log_likelihood.last().unwrap());
        println!(
            "hidden-state EM, 200 x 50 slices, 20% missing: truth {truth_ll:.2}, start {:.2}, batch {b:.2} \
             ({} iterations), online {o:.2} after passes {:?}",
            batch.log_likelihood[0],
            batch.log_likelihood.len() - 1,
            online.log_likelihood
        );
        assert!(b >= truth_ll - 1e-6 * truth_ll.abs(), "{b} vs truth {truth_ll}");
        assert!(o > online.log_likelihood[0] + 0.5 * (truth_ll - online.log_likelihood[0]), "online EM: {o}");
        assert!(o > truth_ll - 0.01 * truth_ll.abs(), "online EM stays far from the truth: {o} vs {truth_ll}");
        for (w, l) in batch.objective.windows(2).zip(batch.log_likelihood.windows(2)) {
            assert!(w[1] >= w[0] - 1e-9, "objective decreased: {w:?}");
            assert!(l[1] >= l[0] - 1e-9, "log-likelihood decreased: {l:?}");
        }
    }

    /// `d` with the states of variable `v` renamed: state `s` becomes `perm[s]`.
    fn relabel(d: &Dbn, v: usize, perm: &[usize]) -> Dbn {
        let cards = d.cardinalities();
        let mut out = d.clone();
        for (cpts, new) in [(&d.prior, &mut out.prior), (&d.transition, &mut out.transition)] {
            for (child, (cpt, target)) in cpts.iter().zip(new.iter_mut()).enumerate() {
                // The table's digits, the child's last; which of them are v.
                let scope: Vec<usize> = cpt.previous.iter().chain(&cpt.current).chain([&child]).copied().collect();
                let radix: Vec<usize> = scope.iter().map(|&u| cards[u]).collect();
                let is_v: Vec<bool> = cpt
                    .previous
                    .iter()
                    .map(|&u| u == v)
                    .chain(cpt.current.iter().chain([&child]).map(|&u| u == v))
                    .collect();
                for (e, &p) in cpt.table.iter().enumerate() {
                    let (mut rest, mut to, mut stride) = (e, 0, 1);
                    for k in (0..scope.len()).rev() {
                        let digit = rest % radix[k];
                        rest /= radix[k];
                        to += if is_v[k] { perm[digit] } else { digit } * stride;
                        stride *= radix[k];
                    }
                    target.table[to] = p;
                }
            }
        }
        out
    }

    /// One long stationary sequence with a hidden state: one online pass, slice by slice, ends
    /// near batch EM's tables (up to the naming of the hidden states, which EM does not fix);
    /// lagged statistics get closer than filtered ones.
    #[test]
    fn online_em_over_a_long_sequence_converges_to_batch_em() {
        let truth = from_structure(HMM2, "hmm2", 4).unwrap();
        let data = sequences(&truth, 1, 20_000, 0.0, &[0]);
        let init = random_cpts(&truth, 8).unwrap();
        let batch = batch_em(&init, &data, &EmOptions { iterations: 500, ..EmOptions::default() }).unwrap();
        let transition = |d: &Dbn| d.transition.iter().flat_map(|c| c.table.clone()).collect::<Vec<f64>>();
        let gap = |d: &Dbn| {
            [relabel(d, 0, &[0, 1]), relabel(d, 0, &[1, 0])]
                .iter()
                .map(|d| {
                    let (a, b) = (transition(d), transition(&batch.dbn));
                    a.iter().zip(&b).map(|(x, y)| (x - y).abs()).sum::<f64>() / a.len() as f64
                })
                .fold(f64::INFINITY, f64::min)
        };
        let run = |passes: usize, lag: usize| {
            online_em(&init, &data, &EmOptions { iterations: passes, lag, ..EmOptions::default() }).unwrap()
        };
        let (one, three, filtered) = (run(1, 4), run(3, 4), run(3, 0));
        let (g1, g3, g0) = (gap(&one.dbn), gap(&three.dbn), gap(&filtered.dbn));
        let (b, o) = (*batch.log_likelihood.last().unwrap(), *three.log_likelihood.last().unwrap());
        println!(
            "mean |online - batch| over the transition tables: start {:.4}, one pass {g1:.4}, three {g3:.4} \
             (filtered statistics {g0:.4}); log-likelihood batch {b:.2}, online {:?}",
            gap(&init),
            three.log_likelihood
        );
        assert!(g1 < 0.01 && g3 < 0.002, "{g1} {g3}");
        assert!(g3 < g0, "lag 4 {g3} vs lag 0 {g0}");
        assert!(o > b - 1e-4 * b.abs(), "online {o} vs batch {b}");
    }

    /// EM on BAT with Boyen-Koller E-steps (fully factored: 10 one-variable clusters instead
    /// of the 1,024-entry joint) ends as near the data as exact EM does.
    #[test]
    fn boyen_koller_e_steps_learn_bat_about_as_well_as_exact_ones() {
        let truth = crate::dbn::builders::bat(2024).unwrap();
        let data = sequences(&truth, 20, 50, 0.3, &[]);
        let init = random_cpts(&truth, 3).unwrap();
        let run = |clusters: Clusters| {
            let r = batch_em(&init, &data, &EmOptions { iterations: 15, clusters, ..EmOptions::default() }).unwrap();
            log_likelihood(&r.dbn, &data).unwrap()
        };
        let (exact, factored) = (run(Clusters::Whole), run(Clusters::FullyFactored));
        let start = log_likelihood(&init, &data).unwrap();
        println!(
            "BAT EM, 15 iterations: exact log-likelihood start {start:.1}, exact E-steps {exact:.1}, BK {factored:.1}"
        );
        assert!(factored > start + 0.9 * (exact - start), "{factored} vs exact {exact} from {start}");
        assert!(factored > exact - 0.01 * exact.abs(), "{factored} vs exact {exact}");
    }

    #[test]
    fn bad_data_is_an_error() {
        let dbn = tiny(1);
        let o = EmOptions::default();
        assert!(batch_em(&dbn, &[], &o).is_err());
        let bad = vec![vec![vec![Some(0), None, Some(5)]]];
        assert!(batch_em(&dbn, &bad, &o).unwrap_err().to_string().contains("sequence 0"));
        assert!(online_em(&dbn, &[vec![vec![None; 3]]], &EmOptions { decay: 0.4, ..o }).is_err());
    }

    #[test]
    fn data_with_every_value_missing_is_refused() {
        let truth = tiny(21);
        let data = sequences(&truth, 3, 5, 1.0, &[]);
        assert!(data.iter().flatten().flatten().all(Option::is_none));
        let init = random_cpts(&truth, 5).unwrap();
        for err in [batch_em(&init, &data, &EmOptions::default()), online_em(&init, &data, &EmOptions::default())] {
            assert!(err.unwrap_err().to_string().contains("every value of the data is missing"));
        }
    }
}

//! The Boyen-Koller approximation (Boyen & Koller, "Tractable inference for complex stochastic
//! processes", UAI-98): the belief over the interface is kept as a product of cluster
//! marginals. Each step propagates that product exactly through one transition and the slice's
//! observation, then projects the posterior back onto the clusters (keeps their marginals).
//! The paper's point is that the projection error contracts with the stochastic transition,
//! so the KL divergence from the exact belief stays bounded instead of accumulating.
//!
//! Overlapping clusters are allowed: their marginals are multiplied as they are and the
//! product renormalised (dividing by the shared marginals would be exact only for clusters
//! that form a junction tree, which user-given clusters need not). With disjoint clusters the
//! product is already normalised. Per-step work follows the clusters, not the interface: the
//! transition's tree is compiled once with one scope per cluster, and the full interface joint
//! is built only by [`BkFilter::joint`], for reporting the KL divergence.

use super::exact::SliceModel;
use super::model::Dbn;
use super::tree::{Calibration, StepTree, to_factor};
use crate::pgm::Factor;
use crate::runtime::{Result, invalid};

/// How the interface is split into clusters.
#[derive(Clone, Debug, PartialEq)]
pub enum Clusters {
    /// One cluster holding the whole interface: exact filtering.
    Whole,
    /// Each interface variable its own cluster.
    FullyFactored,
    /// Greedy agglomeration by structural coupling (see [`auto_clusters`]), no cluster's
    /// joint above `max_entries` entries.
    Auto { max_entries: usize },
    /// Clusters by variable name; together they must cover the interface and name nothing
    /// else, and they may overlap.
    Named(Vec<Vec<String>>),
}

/// Clusters as sorted lists of interface variable indices. Errors on a name that is not a
/// variable or not in the interface, a repeated name within a cluster, an empty cluster and an
/// interface variable no cluster holds.
pub fn resolve_clusters(dbn: &Dbn, clusters: &Clusters) -> Result<Vec<Vec<usize>>> {
    let interface = dbn.interface();
    let out = match clusters {
        Clusters::Whole => vec![interface.clone()],
        Clusters::FullyFactored => interface.iter().map(|&v| vec![v]).collect(),
        Clusters::Auto { max_entries } => auto_clusters(dbn, *max_entries),
        Clusters::Named(named) => {
            let mut out = Vec::with_capacity(named.len());
            for cluster in named {
                if cluster.is_empty() {
                    return Err(invalid("a Boyen-Koller cluster is empty"));
                }
                let mut c = Vec::with_capacity(cluster.len());
                for name in cluster {
                    let v = dbn
                        .variable_index(name)
                        .ok_or_else(|| invalid(format!("cluster {cluster:?}: {name} is not a variable")))?;
                    if !interface.contains(&v) {
                        return Err(invalid(format!(
                            "cluster {cluster:?}: {name} is not in the interface (no child in the next slice)"
                        )));
                    }
                    if c.contains(&v) {
                        return Err(invalid(format!("cluster {cluster:?} names {name} twice")));
                    }
                    c.push(v);
                }
                c.sort_unstable();
                out.push(c);
            }
            out
        }
    };
    if let Some(&v) = interface.iter().find(|v| !out.iter().any(|c| c.contains(v))) {
        return Err(invalid(format!("no cluster holds interface variable {}", dbn.variables[v].name)));
    }
    Ok(out)
}

/// Greedy clusters: interface variables `a` and `b` are coupled by one unit for each transition
/// CPT in whose scope both appear (as a previous-slice parent, a current-slice parent or the
/// child), since a shared CPT is what correlates them after one step. Starting from single
/// variables, the two clusters with the largest total coupling are merged while the merged
/// joint has at most `max_entries` entries (ties to the lowest indices); uncoupled clusters are
/// never merged.
pub fn auto_clusters(dbn: &Dbn, max_entries: usize) -> Vec<Vec<usize>> {
    let interface = dbn.interface();
    let cards = dbn.cardinalities();
    let m = interface.len();
    let pos = |v: usize| interface.iter().position(|&u| u == v);
    let mut weight = vec![vec![0usize; m]; m];
    for (x, cpt) in dbn.transition.iter().enumerate() {
        let mut scope: Vec<usize> =
            cpt.previous.iter().chain(&cpt.current).chain([&x]).filter_map(|&v| pos(v)).collect();
        scope.sort_unstable();
        scope.dedup();
        for &a in &scope {
            for &b in &scope {
                if a != b {
                    weight[a][b] += 1;
                }
            }
        }
    }
    let mut clusters: Vec<Vec<usize>> = (0..m).map(|i| vec![i]).collect();
    loop {
        let entries = |c: &[usize]| c.iter().map(|&i| cards[interface[i]]).product::<usize>();
        let mut best: Option<(usize, usize, usize)> = None;
        for i in 0..clusters.len() {
            for j in i + 1..clusters.len() {
                let w: usize = clusters[i]
                    .iter()
                    .flat_map(|&a| clusters[j].iter().map(move |&b| (a, b)))
                    .map(|(a, b)| weight[a][b])
                    .sum();
                let size = entries(&clusters[i]).saturating_mul(entries(&clusters[j]));
                if w > 0 && size <= max_entries && best.is_none_or(|(bw, _, _)| w > bw) {
                    best = Some((w, i, j));
                }
            }
        }
        let Some((_, i, j)) = best else { break };
        let other = clusters.remove(j);
        clusters[i].extend(other);
    }
    let mut out: Vec<Vec<usize>> = clusters
        .into_iter()
        .map(|c| {
            let mut c: Vec<usize> = c.into_iter().map(|i| interface[i]).collect();
            c.sort_unstable();
            c
        })
        .collect();
    out.sort_unstable();
    out
}

/// The log values of `f` laid out over `vars` (row-major, the last fastest); `vars` must be a
/// permutation of `f`'s variables.
pub(crate) fn aligned_logs(f: &Factor, vars: &[usize]) -> Result<Vec<f64>> {
    if vars.len() != f.vars().len() || vars.iter().any(|v| !f.contains(*v)) {
        return Err(invalid(format!("cannot lay a factor over {:?} out over {vars:?}", f.vars())));
    }
    let mut own = vec![0; f.vars().len()];
    let mut stride = 1;
    for i in (0..own.len()).rev() {
        own[i] = stride;
        stride *= f.cards()[i];
    }
    let at: Vec<usize> = vars.iter().filter_map(|v| f.vars().iter().position(|u| u == v)).collect();
    let cards: Vec<usize> = at.iter().map(|&i| f.cards()[i]).collect();
    let strides: Vec<usize> = at.iter().map(|&i| own[i]).collect();
    let size: usize = cards.iter().product();
    let mut out = Vec::with_capacity(size);
    let mut digits = vec![0; vars.len()];
    let mut src = 0;
    for _ in 0..size {
        out.push(f.log_values()[src]);
        for d in (0..vars.len()).rev() {
            digits[d] += 1;
            src += strides[d];
            if digits[d] < cards[d] {
                break;
            }
            digits[d] = 0;
            src -= strides[d] * cards[d];
        }
    }
    Ok(out)
}

/// `D(p || q) = sum p ln(p / q)` of two distributions over the same variables (each normalised
/// first); `+inf` where `q` rules out a state `p` allows.
pub fn kl_divergence(p: &Factor, q: &Factor) -> Result<f64> {
    let (p, _) = p.normalized()?;
    let (q, _) = q.normalized()?;
    let lq = aligned_logs(&q, p.vars())?;
    Ok(p.log_values()
        .iter()
        .zip(&lq)
        .filter(|(lp, _)| **lp > f64::NEG_INFINITY)
        .map(|(&lp, &lq)| lp.exp() * (lp - lq))
        .sum())
}

/// Boyen-Koller filtering one slice at a time.
#[derive(Clone, Debug)]
pub struct BkFilter {
    clusters: Vec<Vec<usize>>,
    cards: Vec<usize>,
    first: SliceModel,
    step: SliceModel,
    /// With overlapping clusters, a tree over the cluster scopes that gives the total of their
    /// product (with its all-ones potentials), so that the log-likelihood uses the
    /// renormalised belief.
    overlap: Option<(StepTree, Vec<Vec<f64>>, Calibration)>,
    /// Each cluster's marginal, laid out over the cluster.
    beliefs: Option<Vec<Vec<f64>>>,
    /// The previous step's cluster tables, reused for the next beliefs.
    spare: Vec<Vec<f64>>,
    marginals: Vec<Vec<f64>>,
    log_likelihood: f64,
}

impl BkFilter {
    /// Compiles the prior slice and the transition for these clusters. Errors as
    /// [`resolve_clusters`] and [`Dbn::validate`] do.
    pub fn new(dbn: &Dbn, clusters: &Clusters) -> Result<BkFilter> {
        dbn.validate()?;
        let clusters = resolve_clusters(dbn, clusters)?;
        let cards = dbn.cardinalities();
        let mut seen = vec![false; dbn.variables.len()];
        let disjoint = clusters.iter().flatten().all(|&v| !std::mem::replace(&mut seen[v], true));
        let overlap = if disjoint {
            None
        } else {
            let tree = StepTree::compile(&cards, &clusters)?;
            let ones = tree.potentials(&[])?;
            Some((tree, ones, Calibration::default()))
        };
        Ok(BkFilter {
            first: SliceModel::new(dbn, true, &[], &clusters)?,
            step: SliceModel::new(dbn, false, &clusters, &clusters)?,
            clusters,
            cards,
            overlap,
            beliefs: None,
            spare: Vec::new(),
            marginals: Vec::new(),
            log_likelihood: 0.0,
        })
    }

    /// Advances by one slice; returns the estimate of `log P(y_t | y_0..y_{t-1})` under the
    /// factored belief. Errors on evidence the factored belief makes impossible.
    pub fn step(&mut self, observation: &[Option<usize>]) -> Result<f64> {
        let k = self.clusters.len();
        let (marginals, spare) = (&mut self.marginals, &mut self.spare);
        spare.resize_with(k, Vec::new);
        let clusters = &self.clusters;
        let read = |m: &SliceModel, cal: &Calibration| {
            m.marginals_into(cal, observation, marginals);
            for (c, out) in spare.iter_mut().enumerate() {
                // A cluster of one variable is that variable's marginal, already read: a
                // fully factored step would otherwise project every interface variable twice.
                match clusters[c].as_slice() {
                    &[v] => out.clone_from(&marginals[v]),
                    _ => m.output_into(cal, c, out),
                }
            }
        };
        let (log_z, log_prior_total) = match &self.beliefs {
            None => (self.first.run(&[], observation, &[], read)?.0, 0.0),
            Some(b) => {
                let inputs: Vec<&[f64]> = b.iter().map(Vec::as_slice).collect();
                let total = match &mut self.overlap {
                    None => 0.0,
                    Some((tree, ones, cal)) => {
                        let slots: Vec<(usize, &[f64])> = inputs.iter().copied().enumerate().collect();
                        tree.calibrate(cal, ones, &slots)?;
                        cal.log_z
                    }
                };
                (self.step.run(&inputs, observation, &[], read)?.0, total)
            }
        };
        // The new cluster beliefs go in; the old tables wait for the next step.
        let new = std::mem::take(&mut self.spare);
        if let Some(old) = self.beliefs.replace(new) {
            self.spare = old;
        }
        let log_predictive = log_z - log_prior_total;
        self.log_likelihood += log_predictive;
        Ok(log_predictive)
    }

    pub fn clusters(&self) -> &[Vec<usize>] {
        &self.clusters
    }

    /// The cluster marginals after the last step.
    pub fn cluster_beliefs(&self) -> Result<Vec<Factor>> {
        let beliefs = self.beliefs.as_ref().ok_or_else(|| invalid("the filter has not seen a slice yet"))?;
        self.clusters.iter().zip(beliefs).map(|(c, b)| to_factor(c, &self.cards, b)).collect()
    }

    /// The factored belief as one normalised joint over the interface: a table as large as
    /// the exact belief, built only to measure the approximation.
    pub fn joint(&self) -> Result<Factor> {
        let product = self.cluster_beliefs()?.iter().try_fold(Factor::one(), |acc, f| acc.product(f))?;
        Ok(product.normalized()?.0)
    }

    pub fn marginals(&self) -> &[Vec<f64>] {
        &self.marginals
    }

    pub fn log_likelihood(&self) -> f64 {
        self.log_likelihood
    }

    /// Entries of the largest clique of the transition's tree: the cost of one step.
    pub fn largest_clique(&self) -> usize {
        self.step.largest_clique()
    }
}

/// Boyen-Koller smoothing: the forward pass of [`BkFilter`], then a backward pass with the
/// same projection. The backward message `beta_t(I_t) ∝ P(y_{t+1..} | I_t)` is kept as a
/// product of one factor per cluster: each step back propagates that product through the
/// transition with the slice's observation and projects the result onto the clusters (its
/// normalised cluster marginals, a likelihood being treated as an unnormalised distribution).
/// Slice `t`'s marginals come from the forward clusters of `t - 1`, the slice's CPTs and
/// observation and the backward clusters of `t`. With [`Clusters::Whole`] this is exact
/// forward-backward smoothing. Errors as [`BkFilter::step`] does.
pub fn smooth(dbn: &Dbn, observations: &[Vec<Option<usize>>], clusters: &Clusters) -> Result<super::Smoothed> {
    let (marginals, log_likelihood) = smooth_with(dbn, observations, clusters, |m, cal, obs| m.marginals(cal, obs))?;
    Ok(super::Smoothed { marginals, log_likelihood })
}

/// Boyen-Koller's expected counts, the approximate E-step of EM for a DBN too large for the
/// exact one: each CPT's family posterior at every slice from the same propagations as
/// [`smooth`]'s marginals, summed over the slices (with [`Clusters::Whole`], exact
/// [`super::exact::expected_counts`]). The log-likelihood is the forward pass's
/// approximation.
pub fn expected_counts(
    dbn: &Dbn,
    observations: &[Vec<Option<usize>>],
    clusters: &Clusters,
) -> Result<super::ExpectedCounts> {
    let (families, log_likelihood) = smooth_with(dbn, observations, clusters, |m, cal, obs| {
        (0..m.variables()).map(|v| m.family(cal, v, obs)).collect::<Vec<_>>()
    })?;
    Ok(super::exact::summed_counts(dbn, families, log_likelihood))
}

/// The passes of [`smooth`], each slice's calibrated tree handed to `read` with its
/// observation; what `read` gave per slice and the forward log-likelihood.
fn smooth_with<T>(
    dbn: &Dbn,
    observations: &[Vec<Option<usize>>],
    clusters: &Clusters,
    read: impl Fn(&SliceModel, &Calibration, &[Option<usize>]) -> T,
) -> Result<(Vec<T>, f64)> {
    let steps = dbn.check_observations(observations)?;
    let mut f = BkFilter::new(dbn, clusters)?;
    let mut forward = Vec::with_capacity(steps);
    for obs in observations {
        f.step(obs)?;
        forward.push(f.beliefs.clone().unwrap_or_default());
    }
    let k = f.clusters.len();
    let mut out: Vec<Option<T>> = (0..steps).map(|_| None).collect();
    let mut beta: Option<Vec<Vec<f64>>> = None;
    for t in (0..steps).rev() {
        let model = if t == 0 { &f.first } else { &f.step };
        let inputs: Vec<&[f64]> = if t == 0 { vec![] } else { forward[t - 1].iter().map(Vec::as_slice).collect() };
        let back: Vec<(usize, &[f64])> =
            beta.iter().flat_map(|b| b.iter().enumerate().map(|(c, x)| (c, x.as_slice()))).collect();
        out[t] = Some(model.run(&inputs, &observations[t], &back, |m, cal| read(m, cal, &observations[t]))?.1);
        if t > 0 {
            let inputs = |m: &SliceModel, cal: &Calibration| (0..k).map(|c| m.input(cal, c)).collect();
            beta = Some(model.run(&[], &observations[t], &back, inputs)?.1);
        }
    }
    Ok((out.into_iter().flatten().collect(), f.log_likelihood))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::builders::{bat, water};
    use crate::dbn::exact::tests::{assert_close, tiny, tiny_observations};
    use crate::dbn::exact::{SliceModel, filter};
    use crate::dbn::run::{Method, track};

    fn bk(dbn: &Dbn, obs: &[Vec<Option<usize>>], clusters: Clusters) -> (Vec<Vec<Vec<f64>>>, f64, Vec<f64>) {
        let t = track(dbn, obs, &Method::Bk(clusters)).unwrap();
        (t.marginals, t.log_likelihood, t.kl.unwrap())
    }

    #[test]
    fn one_cluster_holding_the_interface_is_exact_filtering() {
        for dbn in [tiny(5), water(3).unwrap()] {
            let obs = if dbn.variables.len() == 3 {
                tiny_observations(&dbn, 1, 6)
            } else {
                dbn.observations(&dbn.sample(4, 30).unwrap())
            };
            let exact = filter(&dbn, &obs).unwrap();
            let (marginals, log_likelihood, kl) = bk(&dbn, &obs, Clusters::Whole);
            assert_close(&marginals, &exact.marginals, 1e-10);
            assert!((log_likelihood - exact.log_likelihood).abs() < 1e-10);
            assert!(kl.iter().all(|k| k.abs() < 1e-10), "{kl:?}");
            // Naming the whole interface is the same thing.
            let names: Vec<String> = dbn.interface().iter().map(|&v| dbn.variables[v].name.clone()).collect();
            let (named, _, _) = bk(&dbn, &obs, Clusters::Named(vec![names]));
            assert_close(&named, &exact.marginals, 1e-10);
        }
    }

    #[test]
    fn factored_beliefs_diverge_a_little_and_never_negatively() {
        let dbn = water(7).unwrap();
        let obs = dbn.observations(&dbn.sample(3, 60).unwrap());
        let exact = filter(&dbn, &obs).unwrap();
        for clusters in [Clusters::FullyFactored, Clusters::Auto { max_entries: 8 }] {
            let (marginals, log_likelihood, kl) = bk(&dbn, &obs, clusters.clone());
            assert!(kl.iter().all(|k| k.is_finite() && *k >= -1e-12), "{clusters:?}: {kl:?}");
            // Slice 0 is exact (nothing has been projected yet); later slices are not.
            assert!(kl[0].abs() < 1e-12);
            assert!(kl.iter().any(|&k| k > 1e-6), "{clusters:?}: the approximation changed nothing");
            let worst = marginals
                .iter()
                .zip(&exact.marginals)
                .flat_map(|(a, b)| a.iter().flatten().zip(b.iter().flatten()).map(|(p, q)| (p - q).abs()))
                .fold(0.0, f64::max);
            assert!(worst < 0.25, "{clusters:?}: marginal error {worst}");
            let per_step = (log_likelihood - exact.log_likelihood).abs() / obs.len() as f64;
            assert!(per_step < 0.05, "{clusters:?}: log-likelihood off by {per_step} per slice");
        }
    }

    #[test]
    fn overlapping_clusters_use_the_renormalised_product() {
        let dbn = water(2).unwrap();
        let obs = dbn.observations(&dbn.sample(8, 12).unwrap());
        let names = |c: &[&str]| c.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let clusters = Clusters::Named(vec![
            names(&["X1", "X2", "X3"]),
            names(&["X3", "X4", "X5"]),
            names(&["X5", "X6", "X7", "X8"]),
            names(&["X1", "X8"]),
        ]);
        let mut f = BkFilter::new(&dbn, &clusters).unwrap();
        assert!(f.overlap.is_some());
        // The reference: one exact step from the renormalised product as a single joint.
        let interface = dbn.interface();
        let exact_step = SliceModel::new(&dbn, false, std::slice::from_ref(&interface), &[]).unwrap();
        f.step(&obs[0]).unwrap();
        for o in &obs[1..] {
            let joint: Vec<f64> =
                aligned_logs(&f.joint().unwrap(), &interface).unwrap().iter().map(|x| x.exp()).collect();
            let want = exact_step.run(&[&joint], o, &[], |_, _| ()).unwrap().0;
            let got = f.step(o).unwrap();
            assert!((got - want).abs() < 1e-10, "{got} vs {want}");
            for c in f.cluster_beliefs().unwrap() {
                assert!(c.log_total().abs() < 1e-12);
            }
        }
    }

    #[test]
    fn clusters_resolve_and_bad_ones_are_errors() {
        let dbn = bat(1).unwrap();
        let auto = auto_clusters(&dbn, 16);
        let mut covered: Vec<usize> = auto.iter().flatten().copied().collect();
        covered.sort_unstable();
        assert_eq!(covered, dbn.interface(), "auto clusters partition the interface");
        assert!(auto.iter().all(|c| c.len() <= 4) && auto.iter().any(|c| c.len() > 1), "{auto:?}");
        let lat = dbn.variable_index("LatAct").unwrap();
        let with_lat = auto.iter().find(|c| c.contains(&lat)).unwrap();
        assert!(with_lat.len() > 1, "LatAct, the most coupled variable, stays alone: {auto:?}");
        let named =
            |c: &[&[&str]]| Clusters::Named(c.iter().map(|c| c.iter().map(|s| s.to_string()).collect()).collect());
        let cases = [
            (named(&[&["LeftClr", "Nope"]]), "Nope is not a variable"),
            (named(&[&["LeftClrSens"]]), "LeftClrSens is not in the interface"),
            (named(&[&["LeftClr", "LeftClr"]]), "names LeftClr twice"),
            (named(&[&["LeftClr"]]), "no cluster holds interface variable RightClr"),
            (named(&[&[]]), "empty"),
        ];
        for (c, want) in cases {
            let err = BkFilter::new(&dbn, &c).unwrap_err().to_string();
            assert!(err.contains(want), "expected {want:?} in {err:?}");
        }
    }

    #[test]
    fn smoothing_with_the_whole_interface_is_exact_and_factored_smoothing_stays_close() {
        let dbn = water(4).unwrap();
        let mut obs = dbn.observations(&dbn.sample(6, 40).unwrap());
        obs[5] = vec![None; 12];
        let exact = crate::dbn::exact::smooth(&dbn, &obs).unwrap();
        let whole = smooth(&dbn, &obs, &Clusters::Whole).unwrap();
        assert_close(&whole.marginals, &exact.marginals, 1e-10);
        let filtered = filter(&dbn, &obs).unwrap();
        let err = |a: &[Vec<Vec<f64>>], b: &[Vec<Vec<f64>>]| {
            a.iter()
                .zip(b)
                .flat_map(|(x, y)| x.iter().flatten().zip(y.iter().flatten()).map(|(p, q)| (p - q).abs()))
                .sum::<f64>()
                / a.len() as f64
        };
        let ff = smooth(&dbn, &obs, &Clusters::FullyFactored).unwrap();
        let (ff_err, filter_err) = (err(&ff.marginals, &exact.marginals), err(&filtered.marginals, &exact.marginals));
        println!(
            "WATER smoothing, mean absolute error per slice: BK fully factored {ff_err:.5}, exact filtering {filter_err:.5}"
        );
        // The factored smoother is nearer the exact smoother than exact filtering is.
        assert!(ff_err > 1e-6 && ff_err < filter_err, "{ff_err} vs {filter_err}");
    }

    /// The approximate E-step: with the whole interface as one cluster it is the exact one;
    /// factored, each family table still sums to one per slice.
    #[test]
    fn expected_counts_with_the_whole_interface_are_exact() {
        let dbn = water(4).unwrap();
        let mut obs = dbn.observations(&dbn.sample(6, 40).unwrap());
        obs[5] = vec![None; 12];
        let exact = crate::dbn::exact::expected_counts(&dbn, &obs).unwrap();
        let whole = expected_counts(&dbn, &obs, &Clusters::Whole).unwrap();
        for (a, b) in exact.transition.iter().chain(&exact.prior).zip(whole.transition.iter().chain(&whole.prior)) {
            assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9), "{a:?} vs {b:?}");
        }
        assert!((exact.log_likelihood - whole.log_likelihood).abs() < 1e-9);
        let ff = expected_counts(&dbn, &obs, &Clusters::FullyFactored).unwrap();
        for t in &ff.transition {
            assert!((t.iter().sum::<f64>() - 39.0).abs() < 1e-9);
        }
    }

    /// Boyen & Koller's claim on BAT: with every interface variable its own cluster the error
    /// stays bounded over a long run instead of growing.
    #[test]
    fn fully_factored_bat_has_bounded_error() {
        let dbn = bat(2024).unwrap();
        let obs = dbn.observations(&dbn.sample(1, 200).unwrap());
        let t = track(&dbn, &obs, &Method::Bk(Clusters::FullyFactored)).unwrap();
        let kl = t.kl.unwrap();
        let mean = kl.iter().sum::<f64>() / kl.len() as f64;
        let max = kl.iter().copied().fold(0.0, f64::max);
        let late = kl[100..].iter().sum::<f64>() / 100.0;
        println!("BAT fully factored, 200 slices: mean KL {mean:.5}, max {max:.5}, mean of the last 100 {late:.5}");
        assert!(kl.iter().all(|k| k.is_finite() && *k >= -1e-12));
        assert!(max < 0.5 && mean < 0.1, "mean {mean}, max {max}");
        assert!(mean > 1e-5, "a factored belief on BAT cannot be this close to the exact one: {mean}");
    }
}

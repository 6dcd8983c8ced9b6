//! The structure of a 2TBN from partially observed sequences: structural EM (Friedman, Murphy
//! and Russell, "Learning the structure of dynamic probabilistic networks", UAI 1998) on the
//! search and scores of [`crate::pgm::learn::structure`].
//!
//! A 2TBN's score decomposes into the prior slice's families, scored on the first slice of
//! every sequence, and the transition's families, scored on every pair of consecutive slices.
//! The transition is searched as a network over two slices, variables `0..n` the previous
//! slice (given roots: no parents, not scored) and `n..2n` the current one, so that a move adds,
//! deletes or reverses an intra-slice arc or adds or deletes an inter-slice arc, and only the
//! intra-slice graph has to stay acyclic.
//!
//! The E-step draws `completions` joint completions of each incomplete sequence from the
//! current 2TBN's posterior: the sequence's network unrolled over its length, its junction tree
//! calibrated on the observed values, then one joint draw clique by clique (the distribution
//! forward filtering, backward sampling draws from). Each completion is split into its first
//! slice and its pairs of slices, which become the weighted rows of the two searches. The
//! structure found is fitted on those rows (stochastic EM's M-step) and is the next E-step's
//! model, until an iteration keeps both structures. Unlike the network version there is no
//! parametric EM in between: exact forward-backward on the dense structures met along the
//! way took minutes on WATER where the whole search takes seconds. With complete data there
//! is no E-step and the searches run once.

use super::em::{EmOptions, batch_em, log_likelihood};
use super::model::{Dbn, SliceVar, TemporalCpt};
use super::sequences::Slice;
use crate::pgm::infer::junction_tree::JunctionTree;
use crate::pgm::learn::parameters::Propagation;
use crate::pgm::learn::structure::{
    Counts, StructureOptions, complete_cases_on, families_score, search, structural_hamming, with_counts,
};
use crate::pgm::model::network::{BayesNet, Variable};
use crate::runtime::{Result, invalid};

/// A learned 2TBN and how it was reached.
#[derive(Clone, Debug, PartialEq)]
pub struct LearnedDbn {
    pub dbn: Dbn,
    /// The score of [`LearnedDbn::dbn`]'s prior and transition families (their sum) on the
    /// last E-step's rows (on the data when it is complete).
    pub score: f64,
    /// Per structural EM iteration: (score of the structure it started from, score of the
    /// structure it found), both on that iteration's rows.
    pub iterations: Vec<(f64, f64)>,
    /// `ln P(data)` under the returned 2TBN (exact filtering).
    pub log_likelihood: f64,
}

/// A 2TBN's two graphs as parent lists: the prior over the `n` variables of a slice, the
/// transition over `2n`, the previous slice first (its lists empty), a variable's parents
/// ascending.
#[derive(Clone, Debug, PartialEq)]
pub struct Graphs {
    pub prior: Vec<Vec<usize>>,
    pub transition: Vec<Vec<usize>>,
}

impl Graphs {
    pub fn of(dbn: &Dbn) -> Graphs {
        let n = dbn.variables.len();
        let prior = dbn.prior.iter().map(|c| sorted(c.current.clone())).collect();
        let transition = (0..n)
            .map(|_| Vec::new())
            .chain(
                dbn.transition
                    .iter()
                    .map(|c| sorted(c.previous.iter().copied().chain(c.current.iter().map(|&p| p + n)).collect())),
            )
            .collect();
        Graphs { prior, transition }
    }

    /// Structural Hamming distances to `other` over the same variables: (prior, transition),
    /// a reversed intra-slice arc counting once.
    pub fn hamming(&self, other: &Graphs) -> (usize, usize) {
        (structural_hamming(&self.prior, &other.prior), structural_hamming(&self.transition, &other.transition))
    }

    /// Arcs of (prior, transition).
    pub fn arcs(&self) -> (usize, usize) {
        let count = |g: &[Vec<usize>]| g.iter().map(Vec::len).sum();
        (count(&self.prior), count(&self.transition))
    }
}

fn sorted(mut v: Vec<usize>) -> Vec<usize> {
    v.sort_unstable();
    v
}

/// Weighted complete rows of the two searches: first slices (`n` values) and pairs of
/// consecutive slices (`2n`, the earlier first).
#[derive(Clone, Debug)]
pub struct SliceRows {
    pub prior: Counts,
    pub transition: Counts,
}

impl SliceRows {
    /// The rows of complete sequences, each weighing `weight`.
    fn split<'a>(sequences: impl IntoIterator<Item = (&'a [Vec<usize>], f64)>) -> SliceRows {
        let mut prior = Vec::new();
        let mut transition = Vec::new();
        for (s, w) in sequences {
            prior.push((s[0].clone(), w));
            transition.extend(s.windows(2).map(|p| ([p[0].as_slice(), p[1].as_slice()].concat(), w)));
        }
        SliceRows { prior: Counts::from_rows(prior), transition: Counts::from_rows(transition) }
    }

    /// The data's rows when every value is observed, else `None`.
    pub fn complete(data: &[Vec<Slice>]) -> Option<SliceRows> {
        let full: Option<Vec<Vec<Vec<usize>>>> = data
            .iter()
            .map(|s| s.iter().map(|x| x.iter().copied().collect::<Option<Vec<usize>>>()).collect())
            .collect();
        full.map(|f| SliceRows::split(f.iter().map(|s| (s.as_slice(), 1.0))))
    }

    /// The E-step: `k` joint draws of each incomplete sequence's missing values from `dbn`'s
    /// posterior (each weighing `1 / k`), complete sequences as they are.
    pub fn completed(dbn: &Dbn, data: &[Vec<Slice>], k: usize, seed: u64) -> Result<SliceRows> {
        let n = dbn.variables.len();
        let mut lengths: Vec<usize> = data.iter().map(Vec::len).collect();
        lengths.sort_unstable();
        lengths.dedup();
        let mut drawn: Vec<(Vec<Vec<usize>>, f64)> = Vec::new();
        // One unrolled network, junction tree and E-step per sequence length.
        for &t in &lengths {
            let unrolled = dbn.unroll(t)?;
            let stages: Vec<u32> = (0..t * n).map(|i| (i / n) as u32).collect();
            let jt = JunctionTree::build_staged(&unrolled, Some(&stages))?;
            let rows: Vec<Vec<Option<usize>>> = data.iter().filter(|s| s.len() == t).map(|s| s.concat()).collect();
            let propagation = Propagation::new(&unrolled, rows.iter().map(Vec::as_slice), Some(jt))?;
            let counts =
                complete_cases_on(&propagation, &rows, k, seed ^ (t as u64).wrapping_mul(0xD1B5_4A32_D192_ED03))
                    .map_err(|e| invalid(format!("sequences of {t} slices: {}", e.detail())))?;
            drawn.extend(counts.rows().iter().map(|(x, w)| (x.chunks_exact(n).map(<[usize]>::to_vec).collect(), *w)));
        }
        Ok(SliceRows::split(drawn.iter().map(|(s, w)| (s.as_slice(), *w))))
    }

    /// `score` of `graphs` on these rows: prior plus transition families.
    pub fn score(&self, cards: &[usize], graphs: &Graphs, opts: &StructureOptions) -> f64 {
        let n = cards.len();
        families_score(cards, &graphs.prior, &self.prior, opts.score, 0)
            + families_score(&[cards, cards].concat(), &graphs.transition, &self.transition, opts.score, n)
    }
}

/// Learns a 2TBN's structure and tables over `template`'s variables (its graph and tables are
/// not used) from sequences in which values may be missing, starting from the empty graph
/// with each variable's frequencies (by EM where values are missing).
pub fn learn_dbn_structure(template: &Dbn, data: &[Vec<Slice>], opts: &StructureOptions) -> Result<LearnedDbn> {
    let n = template.variables.len();
    let uniform = |v: usize| {
        let k = template.variables[v].states.len();
        TemporalCpt { previous: Vec::new(), current: Vec::new(), table: vec![1.0 / k as f64; k] }
    };
    let empty = Dbn {
        name: format!("{}_learned", template.name),
        variables: template.variables.clone(),
        prior: (0..n).map(uniform).collect(),
        transition: (0..n).map(uniform).collect(),
    };
    check(&empty, data, opts)?;
    let start = match SliceRows::complete(data) {
        Some(_) => empty,
        None => {
            let em = EmOptions { iterations: 10, pseudo_count: pseudo_count(opts), ..EmOptions::default() };
            batch_em(&empty, data, &em)?.dbn
        }
    };
    learn_dbn_structure_from(start, data, opts)
}

/// Structural EM from `start` (its graphs and tables are the first E-step's model).
pub fn learn_dbn_structure_from(start: Dbn, data: &[Vec<Slice>], opts: &StructureOptions) -> Result<LearnedDbn> {
    check(&start, data, opts)?;
    let cards = start.cardinalities();
    let n = cards.len();
    let pair_cards = [cards.as_slice(), cards.as_slice()].concat();
    let complete = SliceRows::complete(data);
    let mut rng = bel_kernels::philox::Sequence::new(opts.seed);
    let mut dbn = start;
    let mut history = Vec::new();
    let mut score = f64::NEG_INFINITY;
    for iteration in 0..opts.iterations.max(1) {
        let rows = match &complete {
            Some(rows) => rows.clone(),
            None => SliceRows::completed(&dbn, data, opts.completions, opts.seed.wrapping_add(iteration as u64))?,
        };
        let current = Graphs::of(&dbn);
        let before = rows.score(&cards, &current, opts);
        let (prior, prior_score) = search(&cards, &current.prior, &rows.prior, opts, 0, &mut rng);
        let (transition, transition_score) =
            search(&pair_cards, &current.transition, &rows.transition, opts, n, &mut rng);
        let found = Graphs { prior, transition };
        history.push((before, prior_score + transition_score));
        score = prior_score + transition_score;
        let changed = found != current;
        dbn = fitted(&dbn, &found, &rows, pseudo_count(opts));
        if complete.is_some() || !changed {
            break;
        }
    }
    let log_likelihood = log_likelihood(&dbn, data)?;
    Ok(LearnedDbn { dbn, score, iterations: history, log_likelihood })
}

/// The pseudo-count of the learned tables and of the first EM. EM needs a positive one (a
/// table entry at 0 could never leave it), so 0 becomes EM's default; the learned tables use
/// the same, so that a 2TBN learned from complete data gives held-out sequences a probability
/// as one learned by [`super::em`] does.
pub(crate) fn pseudo_count(opts: &StructureOptions) -> f64 {
    if opts.pseudo_count > 0.0 { opts.pseudo_count } else { EmOptions::default().pseudo_count }
}

fn check(dbn: &Dbn, data: &[Vec<Slice>], opts: &StructureOptions) -> Result<()> {
    dbn.validate()?;
    if opts.completions == 0 {
        return Err(invalid("structural EM needs at least one completion per incomplete sequence"));
    }
    if data.is_empty() || data.iter().any(Vec::is_empty) {
        return Err(invalid("structure learning needs at least one sequence, and no empty ones"));
    }
    for (i, s) in data.iter().enumerate() {
        dbn.check_observations(s).map_err(|e| invalid(format!("sequence {i}: {}", e.detail())))?;
    }
    Ok(())
}

/// `base`'s variables with `graphs` and the tables of those graphs on `rows`, `pseudo_count`
/// added to every cell (a row no completion reaches is uniform).
fn fitted(base: &Dbn, graphs: &Graphs, rows: &SliceRows, pseudo_count: f64) -> Dbn {
    let n = base.variables.len();
    let variable =
        |v: &SliceVar, suffix: &str| Variable { name: format!("{}{suffix}", v.name), states: v.states.clone() };
    let slice: Vec<Variable> = base.variables.iter().map(|v| variable(v, "")).collect();
    let pair: Vec<Variable> =
        base.variables.iter().map(|v| variable(v, "_previous")).chain(slice.iter().cloned()).collect();
    let prior = with_counts(&slice, &graphs.prior, &rows.prior, pseudo_count);
    let transition = with_counts(&pair, &graphs.transition, &rows.transition, pseudo_count);
    let cpts = |net: BayesNet, offset: usize| -> Vec<TemporalCpt> {
        net.cpts[offset..]
            .iter()
            .map(|c| TemporalCpt {
                previous: c.parents.iter().copied().filter(|&p| p < offset).collect(),
                current: c.parents.iter().filter(|&&p| p >= offset).map(|&p| p - offset).collect(),
                table: c.table.clone(),
            })
            .collect()
    };
    Dbn {
        name: base.name.clone(),
        variables: base.variables.clone(),
        prior: cpts(prior, 0),
        transition: cpts(transition, n),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sequences sampled from `dbn` with every variable written, then each value hidden with
    /// probability `missing`.
    fn sequences(dbn: &Dbn, seed: u64, count: usize, steps: usize, missing: f64) -> Vec<Vec<Slice>> {
        let mut rng = bel_kernels::philox::Sequence::new(seed ^ 0xABCD);
        (0..count as u64)
            .map(|i| {
                let x = dbn.sample(seed.wrapping_add(i * 7919), steps).unwrap();
                x.into_iter()
                    .map(|slice| slice.into_iter().map(|s| (rng.uniform() >= missing).then_some(s)).collect())
                    .collect()
            })
            .collect()
    }

    /// Three binary variables with strong dependencies: A persists (A' -> A), B follows A in
    /// its slice and its own past (A -> B, B' -> B), C echoes B of the previous slice
    /// (B' -> C). The prior slice: A -> B, C alone.
    fn planted() -> Dbn {
        let var = |name: &str| SliceVar { name: name.into(), states: vec!["0".into(), "1".into()], observed: true };
        let cpt = |previous: Vec<usize>, current: Vec<usize>, table: Vec<f64>| TemporalCpt { previous, current, table };
        Dbn {
            name: "planted".into(),
            variables: vec![var("A"), var("B"), var("C")],
            prior: vec![
                cpt(vec![], vec![], vec![0.5, 0.5]),
                cpt(vec![], vec![0], vec![0.9, 0.1, 0.2, 0.8]),
                cpt(vec![], vec![], vec![0.3, 0.7]),
            ],
            transition: vec![
                cpt(vec![0], vec![], vec![0.9, 0.1, 0.15, 0.85]),
                // (B', A) rows: B mostly copies A, sticking to B' when they disagree.
                cpt(vec![1], vec![0], vec![0.95, 0.05, 0.4, 0.6, 0.6, 0.4, 0.05, 0.95]),
                cpt(vec![1], vec![], vec![0.85, 0.15, 0.1, 0.9]),
            ],
        }
    }

    #[test]
    fn a_planted_2tbn_is_recovered_from_complete_and_from_holed_sequences() {
        let truth = planted();
        // With 8 completions per sequence and 30% missing, the E-step's noise kept a spurious
        // A' -> C at one seed of two; 32 found the truth at both.
        let opts = StructureOptions { completions: 32, ..StructureOptions::default() };
        for missing in [0.0, 0.3] {
            let data = sequences(&truth, 11, 200, 50, missing);
            let learned = learn_dbn_structure(&truth, &data, &opts).unwrap();
            let (prior, transition) = Graphs::of(&learned.dbn).hamming(&Graphs::of(&truth));
            assert_eq!(transition, 0, "missing {missing}: {:?}", Graphs::of(&learned.dbn).transition);
            // The prior slice has only the 200 first slices to go by.
            assert!(prior <= 1, "missing {missing}: {:?}", Graphs::of(&learned.dbn).prior);
            // The same transition graph: its tables side by side.
            let (got, want) = (learned.dbn.transition.iter(), truth.transition.iter());
            let entries: Vec<f64> =
                got.zip(want).flat_map(|(g, w)| g.table.iter().zip(&w.table).map(|(a, b)| (a - b).abs())).collect();
            let error = entries.iter().sum::<f64>() / entries.len() as f64;
            assert!(error < 0.03, "missing {missing}: mean transition CPT error {error}");
        }
    }

    #[test]
    fn on_complete_water_data_the_learned_structure_scores_at_least_the_truth() {
        let truth = crate::dbn::builders::water(3).unwrap();
        let data = sequences(&truth, 5, 200, 100, 0.0);
        let opts = StructureOptions { max_parents: 5, restarts: 4, ..StructureOptions::default() };
        let learned = learn_dbn_structure(&truth, &data, &opts).unwrap();
        learned.dbn.validate().unwrap();
        let rows = SliceRows::complete(&data).unwrap();
        let cards = truth.cardinalities();
        let true_score = rows.score(&cards, &Graphs::of(&truth), &opts);
        assert!(learned.score >= true_score - 1e-6, "learned {} < true {true_score}", learned.score);
        let got = Graphs::of(&learned.dbn);
        assert!((learned.score - rows.score(&cards, &got, &opts)).abs() < 1e-6 * learned.score.abs());
        assert!(got.transition.iter().all(|p| p.len() <= 5) && got.transition[..12].iter().all(Vec::is_empty));
        // WATER's 26 transition arcs carry weak random influences besides persistence: from
        // 19,800 pairs of slices the search finds all but a few (6 at this seed).
        let (_, shd) = got.hamming(&Graphs::of(&truth));
        assert!(shd <= 8, "transition SHD {shd}");
    }

    #[test]
    fn structural_em_never_lowers_the_expected_score_and_fits_holed_water_data() {
        let truth = crate::dbn::builders::water(3).unwrap();
        let data = sequences(&truth, 5, 40, 100, 0.2);
        let opts = StructureOptions { max_parents: 5, restarts: 4, ..StructureOptions::default() };
        let learned = learn_dbn_structure(&truth, &data, &opts).unwrap();
        assert!(learned.iterations.len() > 1);
        for (i, (before, after)) in learned.iterations.iter().enumerate() {
            assert!(after >= before, "iteration {i}: {after} < {before}");
        }
        let empty = learn_dbn_structure(&truth, &data, &StructureOptions { max_parents: 0, ..opts }).unwrap();
        assert_eq!(Graphs::of(&empty.dbn).arcs(), (0, 0));
        let true_ll = log_likelihood(&truth, &data).unwrap();
        assert!(
            learned.log_likelihood > empty.log_likelihood + 5000.0,
            "{} vs {}",
            learned.log_likelihood,
            empty.log_likelihood
        );
        assert!(
            learned.log_likelihood > true_ll - 0.01 * true_ll.abs(),
            "{} vs true {true_ll}",
            learned.log_likelihood
        );
    }

    #[test]
    fn bad_data_and_options_are_errors() {
        let truth = planted();
        let data = sequences(&truth, 1, 2, 5, 0.0);
        let err = |d: &[Vec<Slice>], o: &StructureOptions| learn_dbn_structure(&truth, d, o).unwrap_err().to_string();
        let opts = StructureOptions::default();
        assert!(err(&[], &opts).contains("at least one sequence"));
        assert!(err(&[data[0].clone(), vec![]], &opts).contains("no empty ones"));
        assert!(err(&data, &StructureOptions { completions: 0, ..opts }).contains("completion"));
        let mut wide = data.clone();
        wide[1][2].push(Some(0));
        assert!(err(&wide, &opts).contains("sequence 1"), "{}", err(&wide, &opts));
        let mut out_of_range = data;
        out_of_range[0][3][2] = Some(2);
        assert!(err(&out_of_range, &opts).contains("sequence 0"));
    }
}

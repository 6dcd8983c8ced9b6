//! Hidden-variable discovery for 2TBNs: the structure-based search of
//! [`crate::pgm::learn::hidden`] (Elidan, Lotner, Friedman & Koller, NIPS 2000) applied to a
//! slice. A hidden process that drives several variables of a slice leaves them densely
//! linked inside the slice of a 2TBN learned without it: a semi-clique of the intra-slice
//! graph. Each semi-clique is a candidate: a new hidden variable H, one per slice and persistent
//! (H' -> H, since a hidden cause of a temporal process has a past of its own), becomes the only
//! intra-slice parent of the members, which keep their parents in the previous slice; the
//! members' other intra-slice parents become H's. Its cardinality is tried from 2 to 4, its
//! tables fitted by EM ([`super::em`]) from random ones, the structure refined by structural EM
//! ([`super::structure`]), and the candidate kept when it raises the observed data's BIC.

use super::em::{EmOptions, batch_em, log_likelihood, random_cpts};
use super::model::{Dbn, SliceVar, TemporalCpt};
use super::sequences::Slice;
use super::structure::{learn_dbn_structure_from, pseudo_count};
use crate::pgm::learn::hidden::semi_cliques_of;
use crate::pgm::learn::structure::StructureOptions;
use crate::runtime::Result;

/// A hidden variable found: the 2TBN with it (H is the last variable), the members of the
/// semi-clique it explains, and the BICs that decided.
#[derive(Clone, Debug, PartialEq)]
pub struct DiscoveredDbn {
    pub dbn: Dbn,
    pub members: Vec<usize>,
    /// BIC of the observed data without and with H.
    pub bic_without: f64,
    pub bic_with: f64,
}

/// BIC of the observed sequences under `dbn`: their log-likelihood (hidden variables summed
/// out by exact filtering) less `ln N / 2` per free parameter, N being the first slices for
/// the prior's parameters and the later slices for the transition's: the penalty structural
/// EM's BIC puts on the same families.
pub fn observed_bic(dbn: &Dbn, data: &[Vec<Slice>]) -> Result<f64> {
    let cards = dbn.cardinalities();
    let free =
        |cpts: &[TemporalCpt]| -> usize { cpts.iter().zip(&cards).map(|(c, &k)| (k - 1) * c.table.len() / k).sum() };
    let first = data.len() as f64;
    let later = data.iter().map(|s| s.len().saturating_sub(1)).sum::<usize>().max(1) as f64;
    let penalty = 0.5 * (first.ln() * free(&dbn.prior) as f64 + later.ln() * free(&dbn.transition) as f64);
    Ok(log_likelihood(dbn, data)? - penalty)
}

/// The best hidden variable over the semi-cliques of `base`'s intra-slice transition graph
/// (`base` a 2TBN learned from `data` over its own variables), or `None` when no candidate
/// raises the observed-data BIC. Candidates whose H would have more than `opts.max_parents`
/// parents, or would close a cycle in a slice, are skipped.
pub fn discover_hidden_dbn(base: &Dbn, data: &[Vec<Slice>], opts: &StructureOptions) -> Result<Option<DiscoveredDbn>> {
    base.validate()?;
    let bic_without = observed_bic(base, data)?;
    let extended: Vec<Vec<Slice>> =
        data.iter().map(|s| s.iter().map(|x| x.iter().copied().chain([None]).collect()).collect()).collect();
    let intra: Vec<Vec<usize>> = base.transition.iter().map(|c| c.current.clone()).collect();
    let mut best: Option<DiscoveredDbn> = None;
    for members in semi_cliques_of(&intra) {
        for k in 2..=4 {
            let proposal = with_hidden(base, &members, k);
            let parents = proposal.transition.last().map_or(0, |h| h.previous.len() + h.current.len());
            if parents > opts.max_parents || proposal.validate().is_err() {
                break;
            }
            let start = random_cpts(&proposal, opts.seed.wrapping_add(k as u64))?;
            let em = EmOptions { iterations: 50, pseudo_count: pseudo_count(opts), ..EmOptions::default() };
            let fitted = batch_em(&start, &extended, &em)?.dbn;
            let refined = learn_dbn_structure_from(fitted, &extended, opts)?.dbn;
            let bic_with = observed_bic(&refined, &extended)?;
            if bic_with > best.as_ref().map_or(bic_without, |b| b.bic_with) {
                best = Some(DiscoveredDbn { dbn: refined, members: members.clone(), bic_without, bic_with });
            }
        }
    }
    Ok(best)
}

/// `base` with a hidden variable of `k` states (last, persistent) as the only intra-slice
/// parent of `members` in the prior and the transition, whose intra-slice parents outside
/// `members` become H's; tables uniform (EM starts them at random).
fn with_hidden(base: &Dbn, members: &[usize], k: usize) -> Dbn {
    let h = base.variables.len();
    let mut dbn = base.clone();
    let name = (0..).map(|i| format!("Hidden{i}")).find(|n| base.variable_index(n).is_none()).expect("an unused name");
    dbn.variables.push(SliceVar { name, states: (0..k).map(|s| format!("h{s}")).collect(), observed: false });
    let outside = |cpts: &[TemporalCpt]| -> Vec<usize> {
        let mut o: Vec<usize> =
            members.iter().flat_map(|&m| cpts[m].current.iter().copied()).filter(|p| !members.contains(p)).collect();
        o.sort_unstable();
        o.dedup();
        o
    };
    let (prior_outside, transition_outside) = (outside(&base.prior), outside(&base.transition));
    dbn.prior.push(TemporalCpt { previous: Vec::new(), current: prior_outside, table: Vec::new() });
    dbn.transition.push(TemporalCpt { previous: vec![h], current: transition_outside, table: Vec::new() });
    for &m in members {
        dbn.prior[m].current = vec![h];
        dbn.transition[m].current = vec![h];
    }
    let cards = dbn.cardinalities();
    for (v, cpt) in dbn.prior.iter_mut().enumerate().chain(dbn.transition.iter_mut().enumerate()) {
        let rows: usize = cpt.previous.iter().chain(&cpt.current).map(|&p| cards[p]).product();
        cpt.table = vec![1.0 / cards[v] as f64; rows * cards[v]];
    }
    dbn
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::exact::smooth;
    use crate::dbn::structure::learn_dbn_structure;

    /// H (hidden, two states, persistent) drives A, B, C and D in its slice; each also keeps a
    /// little of its own past; E follows D.
    fn planted() -> Dbn {
        let var = |name: &str, observed| SliceVar { name: name.into(), states: vec!["0".into(), "1".into()], observed };
        let cpt = |previous: Vec<usize>, current: Vec<usize>, table: Vec<f64>| TemporalCpt { previous, current, table };
        let child = || cpt(vec![], vec![0], vec![0.9, 0.1, 0.15, 0.85]);
        let echo = |v: usize| cpt(vec![v], vec![0], vec![0.92, 0.08, 0.2, 0.8, 0.75, 0.25, 0.05, 0.95]);
        Dbn {
            name: "planted_hidden".into(),
            variables: vec![
                var("H", false),
                var("A", true),
                var("B", true),
                var("C", true),
                var("D", true),
                var("E", true),
            ],
            prior: vec![
                cpt(vec![], vec![], vec![0.5, 0.5]),
                child(),
                child(),
                child(),
                child(),
                cpt(vec![], vec![4], vec![0.8, 0.2, 0.25, 0.75]),
            ],
            transition: vec![
                cpt(vec![0], vec![], vec![0.93, 0.07, 0.07, 0.93]),
                echo(1),
                echo(2),
                echo(3),
                echo(4),
                cpt(vec![], vec![4], vec![0.8, 0.2, 0.25, 0.75]),
            ],
        }
    }

    /// The planted 2TBN without H: what a learner is given to start from.
    fn without_h(truth: &Dbn) -> Dbn {
        let mut d = truth.clone();
        d.variables.remove(0);
        let uniform = |k: usize| TemporalCpt { previous: vec![], current: vec![], table: vec![1.0 / k as f64; k] };
        d.prior = d.variables.iter().map(|v| uniform(v.states.len())).collect();
        d.transition = d.prior.clone();
        d
    }

    #[test]
    fn a_planted_hidden_process_is_recovered_from_its_children() {
        let truth = planted();
        let full: Vec<Vec<Vec<usize>>> = (0..60u64).map(|i| truth.sample(100 + i, 60).unwrap()).collect();
        let observed: Vec<Vec<Slice>> =
            full.iter().map(|s| s.iter().map(|x| x[1..].iter().map(|&v| Some(v)).collect()).collect()).collect();
        let opts = StructureOptions::default();
        let base = learn_dbn_structure(&without_h(&truth), &observed, &opts).unwrap().dbn;
        let intra: Vec<Vec<usize>> = base.transition.iter().map(|c| c.current.clone()).collect();
        let cliques = semi_cliques_of(&intra);
        assert!(cliques.iter().any(|s| [0, 1, 2].iter().all(|m| s.contains(m))), "{cliques:?} in {intra:?}");
        let found = discover_hidden_dbn(&base, &observed, &opts).unwrap().expect("a hidden process raises the BIC");
        assert!(found.bic_with > found.bic_without, "{} <= {}", found.bic_with, found.bic_without);
        assert!(found.members.len() >= 3, "{:?}", found.members);
        let h = found.dbn.variables.len() - 1;
        assert_eq!(found.dbn.transition[h].previous, vec![h], "H persists");
        // The learned H's most probable state given each whole sequence against the true H,
        // up to a renaming of the states.
        let k = found.dbn.variables[h].states.len();
        let mut agree = vec![vec![0usize; k]; 2];
        for (x, o) in full.iter().zip(&observed) {
            let ev: Vec<Slice> = o.iter().map(|s| s.iter().copied().chain([None]).collect()).collect();
            let sm = smooth(&found.dbn, &ev).unwrap();
            for (slice, m) in x.iter().zip(&sm.marginals) {
                let m = &m[h];
                let map = (0..k).max_by(|&a, &b| m[a].total_cmp(&m[b])).unwrap();
                agree[slice[0]][map] += 1;
            }
        }
        let pairs = (0..k).flat_map(|a| (0..k).filter(move |&b| b != a).map(move |b| (a, b)));
        let matched = pairs.map(|(a, b)| agree[0][a] + agree[1][b]).max().unwrap();
        let accuracy = matched as f64 / (60.0 * 60.0);
        // Mutual information (bits) of the true H and the learned one's most probable state,
        // against the true H's entropy.
        let total = (60 * 60) as f64;
        let p = |c: usize| c as f64 / total;
        let row: Vec<f64> = agree.iter().map(|r| p(r.iter().sum())).collect();
        let col: Vec<f64> = (0..k).map(|b| p(agree[0][b] + agree[1][b])).collect();
        let mi: f64 = (0..2)
            .flat_map(|a| (0..k).map(move |b| (a, b)))
            .filter(|&(a, b)| agree[a][b] > 0)
            .map(|(a, b)| p(agree[a][b]) * (p(agree[a][b]) / (row[a] * col[b])).log2())
            .sum();
        let entropy: f64 = row.iter().filter(|&&q| q > 0.0).map(|q| -q * q.log2()).sum();
        eprintln!("recovered hidden variable: {k} states, accuracy {accuracy:.3}, MI {mi:.3} of {entropy:.3} bits");
        assert!(accuracy > 0.9, "the learned H matches the true one in {accuracy} of the slices ({agree:?})");
        assert!(mi > 0.6 * entropy, "MI {mi} bits of the true H's {entropy}");
    }

    #[test]
    fn no_hidden_variable_is_kept_where_there_is_no_common_cause() {
        // Independent persistent chains: no intra-slice links, so no semi-clique.
        let truth = planted();
        let mut chains = without_h(&truth);
        for (v, c) in chains.transition.iter_mut().enumerate() {
            *c = TemporalCpt { previous: vec![v], current: vec![], table: vec![0.85, 0.15, 0.2, 0.8] };
        }
        let data: Vec<Vec<Slice>> = (0..30u64)
            .map(|i| chains.sample(i, 40).unwrap().into_iter().map(|x| x.into_iter().map(Some).collect()).collect())
            .collect();
        let opts = StructureOptions::default();
        let base = learn_dbn_structure(&chains, &data, &opts).unwrap().dbn;
        assert!(discover_hidden_dbn(&base, &data, &opts).unwrap().is_none());
    }
}

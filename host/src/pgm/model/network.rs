//! Discrete Bayesian networks as the readers produce them and inference consumes them.

use crate::pgm::model::factor::Factor;
use crate::pgm::model::factor::row_of;
use crate::runtime::{Result, invalid};

/// How far a CPT row's sum may stray from 1: the published tables are rounded to a few digits.
pub const ROW_SUM_TOLERANCE: f64 = 1e-6;

/// A discrete variable and the names of its states, in the order its tables use.
#[derive(Clone, Debug, PartialEq)]
pub struct Variable {
    pub name: String,
    pub states: Vec<String>,
}

impl Variable {
    pub fn state_index(&self, state: &str) -> Option<usize> {
        self.states.iter().position(|s| s == state)
    }
}

/// `P(child | parents)`, with variables as indices into [`BayesNet::variables`].
///
/// `table` is row-major over `(parents.., child)` with the child fastest, so each run of
/// `states(child)` entries is one distribution and the first parent varies slowest: the
/// layout of [`Factor`] over `parents ++ [child]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Cpt {
    pub child: usize,
    pub parents: Vec<usize>,
    pub table: Vec<f64>,
}

/// A discrete Bayesian network. The readers guarantee that `cpts[i].child == i` (one CPT per
/// variable, in variable order), that every row is a distribution, and that the graph is
/// acyclic; the fields are public, so inference and the writers check [`BayesNet::validate`]
/// rather than trust a network built by hand.
#[derive(Clone, Debug, PartialEq)]
pub struct BayesNet {
    pub name: String,
    pub variables: Vec<Variable>,
    pub cpts: Vec<Cpt>,
}

impl BayesNet {
    pub fn variable_index(&self, name: &str) -> Option<usize> {
        self.variables.iter().position(|v| v.name == name)
    }

    /// Checks the invariants documented on [`BayesNet`]; the error names the first one broken.
    pub fn validate(&self) -> Result<()> {
        let n = self.variables.len();
        if self.cpts.len() != n {
            return Err(invalid(format!("network has {n} variables but {} CPTs", self.cpts.len())));
        }
        let mut names = std::collections::HashSet::with_capacity(n);
        for v in &self.variables {
            if !names.insert(v.name.as_str()) {
                return Err(invalid(format!("two variables are named {}", v.name)));
            }
            if v.states.is_empty() || (0..v.states.len()).any(|j| v.states[..j].contains(&v.states[j])) {
                return Err(invalid(format!("variable {} has no states or a repeated state", v.name)));
            }
        }
        let cards = self.cardinalities();
        for (i, cpt) in self.cpts.iter().enumerate() {
            let name = &self.variables[i].name;
            if cpt.child != i {
                return Err(invalid(format!("CPT {i} (of {name}) names child {}", cpt.child)));
            }
            for (j, &p) in cpt.parents.iter().enumerate() {
                if p >= n || p == i || cpt.parents[..j].contains(&p) {
                    return Err(invalid(format!("CPT of {name}: parent {p} is out of range, repeated or the child")));
                }
            }
            let rows: usize = cpt.parents.iter().map(|&p| cards[p]).product();
            if cpt.table.len() != rows * cards[i] {
                return Err(invalid(format!(
                    "CPT of {name} has {} entries, expected {}",
                    cpt.table.len(),
                    rows * cards[i]
                )));
            }
            for row in cpt.table.chunks_exact(cards[i]) {
                let sum: f64 = row.iter().sum();
                if row.iter().any(|p| !(p.is_finite() && *p >= 0.0)) || (sum - 1.0).abs() > ROW_SUM_TOLERANCE {
                    return Err(invalid(format!("CPT of {name} has a row {row:?} that is not a distribution")));
                }
            }
        }
        match self.find_cycle() {
            Some(cycle) => {
                let names: Vec<&str> = cycle.iter().map(|&v| self.variables[v].name.as_str()).collect();
                Err(invalid(format!("the graph has a cycle through {}", names.join(", "))))
            }
            None => Ok(()),
        }
    }

    pub fn cardinalities(&self) -> Vec<usize> {
        self.variables.iter().map(|v| v.states.len()).collect()
    }

    /// Each CPT as a factor over `parents ++ [child]` (the tables already have that layout).
    pub fn factors(&self) -> Result<Vec<Factor>> {
        let cards = self.cardinalities();
        self.cpts
            .iter()
            .map(|cpt| {
                let vars: Vec<usize> = cpt.parents.iter().copied().chain([cpt.child]).collect();
                let scope = vars.iter().map(|&v| cards[v]).collect();
                Factor::from_values(vars, scope, &cpt.table)
            })
            .collect()
    }

    /// `cases` joint states drawn from the network by forward sampling (parents before
    /// children), one state index per variable. The uniforms come from Philox keyed by `seed`
    /// (stream 0, counter = case, one draw per variable), so a seed gives the same cases on
    /// every machine. Errors on a network that fails [`BayesNet::validate`].
    pub fn sample(&self, seed: u64, cases: usize) -> Result<Vec<Vec<usize>>> {
        use bel_kernels::philox;
        self.validate()?;
        let cards = self.cardinalities();
        let order = self.topological_order();
        let key = philox::key(seed);
        Ok((0..cases as u64)
            .map(|case| {
                let mut x = vec![0; cards.len()];
                for &v in &order {
                    let cpt = &self.cpts[v];
                    let row = row_of(&cpt.parents, &cards, &x);
                    let u = f64::from(philox::draw(key, 0, philox::counter_words(case), v as u32)[0]) / 4294967296.0;
                    x[v] = draw(&cpt.table[row * cards[v]..(row + 1) * cards[v]], u);
                }
                x
            })
            .collect())
    }

    /// Every variable after its parents. Call on a validated (acyclic) network.
    pub(crate) fn topological_order(&self) -> Vec<usize> {
        let n = self.variables.len();
        let mut order = Vec::with_capacity(n);
        let mut placed = vec![false; n];
        while order.len() < n {
            let before = order.len();
            for cpt in &self.cpts {
                if !placed[cpt.child] && cpt.parents.iter().all(|&p| placed[p]) {
                    placed[cpt.child] = true;
                    order.push(cpt.child);
                }
            }
            if order.len() == before {
                break;
            }
        }
        order
    }

    /// A directed cycle as a list of variables, each a parent of the next and the last a parent
    /// of the first, or `None` when the graph is acyclic.
    pub fn find_cycle(&self) -> Option<Vec<usize>> {
        let n = self.variables.len();
        let mut children = vec![Vec::new(); n];
        let mut missing_parents = vec![0; n];
        for cpt in &self.cpts {
            missing_parents[cpt.child] += cpt.parents.len();
            for &p in &cpt.parents {
                children[p].push(cpt.child);
            }
        }
        // Kahn's algorithm: whatever is never freed of its parents lies on or below a cycle.
        let mut ready: Vec<usize> = (0..n).filter(|&v| missing_parents[v] == 0).collect();
        while let Some(v) = ready.pop() {
            for &c in &children[v] {
                missing_parents[c] -= 1;
                if missing_parents[c] == 0 {
                    ready.push(c);
                }
            }
        }
        let start = (0..n).find(|&v| missing_parents[v] > 0)?;
        // Walking up through parents that are still blocked must revisit a variable.
        let parents_of = |v: usize| self.cpts.iter().filter(move |c| c.child == v).flat_map(|c| c.parents.iter());
        let mut path = vec![start];
        loop {
            let last = *path.last()?;
            let &next = parents_of(last).find(|&&p| missing_parents[p] > 0)?;
            if let Some(i) = path.iter().position(|&v| v == next) {
                let mut cycle = path.split_off(i);
                cycle.reverse();
                return Some(cycle);
            }
            path.push(next);
        }
    }
}

/// The state a uniform `u` in [0, 1) picks from a distribution by its cumulative sums.
/// Rounding can leave the total a hair under `u`: then the last state.
pub(crate) fn draw(probs: &[f64], u: f64) -> usize {
    let mut acc = 0.0;
    probs
        .iter()
        .position(|&p| {
            acc += p;
            u < acc
        })
        .unwrap_or(probs.len().saturating_sub(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain() -> BayesNet {
        let var = |name: &str| Variable { name: name.into(), states: vec!["x".into(), "y".into()] };
        BayesNet {
            name: "chain".into(),
            variables: vec![var("A"), var("B")],
            cpts: vec![
                Cpt { child: 0, parents: vec![], table: vec![0.3, 0.7] },
                Cpt { child: 1, parents: vec![0], table: vec![0.9, 0.1, 0.2, 0.8] },
            ],
        }
    }

    #[test]
    fn validate_accepts_a_network_and_names_each_broken_invariant() {
        assert!(chain().validate().is_ok());
        type Break = fn(&mut BayesNet);
        let broken: [(Break, &str); 7] = [
            (|n| n.cpts[1].table[0] = 0.5, "CPT of B has a row [0.5, 0.1]"),
            (
                |n| {
                    n.cpts[1].table.pop();
                },
                "CPT of B has 3 entries, expected 4",
            ),
            (|n| n.cpts[1].parents = vec![5], "CPT of B: parent 5 is out of range"),
            (|n| n.cpts.swap(0, 1), "CPT 0 (of A) names child 1"),
            (|n| n.variables[1].name = "A".into(), "two variables are named A"),
            (|n| n.variables[0].states[1] = "x".into(), "variable A has no states or a repeated state"),
            (|n| n.cpts[0] = Cpt { child: 0, parents: vec![1], table: vec![0.5; 4] }, "the graph has a cycle through"),
        ];
        for (breaks, want) in broken {
            let mut net = chain();
            breaks(&mut net);
            let got = net.validate().unwrap_err().to_string();
            assert!(got.contains(want), "expected {want:?} in {got:?}");
        }
    }

    #[test]
    fn find_cycle_lists_the_cycle_in_edge_order() {
        let mut net = chain();
        net.cpts[0] = Cpt { child: 0, parents: vec![1], table: vec![0.5; 4] };
        let cycle = net.find_cycle().unwrap();
        assert_eq!(cycle.len(), 2);
        assert!(net.cpts[cycle[1]].parents.contains(&cycle[0]) && net.cpts[cycle[0]].parents.contains(&cycle[1]));
        assert_eq!(chain().find_cycle(), None);
    }
}

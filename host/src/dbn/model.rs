//! Two-slice temporal networks (2TBNs): one slice's variables, the prior slice's CPTs and the
//! transition CPTs that tie slice `t` to slice `t - 1`. Unrolled, they define a Bayesian network
//! over any number of slices, which is how the tests check the filters.

use crate::pgm::model::network::{BayesNet, Cpt, ROW_SUM_TOLERANCE, Variable};
use crate::runtime::{Result, invalid, limits};

/// A variable of one slice. `observed` marks the sensors: [`Dbn::observations`] keeps their
/// values and hides the rest, and the filters report the hidden ones.
#[derive(Clone, Debug, PartialEq)]
pub struct SliceVar {
    pub name: String,
    pub states: Vec<String>,
    pub observed: bool,
}

/// `P(child | previous.., current..)`. `previous` are variables of slice `t - 1` and `current`
/// of slice `t`, both as indices into [`Dbn::variables`]. `table` is row-major over
/// `(previous.., current.., child)` with the child fastest, the layout of a
/// [`crate::pgm::Factor`] over the parents and then the child, so each run of `states(child)`
/// numbers is one distribution.
#[derive(Clone, Debug, PartialEq)]
pub struct TemporalCpt {
    pub previous: Vec<usize>,
    pub current: Vec<usize>,
    pub table: Vec<f64>,
}

/// A 2TBN. `prior[v]` is variable `v`'s CPT in slice 0 (no `previous` parents) and
/// `transition[v]` its CPT in every later slice. The fields are public so that builders and
/// readers can fill them; the filters call [`Dbn::validate`] rather than trust them.
#[derive(Clone, Debug, PartialEq)]
pub struct Dbn {
    pub name: String,
    pub variables: Vec<SliceVar>,
    pub prior: Vec<TemporalCpt>,
    pub transition: Vec<TemporalCpt>,
}

impl Dbn {
    pub fn variable_index(&self, name: &str) -> Option<usize> {
        self.variables.iter().position(|v| v.name == name)
    }

    pub fn cardinalities(&self) -> Vec<usize> {
        self.variables.iter().map(|v| v.states.len()).collect()
    }

    /// The interface: variables of a slice with a child in the next slice, ascending. Their
    /// joint d-separates the past from the future, so it is all a filter has to carry.
    pub fn interface(&self) -> Vec<usize> {
        let mut used = vec![false; self.variables.len()];
        for cpt in &self.transition {
            for &p in &cpt.previous {
                if let Some(u) = used.get_mut(p) {
                    *u = true;
                }
            }
        }
        (0..used.len()).filter(|&v| used[v]).collect()
    }

    /// Checks names, states, parent indices, table sizes, that every row is a distribution,
    /// that the prior has no `previous` parents and that each slice's intra-slice graph (prior
    /// and transition separately) is acyclic. The error names the variable and what is wrong.
    pub fn validate(&self) -> Result<()> {
        let n = self.variables.len();
        if n == 0 {
            return Err(invalid(format!("DBN {}: it has no variables", self.name)));
        }
        for (i, v) in self.variables.iter().enumerate() {
            if self.variables[..i].iter().any(|u| u.name == v.name) {
                return Err(invalid(format!("DBN {}: two variables are named {}", self.name, v.name)));
            }
            if v.states.is_empty() || (0..v.states.len()).any(|j| v.states[..j].contains(&v.states[j])) {
                return Err(invalid(format!(
                    "DBN {}: variable {} has no states or a repeated state",
                    self.name, v.name
                )));
            }
        }
        for (part, cpts) in [("prior", &self.prior), ("transition", &self.transition)] {
            if cpts.len() != n {
                return Err(invalid(format!("DBN {}: {n} variables but {} {part} CPTs", self.name, cpts.len())));
            }
            let cards = self.cardinalities();
            for (v, cpt) in cpts.iter().enumerate() {
                let name = &self.variables[v].name;
                let what = format!("DBN {}: {part} CPT of {name}", self.name);
                if part == "prior" && !cpt.previous.is_empty() {
                    return Err(invalid(format!("{what} has parents in a previous slice, but slice 0 has none")));
                }
                for (list, lag) in [(&cpt.previous, "previous"), (&cpt.current, "current")] {
                    for (j, &p) in list.iter().enumerate() {
                        if p >= n || list[..j].contains(&p) || (lag == "current" && p == v) {
                            return Err(invalid(format!(
                                "{what}: {lag}-slice parent {p} is out of range, repeated or the child"
                            )));
                        }
                    }
                }
                let rows: usize = cpt.previous.iter().chain(&cpt.current).map(|&p| cards[p]).product();
                if cpt.table.len() != rows * cards[v] {
                    return Err(invalid(format!(
                        "{what} has {} entries, expected {}",
                        cpt.table.len(),
                        rows * cards[v]
                    )));
                }
                for row in cpt.table.chunks_exact(cards[v]) {
                    let sum: f64 = row.iter().sum();
                    if row.iter().any(|p| !(p.is_finite() && *p >= 0.0)) || (sum - 1.0).abs() > ROW_SUM_TOLERANCE {
                        return Err(invalid(format!("{what} has a row {row:?} that is not a distribution")));
                    }
                }
            }
            if let Some(v) = first_on_cycle(cpts) {
                return Err(invalid(format!(
                    "DBN {}: the {part} slice's intra-slice graph has a cycle through {}",
                    self.name, self.variables[v].name
                )));
            }
        }
        Ok(())
    }

    /// The slice's variables with every parent before its child, for the given CPTs.
    pub(crate) fn topological_order(cpts: &[TemporalCpt]) -> Vec<usize> {
        let n = cpts.len();
        let mut order = Vec::with_capacity(n);
        let mut placed = vec![false; n];
        let mut progress = true;
        while order.len() < n && progress {
            progress = false;
            for (v, cpt) in cpts.iter().enumerate() {
                if !placed[v] && cpt.current.iter().all(|&p| placed[p]) {
                    placed[v] = true;
                    order.push(v);
                    progress = true;
                }
            }
        }
        order
    }

    /// `steps` slices drawn by forward sampling, every variable's state per slice. The uniforms
    /// come from Philox keyed by `seed` (stream 0, counter = slice, one draw per variable), as in
    /// [`BayesNet::sample`], so a seed gives the same trajectory on every machine. Errors on a
    /// network that fails [`Dbn::validate`] and on more steps than [`limits::STEPS`] allows;
    /// [`Dbn::sample_each`] draws the same slices one at a time, without keeping them.
    pub fn sample(&self, seed: u64, steps: usize) -> Result<Vec<Vec<usize>>> {
        limits::STEPS.check_usize(steps, &format!("sampling {}", self.name))?;
        let mut out = Vec::with_capacity(steps);
        self.sample_each(seed, steps, |x| {
            out.push(x.to_vec());
            Ok(())
        })?;
        Ok(out)
    }

    /// The slices of [`Dbn::sample`] handed to `each` in order as they are drawn, so that
    /// memory stays flat however many there are; `each`'s error stops the sampling.
    pub fn sample_each(&self, seed: u64, steps: usize, mut each: impl FnMut(&[usize]) -> Result<()>) -> Result<()> {
        use bel_kernels::philox;
        self.validate()?;
        limits::STEPS.check_usize(steps, &format!("sampling {}", self.name))?;
        let cards = self.cardinalities();
        let key = philox::key(seed);
        let orders = [Self::topological_order(&self.prior), Self::topological_order(&self.transition)];
        let mut prev: Vec<usize> = Vec::new();
        let mut x = vec![0; cards.len()];
        for t in 0..steps {
            let (cpts, order) = if t == 0 { (&self.prior, &orders[0]) } else { (&self.transition, &orders[1]) };
            for &v in order {
                let cpt = &cpts[v];
                let row = cpt.previous.iter().fold(0, |r, &p| r * cards[p] + prev.get(p).copied().unwrap_or(0));
                let row = cpt.current.iter().fold(row, |r, &p| r * cards[p] + x[p]);
                let u = f64::from(philox::draw(key, 0, philox::counter_words(t as u64), v as u32)[0]) / 4294967296.0;
                let probs = &cpt.table[row * cards[v]..(row + 1) * cards[v]];
                let mut acc = 0.0;
                // Rounding can leave the row's total a hair under u: then the last state.
                x[v] = probs
                    .iter()
                    .position(|&p| {
                        acc += p;
                        u < acc
                    })
                    .unwrap_or(cards[v] - 1);
            }
            each(&x)?;
            std::mem::swap(&mut prev, &mut x);
            x.resize(cards.len(), 0);
        }
        Ok(())
    }

    /// What a filter sees of a sampled trajectory: the observed variables' states, `None` for
    /// the hidden ones.
    pub fn observations(&self, trajectory: &[Vec<usize>]) -> Vec<Vec<Option<usize>>> {
        trajectory
            .iter()
            .map(|x| x.iter().zip(&self.variables).map(|(&s, v)| v.observed.then_some(s)).collect())
            .collect()
    }

    /// Checks one observation sequence against the network: one entry per variable per slice,
    /// states in range. Returns the number of slices.
    pub fn check_observations(&self, observations: &[Vec<Option<usize>>]) -> Result<usize> {
        let cards = self.cardinalities();
        for (t, obs) in observations.iter().enumerate() {
            if obs.len() != cards.len() {
                return Err(invalid(format!(
                    "observation {t} has {} entries for the {} variables of a slice",
                    obs.len(),
                    cards.len()
                )));
            }
            for (v, s) in obs.iter().enumerate() {
                if let Some(s) = *s
                    && s >= cards[v]
                {
                    return Err(invalid(format!(
                        "observation {t}: state {s} of {} which has {} states",
                        self.variables[v].name, cards[v]
                    )));
                }
            }
        }
        Ok(observations.len())
    }

    /// The network unrolled over `slices` slices, variable `v` of slice `t` at index
    /// `t * n + v` and named `name_t`: the reference the filters are tested against.
    pub fn unroll(&self, slices: usize) -> Result<BayesNet> {
        self.validate()?;
        let n = self.variables.len();
        let mut variables = Vec::with_capacity(n * slices);
        let mut cpts = Vec::with_capacity(n * slices);
        for t in 0..slices {
            for (v, var) in self.variables.iter().enumerate() {
                variables.push(Variable { name: format!("{}_{t}", var.name), states: var.states.clone() });
                let cpt = if t == 0 { &self.prior[v] } else { &self.transition[v] };
                let parents = cpt
                    .previous
                    .iter()
                    .map(|&p| (t - 1) * n + p)
                    .chain(cpt.current.iter().map(|&p| t * n + p))
                    .collect();
                cpts.push(Cpt { child: t * n + v, parents, table: cpt.table.clone() });
            }
        }
        let net = BayesNet { name: format!("{}_unrolled_{slices}", self.name), variables, cpts };
        net.validate()?;
        Ok(net)
    }
}

/// A variable on a cycle of `current` parents, if there is one (Kahn's algorithm).
pub(crate) fn first_on_cycle(cpts: &[TemporalCpt]) -> Option<usize> {
    let n = cpts.len();
    let placed = Dbn::topological_order(cpts);
    if placed.len() == n {
        return None;
    }
    (0..n).find(|v| !placed.contains(v))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Rain with an umbrella sensor: the textbook HMM as a 2TBN.
    pub fn umbrella() -> Dbn {
        let states = || vec!["no".to_string(), "yes".to_string()];
        Dbn {
            name: "umbrella".into(),
            variables: vec![
                SliceVar { name: "Rain".into(), states: states(), observed: false },
                SliceVar { name: "Umbrella".into(), states: states(), observed: true },
            ],
            prior: vec![
                TemporalCpt { previous: vec![], current: vec![], table: vec![0.5, 0.5] },
                TemporalCpt { previous: vec![], current: vec![0], table: vec![0.8, 0.2, 0.1, 0.9] },
            ],
            transition: vec![
                TemporalCpt { previous: vec![0], current: vec![], table: vec![0.7, 0.3, 0.3, 0.7] },
                TemporalCpt { previous: vec![], current: vec![0], table: vec![0.8, 0.2, 0.1, 0.9] },
            ],
        }
    }

    #[test]
    fn validate_names_each_broken_invariant() {
        assert!(umbrella().validate().is_ok());
        type Break = fn(&mut Dbn);
        let broken: [(Break, &str); 5] = [
            (|d| d.transition[0].table[0] = 0.5, "transition CPT of Rain has a row [0.5, 0.3]"),
            (|d| d.prior[1].previous = vec![0], "prior CPT of Umbrella has parents in a previous slice"),
            (|d| d.transition[1].current = vec![1], "current-slice parent 1 is out of range, repeated or the child"),
            (
                |d| d.transition[0] = TemporalCpt { previous: vec![], current: vec![1], table: vec![0.5; 4] },
                "transition slice's intra-slice graph has a cycle",
            ),
            (|d| d.transition[0].table.push(0.0), "has 5 entries, expected 4"),
        ];
        for (breaks, want) in broken {
            let mut d = umbrella();
            breaks(&mut d);
            let got = d.validate().unwrap_err().to_string();
            assert!(got.contains(want), "expected {want:?} in {got:?}");
        }
    }

    #[test]
    fn sample_is_reproducible_and_follows_the_transition_frequencies() {
        let d = umbrella();
        let a = d.sample(7, 20000).unwrap();
        assert_eq!(a, d.sample(7, 20000).unwrap());
        assert_ne!(a, d.sample(8, 20000).unwrap());
        // P(Rain_t = yes | Rain_{t-1} = yes) = 0.7 and P(Umbrella = yes | Rain = no) = 0.2.
        let stay = a.windows(2).filter(|w| w[0][0] == 1 && w[1][0] == 1).count() as f64;
        let rainy = a[..a.len() - 1].iter().filter(|x| x[0] == 1).count() as f64;
        assert!((stay / rainy - 0.7).abs() < 0.02, "{}", stay / rainy);
        let dry = a.iter().filter(|x| x[0] == 0).count() as f64;
        let false_alarm = a.iter().filter(|x| x[0] == 0 && x[1] == 1).count() as f64;
        assert!((false_alarm / dry - 0.2).abs() < 0.02, "{}", false_alarm / dry);
        let obs = d.observations(&a[..3]);
        assert!(obs.iter().all(|o| o[0].is_none() && o[1].is_some()));
        assert_eq!(d.interface(), vec![0]);
    }

    #[test]
    fn unroll_links_slices() {
        let net = umbrella().unroll(3).unwrap();
        assert_eq!(net.variables.len(), 6);
        assert_eq!(net.variables[4].name, "Rain_2");
        assert_eq!(net.cpts[4].parents, vec![2]);
        assert_eq!(net.cpts[5].parents, vec![4]);
    }
}

//! Hybrid two-slice temporal networks: a discrete 2TBN ([`Dbn`]: modes, faults with
//! persistence arcs, discrete sensors) plus conditional linear-Gaussian continuous variables
//! whose parents are discrete variables of their slice and continuous variables of the previous
//! and the current slice. Read and written as the DBN JSON with a `continuous` section
//! ([`crate::dbn::json::parse_hybrid`]). A regression may add a nonlinear term `f(parents)`
//! (an expression, [`crate::pgm::model::expression`]), which the filters take through the
//! quadrature of the hybrid approximations. The 2TBN's discrete variables have no continuous
//! parents; a discrete sensor of continuous variables is a [`SoftmaxSensor`], a leaf of its
//! slice whose reading the filters take by quadrature. A slice's discrete evidence holds the
//! 2TBN's variables, then the softmax sensors ([`HybridDbn::evidence_cardinalities`]).

use crate::dbn::model::{Dbn, TemporalCpt, first_on_cycle};
use crate::pgm::model::augmented::{AugmentedClg, Softmax, SoftmaxNode};
use crate::pgm::model::clg::{ClgNet, ContinuousNode, LinearGaussian};
use crate::pgm::model::expression::Expr;
use crate::pgm::model::factor::row_of;
use crate::quadrature::softmax_log_prob;
use crate::runtime::{Result, invalid};

/// One slice's evidence: a state or `None` per discrete variable (the 2TBN's, then the
/// softmax sensors'), a value or `None` per continuous one.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HybridSlice {
    pub discrete: Vec<Option<usize>>,
    pub continuous: Vec<Option<f64>>,
}

/// `x = intercept + coefficients . (previous.., current..) + f(previous.., current..) +
/// N(0, variance)`, one regression per joint state of `discrete` (the first parent slowest),
/// the nonlinear term `f` absent unless `nonlinear` gives one for that row.
#[derive(Clone, Debug, PartialEq)]
pub struct GaussianCpd {
    /// Discrete parents in the same slice, indices into the discrete part's variables.
    pub discrete: Vec<usize>,
    /// Continuous parents in slice `t - 1` (none in the prior), indices into
    /// [`HybridDbn::continuous`]; a variable may name itself.
    pub previous: Vec<usize>,
    /// Continuous parents in slice `t`.
    pub current: Vec<usize>,
    /// Coefficients over `previous` then `current`.
    pub table: Vec<LinearGaussian>,
    /// Empty, or one entry per row of `table`: the row's nonlinear term, an expression whose
    /// parents are `previous` then `current` (named `prev_NAME` and `NAME` in the file).
    pub nonlinear: Vec<Option<Expr>>,
}

impl GaussianCpd {
    /// Row `row`'s nonlinear term, if it has one.
    pub fn nonlinear_term(&self, row: usize) -> Option<&Expr> {
        self.nonlinear.get(row).and_then(Option::as_ref)
    }

    /// The row of `table` for the slice's discrete states `d` (indexed by variable; `cards`
    /// their cardinalities), the first discrete parent slowest.
    pub fn row(&self, cards: &[usize], d: &[usize]) -> usize {
        row_of(&self.discrete, cards, d)
    }

    /// Its parents' values, `previous` (from the previous slice's values `prev`) then
    /// `current` (from this slice's `current`).
    pub fn parent_values(&self, prev: &[f64], current: &[f64]) -> Vec<f64> {
        self.previous.iter().map(|&p| prev[p]).chain(self.current.iter().map(|&p| current[p])).collect()
    }

    /// Row `row`'s mean at parent values `parents` ([`Self::parent_values`]), its nonlinear
    /// term included.
    pub fn mean(&self, row: usize, parents: &[f64]) -> f64 {
        let lg = &self.table[row];
        lg.intercept
            + parents.iter().zip(&lg.coefficients).map(|(v, a)| a * v).sum::<f64>()
            + self.nonlinear_term(row).map_or(0.0, |f| f.eval(parents))
    }

    /// The names its nonlinear terms give the parents: `prev_NAME` for a previous-slice one.
    pub fn parent_names(&self, continuous: &[ContinuousVar]) -> Vec<String> {
        let prev = self.previous.iter().map(|&p| format!("prev_{}", continuous[p].name));
        prev.chain(self.current.iter().map(|&p| continuous[p].name.clone())).collect()
    }
}

/// A continuous variable of one slice; `observed` marks a sensor.
#[derive(Clone, Debug, PartialEq)]
pub struct ContinuousVar {
    pub name: String,
    pub observed: bool,
    /// The CPD in slice 0.
    pub prior: GaussianCpd,
    /// The CPD in every later slice.
    pub transition: GaussianCpd,
}

impl ContinuousVar {
    /// The CPD of a later slice when `transition`, else of slice 0.
    pub fn cpd(&self, transition: bool) -> &GaussianCpd {
        if transition { &self.transition } else { &self.prior }
    }
}

/// A discrete sensor of continuous variables, the augmented CLG network's softmax node in a
/// slice: `P(S = k | x) = softmax_k(W x + b)` over continuous parents of its slice, `W` and
/// `b` chosen by the slice's discrete parents (a float switch on a level, an over-temperature
/// alarm). It is a leaf, a parent of nothing, and the same CPD in every slice, so it is only
/// ever evidence: a slice that observes it tilts each hypothesis' Gaussian by quadrature (the
/// filters' one approximation beyond collapsing), and one that does not is unchanged by it.
#[derive(Clone, Debug, PartialEq)]
pub struct SoftmaxSensor {
    pub name: String,
    pub states: Vec<String>,
    /// Discrete parents in the same slice, indices into the discrete part's variables.
    pub discrete: Vec<usize>,
    /// Continuous parents in the same slice, indices into [`HybridDbn::continuous`].
    pub continuous: Vec<usize>,
    /// One per joint state of `discrete`, the first slowest: weights `states x continuous`.
    pub table: Vec<Softmax>,
}

impl SoftmaxSensor {
    /// The row of `table` for the slice's discrete states `d`.
    pub fn row(&self, cards: &[usize], d: &[usize]) -> usize {
        row_of(&self.discrete, cards, d)
    }

    /// `ln P(S = class | parents = x)` under row `row`.
    pub fn log_prob(&self, row: usize, class: usize, x: &[f64]) -> f64 {
        let t = &self.table[row];
        softmax_log_prob(&t.weights, &t.bias, class, x)
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct HybridDbn {
    pub discrete: Dbn,
    pub continuous: Vec<ContinuousVar>,
    /// Discrete sensors of continuous variables; their evidence follows the 2TBN's.
    pub softmax: Vec<SoftmaxSensor>,
}

impl HybridDbn {
    pub fn continuous_index(&self, name: &str) -> Option<usize> {
        self.continuous.iter().position(|c| c.name == name)
    }

    /// The cardinalities of a slice's discrete evidence entries: the 2TBN's variables, then
    /// the softmax sensors.
    pub fn evidence_cardinalities(&self) -> Vec<usize> {
        let mut cards = self.discrete.cardinalities();
        cards.extend(self.softmax.iter().map(|s| s.states.len()));
        cards
    }

    /// Discrete evidence entry `v`'s name, states and whether it is a sensor.
    pub fn evidence_entry(&self, v: usize) -> (&str, &[String], bool) {
        match self.discrete.variables.get(v) {
            Some(var) => (&var.name, &var.states, var.observed),
            None => {
                let s = &self.softmax[v - self.discrete.variables.len()];
                (&s.name, &s.states, true)
            }
        }
    }

    /// The discrete evidence entry called `name`.
    pub fn evidence_index(&self, name: &str) -> Option<usize> {
        let nd = self.discrete.variables.len();
        self.discrete.variable_index(name).or_else(|| self.softmax.iter().position(|s| s.name == name).map(|s| nd + s))
    }

    /// The discrete part's checks, then each continuous variable's: a name no other variable
    /// has; parents in range and not repeated, no `previous` parent in the prior, a variable
    /// not its own current parent; one regression per discrete parent state with one finite
    /// coefficient per continuous parent, a finite intercept and a finite variance `>= 0`;
    /// and each slice's graph of current continuous parents acyclic. Errors name the variable.
    pub fn validate(&self) -> Result<()> {
        self.discrete.validate()?;
        let cards = self.discrete.cardinalities();
        let nc = self.continuous.len();
        for (i, c) in self.continuous.iter().enumerate() {
            if self.discrete.variable_index(&c.name).is_some() || self.continuous[..i].iter().any(|o| o.name == c.name)
            {
                return Err(invalid(format!("continuous variable {}: the name is taken", c.name)));
            }
            for (which, cpd) in [("prior", &c.prior), ("transition", &c.transition)] {
                let bad = |what: String| invalid(format!("continuous variable {}: {which}: {what}", c.name));
                let repeated = |v: &[usize]| v.iter().enumerate().any(|(j, p)| v[..j].contains(p));
                if cpd.discrete.iter().any(|&d| d >= cards.len()) || repeated(&cpd.discrete) {
                    return Err(bad(format!("discrete parents {:?} out of range or repeated", cpd.discrete)));
                }
                if which == "prior" && !cpd.previous.is_empty() {
                    return Err(bad("slice 0 has no previous slice to take parents from".into()));
                }
                if cpd.previous.iter().any(|&p| p >= nc) || repeated(&cpd.previous) {
                    return Err(bad(format!("previous parents {:?} out of range or repeated", cpd.previous)));
                }
                if cpd.current.iter().any(|&p| p >= nc || p == i) || repeated(&cpd.current) {
                    return Err(bad(format!(
                        "current parents {:?} out of range, repeated or the variable itself",
                        cpd.current
                    )));
                }
                let rows: usize = cpd.discrete.iter().map(|&d| cards[d]).product();
                if cpd.table.len() != rows {
                    return Err(bad(format!("{} regressions for {rows} discrete parent states", cpd.table.len())));
                }
                if !(cpd.nonlinear.is_empty() || cpd.nonlinear.len() == rows) {
                    return Err(bad(format!("{} nonlinear terms for {rows} regressions", cpd.nonlinear.len())));
                }
                let k = cpd.previous.len() + cpd.current.len();
                for (r, lg) in cpd.table.iter().enumerate() {
                    if lg.coefficients.len() != k {
                        return Err(bad(format!(
                            "regression {r} has {} coefficients for {k} continuous parents",
                            lg.coefficients.len()
                        )));
                    }
                    if !(lg.intercept.is_finite() && lg.coefficients.iter().all(|v| v.is_finite())) {
                        return Err(bad(format!("regression {r}: an intercept or coefficient is not finite")));
                    }
                    if !(lg.variance.is_finite() && lg.variance >= 0.0) {
                        return Err(bad(format!("regression {r}: variance {} is not finite and >= 0", lg.variance)));
                    }
                }
            }
        }
        for (i, sensor) in self.softmax.iter().enumerate() {
            self.validate_sensor(i, sensor)?;
        }
        for transition in [false, true] {
            if let Some(v) = first_on_cycle(&self.graph(transition)) {
                let which = if transition { "transition" } else { "prior" };
                return Err(invalid(format!(
                    "the {which} slice's continuous graph has a cycle through {}",
                    self.continuous[v].name
                )));
            }
        }
        Ok(())
    }

    /// Softmax sensor `i`'s checks: a name no other variable has; at least one state, all
    /// distinct; parents in range and not repeated; one row per discrete parent state, each
    /// with a finite weight per state and continuous parent and a finite bias per state.
    fn validate_sensor(&self, i: usize, sensor: &SoftmaxSensor) -> Result<()> {
        let bad = |what: String| invalid(format!("softmax sensor {}: {what}", sensor.name));
        let taken = self.discrete.variable_index(&sensor.name).is_some()
            || self.continuous_index(&sensor.name).is_some()
            || self.softmax[..i].iter().any(|o| o.name == sensor.name);
        if taken {
            return Err(bad("the name is taken".into()));
        }
        let states = &sensor.states;
        if states.is_empty() || states.iter().enumerate().any(|(j, s)| states[..j].contains(s)) {
            return Err(bad(format!("states {states:?} are empty or repeated")));
        }
        let cards = self.discrete.cardinalities();
        let repeated = |v: &[usize]| v.iter().enumerate().any(|(j, p)| v[..j].contains(p));
        if sensor.discrete.iter().any(|&d| d >= cards.len()) || repeated(&sensor.discrete) {
            return Err(bad(format!("discrete parents {:?} out of range or repeated", sensor.discrete)));
        }
        if sensor.continuous.iter().any(|&c| c >= self.continuous.len()) || repeated(&sensor.continuous) {
            return Err(bad(format!("continuous parents {:?} out of range or repeated", sensor.continuous)));
        }
        let rows: usize = sensor.discrete.iter().map(|&d| cards[d]).product();
        if sensor.table.len() != rows {
            return Err(bad(format!("{} rows for {rows} discrete parent states", sensor.table.len())));
        }
        let (k, q) = (states.len(), sensor.continuous.len());
        for (r, row) in sensor.table.iter().enumerate() {
            if row.weights.len() != k * q || row.bias.len() != k {
                return Err(bad(format!(
                    "row {r} has {} weights and {} biases for {k} states and {q} continuous parents",
                    row.weights.len(),
                    row.bias.len()
                )));
            }
            if !row.weights.iter().chain(&row.bias).all(|v| v.is_finite()) {
                return Err(bad(format!("row {r}: a weight or bias is not finite")));
            }
        }
        Ok(())
    }

    /// The CLG network of the first `slices` slices (variables `name_t`, as [`Dbn::unroll`]
    /// names them): exact inference on it ([`crate::pgm::ClgJunctionTree`]) is the reference
    /// the hybrid filters are held to. Errors on a network that fails [`HybridDbn::validate`].
    pub fn unroll(&self, slices: usize) -> Result<ClgNet> {
        self.validate()?;
        if let Some(s) = self.softmax.first() {
            return Err(invalid(format!(
                "{} is a softmax sensor, which a CLG network cannot hold (unroll_augmented can)",
                s.name
            )));
        }
        self.unroll_clg(slices)
    }

    /// The augmented CLG network of the first `slices` slices: [`Self::unroll`]'s, with each
    /// softmax sensor a softmax node `name_t` of every slice. Enumerating its hypotheses
    /// ([`crate::pgm::infer::augmented::infer`]) tilts one Gaussian per discrete history, as
    /// the hybrid filters do: the two agree where one slice observes a sensor.
    pub fn unroll_augmented(&self, slices: usize) -> Result<AugmentedClg> {
        self.validate()?;
        let clg = self.unroll_clg(slices)?;
        let (nd, nc) = (self.discrete.variables.len(), self.continuous.len());
        let softmax = (0..slices)
            .flat_map(|t| {
                self.softmax.iter().map(move |s| SoftmaxNode {
                    name: format!("{}_{t}", s.name),
                    states: s.states.clone(),
                    discrete_parents: s.discrete.iter().map(|&d| t * nd + d).collect(),
                    continuous_parents: s.continuous.iter().map(|&c| t * nc + c).collect(),
                    table: s.table.clone(),
                })
            })
            .collect();
        let net = AugmentedClg { clg, softmax, nonlinear: Vec::new() };
        net.validate()?;
        Ok(net)
    }

    /// [`Self::unroll`] without its check for softmax sensors.
    fn unroll_clg(&self, slices: usize) -> Result<ClgNet> {
        if let Some(c) = self
            .continuous
            .iter()
            .find(|c| [&c.prior, &c.transition].iter().any(|cpd| cpd.nonlinear.iter().any(Option::is_some)))
        {
            return Err(invalid(format!(
                "continuous variable {} has a nonlinear term, which a CLG network cannot hold",
                c.name
            )));
        }
        let discrete = self.discrete.unroll(slices)?;
        let (nd, nc) = (self.discrete.variables.len(), self.continuous.len());
        let mut continuous = Vec::with_capacity(nc * slices);
        for t in 0..slices {
            for c in &self.continuous {
                let cpd = if t == 0 { &c.prior } else { &c.transition };
                continuous.push(ContinuousNode {
                    name: format!("{}_{t}", c.name),
                    discrete_parents: cpd.discrete.iter().map(|&d| t * nd + d).collect(),
                    continuous_parents: cpd
                        .previous
                        .iter()
                        .map(|&p| (t - 1) * nc + p)
                        .chain(cpd.current.iter().map(|&p| t * nc + p))
                        .collect(),
                    table: cpd.table.clone(),
                });
            }
        }
        let net = ClgNet { name: format!("{}_unrolled_{slices}", self.discrete.name), discrete, continuous };
        net.validate()?;
        Ok(net)
    }

    /// `steps` slices drawn by forward sampling: the discrete part as [`Dbn::sample`] draws it
    /// from `seed`, then each slice's continuous variables in order from a Philox sequence keyed
    /// by `seed` (a stream of its own), then each softmax sensor's reading (a third stream), so
    /// a seed gives the same run on every machine. Every value is returned, the discrete states
    /// as a slice's evidence holds them (the sensors' after the 2TBN's); the caller hides what
    /// is not observed.
    pub fn sample(&self, seed: u64, steps: usize) -> Result<Vec<(Vec<usize>, Vec<f64>)>> {
        self.validate()?;
        let states = self.discrete.sample(seed, steps)?;
        let cards = self.discrete.cardinalities();
        let mut rng = bel_kernels::philox::Sequence::new(seed ^ 0x6879_6272_6964_0000);
        let mut readings = bel_kernels::philox::Sequence::new(seed ^ 0x736f_6674_6d61_7800);
        let orders = [self.continuous_order(false), self.continuous_order(true)];
        let mut out: Vec<(Vec<usize>, Vec<f64>)> = Vec::with_capacity(steps);
        for (t, d) in states.into_iter().enumerate() {
            let mut x = vec![0.0; self.continuous.len()];
            for &c in &orders[usize::from(t > 0)] {
                let cpd = if t == 0 { &self.continuous[c].prior } else { &self.continuous[c].transition };
                let row = cpd.row(&cards, &d);
                let prev = out.last().map(|(_, x)| x.as_slice()).unwrap_or(&[]);
                let mean = cpd.mean(row, &cpd.parent_values(prev, &x));
                x[c] = mean + cpd.table[row].variance.sqrt() * rng.normal();
            }
            let mut d = d;
            for sensor in &self.softmax {
                let row = sensor.row(&cards, &d);
                let parents: Vec<f64> = sensor.continuous.iter().map(|&c| x[c]).collect();
                // The first state whose cumulative probability passes a uniform draw.
                let (u, mut total) = (readings.uniform(), 0.0);
                let last = sensor.states.len() - 1;
                let class = (0..last)
                    .find(|&k| {
                        total += sensor.log_prob(row, k, &parents).exp();
                        u < total
                    })
                    .unwrap_or(last);
                d.push(class);
            }
            out.push((d, x));
        }
        Ok(out)
    }

    /// Continuous variables in an order where every current parent comes first (slice 0's
    /// graph, or every later slice's).
    pub fn continuous_order(&self, transition: bool) -> Vec<usize> {
        Dbn::topological_order(&self.graph(transition))
    }

    /// The continuous variables' current-slice graph in the discrete part's CPT shape, so the
    /// DBN's cycle search and ordering serve both.
    fn graph(&self, transition: bool) -> Vec<TemporalCpt> {
        self.continuous
            .iter()
            .map(|c| {
                let cpd = if transition { &c.transition } else { &c.prior };
                TemporalCpt { previous: Vec::new(), current: cpd.current.clone(), table: Vec::new() }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::builders::manoeuvring_target;

    #[test]
    fn the_manoeuvring_target_is_valid_and_ordered_parents_first() {
        let net = manoeuvring_target();
        net.validate().unwrap();
        let order = net.continuous_order(false);
        let at = |name: &str| order.iter().position(|&v| v == net.continuous_index(name).unwrap()).unwrap();
        assert!(at("Position") < at("Measured"));
        assert_eq!(net.continuous_order(true).len(), 3);
    }

    #[test]
    fn each_broken_invariant_is_an_error_naming_the_variable() {
        type Break = fn(&mut HybridDbn);
        let cases: [(Break, &str); 8] = [
            (|n| n.continuous[1].name = "Mode".into(), "continuous variable Mode: the name is taken"),
            (|n| n.continuous[0].transition.discrete = vec![3], "Velocity: transition: discrete parents [3]"),
            (|n| n.continuous[0].prior.previous = vec![0], "Velocity: prior: slice 0 has no previous slice"),
            (|n| n.continuous[2].transition.current = vec![2], "Measured: transition: current parents [2]"),
            (
                |n| n.continuous[0].transition.table.pop().map_or((), |_| ()),
                "2 regressions for 3 discrete parent states",
            ),
            (|n| n.continuous[1].transition.table[0].coefficients.pop().map_or((), |_| ()), "1 coefficients for 2"),
            (|n| n.continuous[2].prior.table[0].variance = -1.0, "variance -1 is not finite and >= 0"),
            (
                |n| n.continuous[1].transition.current = vec![2],
                "transition slice's continuous graph has a cycle through",
            ),
        ];
        for (break_it, want) in cases {
            let mut net = manoeuvring_target();
            break_it(&mut net);
            if want.contains("cycle") {
                // Position <- Measured <- Position: give the regression its coefficient.
                net.continuous[1].transition.table[0].coefficients.push(1.0);
            }
            let err = net.validate().unwrap_err().to_string();
            assert!(err.contains(want), "expected {want:?} in {err:?}");
        }
    }

    /// With the manoeuvre observed the model is one linear-Gaussian chain, so the unrolled
    /// network's exact posterior is a Kalman filter's, computed here by hand.
    #[test]
    fn the_unrolled_network_is_a_kalman_filter_when_the_mode_is_known() {
        let net = manoeuvring_target();
        let steps = 4;
        let clg = net.unroll(steps).unwrap();
        assert_eq!((clg.discrete.variables.len(), clg.continuous.len()), (steps, 3 * steps));
        let modes = [0usize, 1, 1, 2];
        let z = [0.3, 0.1, 1.2, 1.9];
        let states = ["cruise", "accelerate", "brake"];
        let evidence = crate::pgm::ClgEvidence {
            discrete: (0..steps).map(|t| (format!("Mode_{t}"), states[modes[t]].to_string())).collect(),
            soft: Vec::new(),
            continuous: (0..steps).map(|t| (format!("Measured_{t}"), z[t])).collect(),
        };
        let post = crate::pgm::ClgJunctionTree::build(&clg).unwrap().infer(&evidence).unwrap();
        // Kalman filter on (position, velocity), then smoothing is not needed for the last slice.
        let accel = [0.0, 0.5, -0.5];
        let (mut m, mut p) = ([0.0f64, 0.0], [[1.0f64, 0.0], [0.0, 1.0]]);
        for t in 0..steps {
            if t > 0 {
                // x_t = F x_{t-1} + (0, a) + noise, F = [[1, 1], [0, 1]], Q = diag(0.001, 0.01).
                m = [m[0] + m[1], m[1] + accel[modes[t]]];
                let fp = [[p[0][0] + p[1][0], p[0][1] + p[1][1]], [p[1][0], p[1][1]]];
                p = [[fp[0][0] + fp[0][1] + 0.001, fp[0][1]], [fp[1][0] + fp[1][1], fp[1][1] + 0.01]];
            }
            // z = position + N(0, 0.25).
            let s = p[0][0] + 0.25;
            let k = [p[0][0] / s, p[1][0] / s];
            let innovation = z[t] - m[0];
            m = [m[0] + k[0] * innovation, m[1] + k[1] * innovation];
            p = [
                [p[0][0] - k[0] * p[0][0], p[0][1] - k[0] * p[0][1]],
                [p[1][0] - k[1] * p[0][0], p[1][1] - k[1] * p[0][1]],
            ];
        }
        let last = |name: &str| clg.continuous_index(&format!("{name}_{}", steps - 1)).unwrap();
        assert!((post.mean[last("Position")] - m[0]).abs() < 1e-9, "{} vs {}", post.mean[last("Position")], m[0]);
        assert!((post.mean[last("Velocity")] - m[1]).abs() < 1e-9);
        assert!((post.variance[last("Position")] - p[0][0]).abs() < 1e-9);
        assert!((post.variance[last("Velocity")] - p[1][1]).abs() < 1e-9);
    }
}

//! Conditional linear Gaussian (CLG) networks: a discrete Bayesian network over the discrete
//! variables, and continuous variables each Gaussian given its parents, with a mean linear in
//! its continuous parents whose intercept, coefficients and variance depend on the states of its
//! discrete parents. Discrete variables have discrete parents only, which is what keeps every
//! posterior a finite mixture of Gaussians.

use crate::pgm::model::factor::MAX_ENTRIES;
use crate::pgm::model::network::BayesNet;
use crate::runtime::{Result, invalid};

/// The number of joint states of variables with these cardinalities, or `None` when that
/// overflows or passes [`MAX_ENTRIES`], so that readers refuse an absurd table instead of
/// overflowing or failing to allocate.
pub fn joint_states(cards: impl IntoIterator<Item = usize>) -> Option<usize> {
    cards.into_iter().try_fold(1usize, |n, c| n.checked_mul(c)).filter(|&n| n <= MAX_ENTRIES)
}

/// The joint Gaussian (mean, and covariance row-major, over `n` variables) of a chain of
/// linear-Gaussian regressions `(variable, intercept, (parent, coefficient) pairs, variance)`,
/// each on variables earlier in the chain: a variable's mean and its covariances with those
/// before it follow from its parents'. Variables the chain leaves out stay at 0.
pub(crate) fn chain_joint<P>(n: usize, links: impl IntoIterator<Item = (usize, f64, P, f64)>) -> (Vec<f64>, Vec<f64>)
where
    P: IntoIterator<Item = (usize, f64)> + Clone,
{
    let mut mu = vec![0.0; n];
    let mut cov = vec![0.0; n * n];
    let mut done: Vec<usize> = Vec::with_capacity(n);
    for (x, intercept, parents, variance) in links {
        mu[x] = intercept + parents.clone().into_iter().map(|(p, a)| a * mu[p]).sum::<f64>();
        // cov(x, k) = sum_p a_p cov(p, k) for every variable k placed before x.
        for &k in &done {
            let c: f64 = parents.clone().into_iter().map(|(p, a)| a * cov[p * n + k]).sum();
            cov[x * n + k] = c;
            cov[k * n + x] = c;
        }
        let own: f64 = parents.into_iter().map(|(p, a)| a * cov[p * n + x]).sum();
        cov[x * n + x] = variance + own;
        done.push(x);
    }
    (mu, cov)
}

/// `X | continuous parents ~ N(intercept + coefficients · parents, variance)` for one state of
/// the discrete parents. `variance == 0` is legal: a deterministic node.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearGaussian {
    pub intercept: f64,
    /// One per continuous parent, in [`ContinuousNode::continuous_parents`] order.
    pub coefficients: Vec<f64>,
    pub variance: f64,
}

/// A continuous variable and its conditional distribution.
#[derive(Clone, Debug, PartialEq)]
pub struct ContinuousNode {
    pub name: String,
    /// Indices into [`ClgNet::discrete`]'s variables.
    pub discrete_parents: Vec<usize>,
    /// Indices into [`ClgNet::continuous`].
    pub continuous_parents: Vec<usize>,
    /// One entry per joint state of the discrete parents, row-major with the first discrete
    /// parent slowest (the layout of [`crate::pgm::Factor`]); a single entry without them.
    pub table: Vec<LinearGaussian>,
}

/// A CLG network. `discrete` holds the discrete variables and their CPTs (its own invariants
/// are [`BayesNet::validate`]'s); `continuous` the continuous nodes. Names are unique across
/// both parts. The fields are public, so inference and the writers check [`ClgNet::validate`].
#[derive(Clone, Debug, PartialEq)]
pub struct ClgNet {
    pub name: String,
    pub discrete: BayesNet,
    pub continuous: Vec<ContinuousNode>,
}

impl ClgNet {
    pub fn discrete_index(&self, name: &str) -> Option<usize> {
        self.discrete.variable_index(name)
    }

    pub fn continuous_index(&self, name: &str) -> Option<usize> {
        self.continuous.iter().position(|c| c.name == name)
    }

    /// Number of table entries a continuous node needs: the joint states of its discrete parents.
    pub fn configurations(&self, node: &ContinuousNode) -> usize {
        let cards = node.discrete_parents.iter().map(|&d| self.discrete.variables.get(d).map_or(0, |v| v.states.len()));
        joint_states(cards).unwrap_or(usize::MAX)
    }

    /// Checks the invariants: the discrete part validates, names are unique, parent indices are
    /// in range and not repeated, each table has one entry per discrete parent state with one
    /// finite coefficient per continuous parent, a finite intercept and a finite variance `>= 0`,
    /// the continuous graph is acyclic, and there is at least one variable. The error names the node and what is wrong.
    pub fn validate(&self) -> Result<()> {
        if self.discrete.variables.is_empty() && self.continuous.is_empty() {
            let which = if self.name.is_empty() { "the network".to_string() } else { format!("network {}", self.name) };
            return Err(invalid(format!("{which} declares no variables, so there is nothing to infer")));
        }
        // BayesNet::validate multiplies cardinalities unchecked; refuse absurd tables first.
        let card = |v: usize| self.discrete.variables.get(v).map_or(1, |x| x.states.len());
        for cpt in &self.discrete.cpts {
            if joint_states(cpt.parents.iter().map(|&p| card(p)).chain([card(cpt.child)])).is_none() {
                let name = self.discrete.variables.get(cpt.child).map_or("?", |v| v.name.as_str());
                return Err(invalid(format!("the CPT of {name} would exceed {MAX_ENTRIES} entries")));
            }
        }
        self.discrete.validate()?;
        let nd = self.discrete.variables.len();
        let nc = self.continuous.len();
        let mut names: std::collections::HashSet<&str> =
            self.discrete.variables.iter().map(|v| v.name.as_str()).collect();
        for (i, c) in self.continuous.iter().enumerate() {
            let name = &c.name;
            if name.is_empty() {
                return Err(invalid(format!("continuous node {i} has an empty name")));
            }
            if !names.insert(name.as_str()) {
                return Err(invalid(format!("two variables are named {name}")));
            }
            for (j, &p) in c.discrete_parents.iter().enumerate() {
                if p >= nd || c.discrete_parents[..j].contains(&p) {
                    return Err(invalid(format!(
                        "continuous node {name}: discrete parent {p} is out of range or repeated"
                    )));
                }
            }
            for (j, &p) in c.continuous_parents.iter().enumerate() {
                if p >= nc || p == i || c.continuous_parents[..j].contains(&p) {
                    return Err(invalid(format!(
                        "continuous node {name}: continuous parent {p} is out of range, repeated or the node itself"
                    )));
                }
            }
            let rows = self.configurations(c);
            if rows == usize::MAX {
                return Err(invalid(format!(
                    "continuous node {name}: its discrete parents have too many joint states"
                )));
            }
            if c.table.len() != rows {
                return Err(invalid(format!(
                    "continuous node {name} has {} table entries, expected {rows} (one per state of its discrete parents)",
                    c.table.len()
                )));
            }
            for (r, lg) in c.table.iter().enumerate() {
                if lg.coefficients.len() != c.continuous_parents.len() {
                    return Err(invalid(format!(
                        "continuous node {name}, table entry {r}: {} coefficients for {} continuous parents",
                        lg.coefficients.len(),
                        c.continuous_parents.len()
                    )));
                }
                if !lg.intercept.is_finite() || lg.coefficients.iter().any(|b| !b.is_finite()) {
                    return Err(invalid(format!(
                        "continuous node {name}, table entry {r}: a non-finite intercept or coefficient"
                    )));
                }
                if !(lg.variance.is_finite() && lg.variance >= 0.0) {
                    return Err(invalid(format!(
                        "continuous node {name}, table entry {r}: variance {} is negative or not finite",
                        lg.variance
                    )));
                }
            }
        }
        self.continuous_topological_order().map(|_| ())
    }

    /// The continuous nodes with every parent before its children (Kahn's algorithm, lowest
    /// index first among the ready ones). Errors on a cycle, naming nodes on it.
    pub fn continuous_topological_order(&self) -> Result<Vec<usize>> {
        let nc = self.continuous.len();
        let mut missing: Vec<usize> = self.continuous.iter().map(|c| c.continuous_parents.len()).collect();
        let mut children = vec![Vec::new(); nc];
        for (i, c) in self.continuous.iter().enumerate() {
            for &p in &c.continuous_parents {
                if p < nc {
                    children[p].push(i);
                }
            }
        }
        let mut ready: std::collections::BTreeSet<usize> = (0..nc).filter(|&i| missing[i] == 0).collect();
        let mut order = Vec::with_capacity(nc);
        while let Some(v) = ready.pop_first() {
            order.push(v);
            for &c in &children[v] {
                missing[c] -= 1;
                if missing[c] == 0 {
                    ready.insert(c);
                }
            }
        }
        if order.len() < nc {
            let stuck: Vec<&str> =
                (0..nc).filter(|&i| missing[i] > 0).map(|i| self.continuous[i].name.as_str()).collect();
            return Err(invalid(format!("the continuous graph has a cycle through (or below) {}", stuck.join(", "))));
        }
        Ok(order)
    }
}

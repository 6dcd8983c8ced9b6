//! Augmented CLG networks (Lerner, Segal & Koller, "Exact inference in networks with discrete
//! children of continuous parents", UAI 2001): a CLG network plus discrete nodes whose CPD is
//! a softmax (multinomial logistic) of continuous parents, its weights chosen by discrete
//! parents, and continuous nodes with a nonlinear CPD (`x = f(parents) + noise`, `f` an
//! [`Expr`] or a closure). The model and its validation; inference is in
//! [`crate::pgm::infer::augmented`] and [`crate::pgm::infer::augmented_junction_tree`].

use std::sync::Arc;

use crate::pgm::model::clg::{ClgNet, ContinuousNode, LinearGaussian};
use crate::pgm::model::expression::Expr;
use crate::runtime::{Result, invalid};

/// `P(node = k | x) = softmax_k(weights x + bias)` for one state of the discrete parents.
#[derive(Clone, Debug, PartialEq)]
pub struct Softmax {
    /// `states x continuous parents`, row-major.
    pub weights: Vec<f64>,
    /// One per state.
    pub bias: Vec<f64>,
}

/// A discrete node with continuous parents. It has no children.
#[derive(Clone, Debug, PartialEq)]
pub struct SoftmaxNode {
    pub name: String,
    pub states: Vec<String>,
    /// Indices into the CLG network's discrete variables.
    pub discrete_parents: Vec<usize>,
    /// Continuous variables: `j < nc` is the CLG network's continuous node `j`, `nc + i` the
    /// nonlinear node `i`.
    pub continuous_parents: Vec<usize>,
    /// One per joint state of the discrete parents (the first slowest).
    pub table: Vec<Softmax>,
}

/// A nonlinear CPD's `f` given from Rust, over the node's continuous parents in order.
pub type Closure = Arc<dyn Fn(&[f64]) -> f64 + Send + Sync>;

/// The `f` of a nonlinear CPD, over the node's continuous parents in order.
#[derive(Clone)]
pub enum NonlinearFn {
    Expression(Expr),
    Closure(Closure),
}

impl NonlinearFn {
    pub fn eval(&self, x: &[f64]) -> f64 {
        match self {
            NonlinearFn::Expression(e) => e.eval(x),
            NonlinearFn::Closure(f) => f(x),
        }
    }
}

impl std::fmt::Debug for NonlinearFn {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NonlinearFn::Expression(e) => write!(f, "Expression({:?})", e.text()),
            NonlinearFn::Closure(_) => write!(f, "Closure"),
        }
    }
}

impl PartialEq for NonlinearFn {
    /// Expressions by their parsed form, closures by identity.
    fn eq(&self, other: &Self) -> bool {
        match (self, other) {
            (NonlinearFn::Expression(a), NonlinearFn::Expression(b)) => a == b,
            (NonlinearFn::Closure(a), NonlinearFn::Closure(b)) => Arc::ptr_eq(a, b),
            _ => false,
        }
    }
}

/// `x = f(parents) + N(0, variance)` for one state of the discrete parents.
#[derive(Clone, Debug, PartialEq)]
pub struct NonlinearCpd {
    pub f: NonlinearFn,
    pub variance: f64,
}

/// A continuous node with a nonlinear CPD.
#[derive(Clone, Debug, PartialEq)]
pub struct NonlinearNode {
    pub name: String,
    /// Indices into the CLG network's discrete variables.
    pub discrete_parents: Vec<usize>,
    /// Continuous variables as in [`SoftmaxNode::continuous_parents`].
    pub continuous_parents: Vec<usize>,
    /// One per joint state of the discrete parents (the first slowest).
    pub table: Vec<NonlinearCpd>,
}

/// A CLG network with softmax and nonlinear nodes. The continuous nodes of `clg` may have
/// nonlinear parents (`continuous_parents` entries `nc + i`, as in
/// [`SoftmaxNode::continuous_parents`]), so `clg` alone need not be a valid [`ClgNet`]; the
/// whole is checked by [`AugmentedClg::validate`].
#[derive(Clone, Debug, PartialEq)]
pub struct AugmentedClg {
    pub clg: ClgNet,
    pub softmax: Vec<SoftmaxNode>,
    pub nonlinear: Vec<NonlinearNode>,
}

impl AugmentedClg {
    pub fn softmax_index(&self, name: &str) -> Option<usize> {
        self.softmax.iter().position(|s| s.name == name)
    }

    pub fn nonlinear_index(&self, name: &str) -> Option<usize> {
        self.nonlinear.iter().position(|s| s.name == name)
    }

    /// Continuous variables, linear and nonlinear.
    pub fn continuous_len(&self) -> usize {
        self.clg.continuous.len() + self.nonlinear.len()
    }

    /// The name of continuous variable `j` (see [`SoftmaxNode::continuous_parents`]).
    pub fn continuous_name(&self, j: usize) -> &str {
        let nc = self.clg.continuous.len();
        if j < nc { &self.clg.continuous[j].name } else { &self.nonlinear[j - nc].name }
    }

    /// A continuous variable by name, in the combined numbering.
    pub fn continuous_index(&self, name: &str) -> Option<usize> {
        self.clg.continuous_index(name).or_else(|| self.nonlinear_index(name).map(|i| self.clg.continuous.len() + i))
    }

    /// Checks the nonlinear nodes: unique names, parents in range (any continuous node but
    /// itself), one CPD per discrete parent state with a finite variance `>= 0`.
    fn validate_nonlinear(&self) -> Result<()> {
        let cards = self.clg.discrete.cardinalities();
        let all = self.continuous_len();
        for (i, node) in self.nonlinear.iter().enumerate() {
            let name = &node.name;
            let bad = |what: String| invalid(format!("nonlinear node {name}: {what}"));
            if self.clg.discrete_index(name).is_some()
                || self.clg.continuous_index(name).is_some()
                || self.nonlinear[..i].iter().any(|s| &s.name == name)
            {
                return Err(bad("the name is taken".into()));
            }
            let repeated = |v: &[usize]| v.iter().enumerate().any(|(j, p)| v[..j].contains(p));
            if node.discrete_parents.iter().any(|&d| d >= cards.len()) || repeated(&node.discrete_parents) {
                return Err(bad(format!("discrete parents {:?} out of range or repeated", node.discrete_parents)));
            }
            let own = self.clg.continuous.len() + i;
            if node.continuous_parents.iter().any(|&c| c >= all || c == own) || repeated(&node.continuous_parents) {
                return Err(bad(format!(
                    "continuous parents {:?} out of range, repeated or the node itself",
                    node.continuous_parents
                )));
            }
            let rows: usize = node.discrete_parents.iter().map(|&d| cards[d]).product();
            if node.table.len() != rows {
                return Err(bad(format!("{} CPDs for {rows} discrete parent states", node.table.len())));
            }
            if let Some(c) = node.table.iter().find(|c| !(c.variance.is_finite() && c.variance >= 0.0)) {
                return Err(bad(format!("variance {} is not finite and >= 0", c.variance)));
            }
        }
        Ok(())
    }

    /// The CLG part with each nonlinear node appended as a continuous node of the same parents
    /// and a zero regression, so that node `nc + i` is nonlinear node `i`: the graph over which
    /// indices, names and acyclicity are checked and continuous nodes are ordered.
    pub(crate) fn skeleton(&self) -> ClgNet {
        let mut clg = self.clg.clone();
        clg.continuous.extend(self.nonlinear.iter().map(|node| {
            ContinuousNode {
                name: node.name.clone(),
                discrete_parents: node.discrete_parents.clone(),
                continuous_parents: node.continuous_parents.clone(),
                table: node
                    .table
                    .iter()
                    .map(|c| LinearGaussian {
                        intercept: 0.0,
                        coefficients: vec![0.0; node.continuous_parents.len()],
                        variance: c.variance,
                    })
                    .collect(),
            }
        }));
        clg
    }

    /// The nonlinear nodes' checks, then the CLG invariants over the skeleton (every
    /// continuous parent in range, the continuous graph acyclic), then each softmax node's: a unique name, at least one state,
    /// parents in range and not repeated, one CPD per discrete parent state with
    /// `states x parents` finite weights and `states` finite biases.
    pub fn validate(&self) -> Result<()> {
        self.validate_nonlinear()?;
        self.skeleton().validate()?;
        let cards = self.clg.discrete.cardinalities();
        for (i, node) in self.softmax.iter().enumerate() {
            let name = &node.name;
            let bad = |what: String| invalid(format!("softmax node {name}: {what}"));
            if self.clg.discrete_index(name).is_some()
                || self.continuous_index(name).is_some()
                || self.softmax[..i].iter().any(|s| &s.name == name)
            {
                return Err(bad("the name is taken".into()));
            }
            if node.states.is_empty() {
                return Err(bad("no states".into()));
            }
            let repeated = |v: &[usize]| v.iter().enumerate().any(|(j, p)| v[..j].contains(p));
            if node.discrete_parents.iter().any(|&d| d >= cards.len()) || repeated(&node.discrete_parents) {
                return Err(bad(format!("discrete parents {:?} out of range or repeated", node.discrete_parents)));
            }
            let nc = self.continuous_len();
            if node.continuous_parents.iter().any(|&c| c >= nc) || repeated(&node.continuous_parents) {
                return Err(bad(format!("continuous parents {:?} out of range or repeated", node.continuous_parents)));
            }
            let rows: usize = node.discrete_parents.iter().map(|&d| cards[d]).product();
            if node.table.len() != rows {
                return Err(bad(format!("{} softmax CPDs for {rows} discrete parent states", node.table.len())));
            }
            let (k, p) = (node.states.len(), node.continuous_parents.len());
            for (r, s) in node.table.iter().enumerate() {
                if s.weights.len() != k * p || s.bias.len() != k {
                    return Err(bad(format!(
                        "CPD {r}: {} weights and {} biases for {k} states and {p} parents",
                        s.weights.len(),
                        s.bias.len()
                    )));
                }
                if !s.weights.iter().chain(&s.bias).all(|v| v.is_finite()) {
                    return Err(bad(format!("CPD {r}: a weight or bias is not finite")));
                }
            }
        }
        Ok(())
    }
}

/// The crop network of Figure 3, in the spirit of the paper's price query: whether a crop is
/// subsidised (discrete: no 0.7, yes 0.3), the harvest `Crop ~ N(5, 1)`, the market
/// `Price ~ N(10 - Crop, 1)` without a subsidy and `N(13 - Crop, 1)` with one, and whether a
/// customer buys (softmax child of Price: `P(yes | p) = 1 / (1 + exp(1.5 p - 9))`, cheap
/// prices sell). The query is Price (and the subsidy) given that the customer bought.
pub fn crop() -> AugmentedClg {
    use crate::pgm::model::network::{BayesNet, Cpt, Variable};
    let discrete = BayesNet {
        name: "crop".into(),
        variables: vec![Variable { name: "Subsidize".into(), states: vec!["no".into(), "yes".into()] }],
        cpts: vec![Cpt { child: 0, parents: vec![], table: vec![0.7, 0.3] }],
    };
    let lg =
        |intercept: f64, coefficients: Vec<f64>, variance: f64| LinearGaussian { intercept, coefficients, variance };
    let continuous = vec![
        ContinuousNode {
            name: "Crop".into(),
            discrete_parents: vec![],
            continuous_parents: vec![],
            table: vec![lg(5.0, vec![], 1.0)],
        },
        ContinuousNode {
            name: "Price".into(),
            discrete_parents: vec![0],
            continuous_parents: vec![0],
            table: vec![lg(10.0, vec![-1.0], 1.0), lg(13.0, vec![-1.0], 1.0)],
        },
    ];
    let buy = SoftmaxNode {
        name: "Buy".into(),
        states: vec!["no".into(), "yes".into()],
        discrete_parents: vec![],
        continuous_parents: vec![1],
        table: vec![Softmax { weights: vec![0.0, -1.5], bias: vec![0.0, 9.0] }],
    };
    AugmentedClg {
        clg: ClgNet { name: "crop".into(), discrete, continuous },
        softmax: vec![buy],
        nonlinear: Vec::new(),
    }
}

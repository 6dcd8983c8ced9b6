//! One front door for a query on any network bel reads: [`Query::new`] compiles a [`Model`]
//! once for a [`Method`], and [`Query::answer`] gives every evidence case the same
//! [`Answer`]: discrete marginals, `log P(evidence)`, the continuous variables' moments and,
//! where the method has them, the mixtures and how far an approximation went. [`infer`] is
//! the one-case form. Each engine's own result type implements [`Posterior`], which is how an
//! [`Answer`] is built from any of them.

use std::str::FromStr;

use crate::pgm::infer::augmented;
use crate::pgm::infer::augmented::AugmentedPosterior;
use crate::pgm::infer::augmented_junction_tree::AugmentedJunctionTree;
use crate::pgm::infer::elimination::Posteriors;
use crate::pgm::infer::enumerate::{Enumerated, Enumerator, Stop};
use crate::pgm::infer::junction_tree::{Calibrated, JunctionTree, impossible_soft};
use crate::pgm::infer::likelihood_weighting::{Weighted, likelihood_weighting, likelihood_weighting_augmented};
use crate::pgm::infer::strong_junction_tree::{ClgJunctionTree, ClgPosterior, Component};
use crate::pgm::model::Model;
use crate::pgm::model::clg::ClgNet;
use crate::pgm::model::evidence::ClgEvidence;
use crate::quadrature::Rule;
use crate::runtime::{BelError, Engine, Result, invalid};

/// What every engine's result gives: `log P(evidence)` (a lower bound for a truncated
/// enumeration, an estimate for sampling), the discrete marginals `marginals[v][s]` in the
/// network's order, and the continuous variables' posterior means and variances (none for a
/// discrete network).
pub trait Posterior {
    fn log_prob_evidence(&self) -> f64;
    fn marginals(&self) -> &[Vec<f64>];
    fn mean(&self) -> &[f64] {
        &[]
    }
    fn variance(&self) -> &[f64] {
        &[]
    }
}

/// `Posterior` for a result type from its field names: `log_prob_evidence` and `marginals`,
/// and `mean` and `variance` where it has continuous variables.
macro_rules! posterior {
    ($ty:ty, $log:ident) => {
        impl Posterior for $ty {
            fn log_prob_evidence(&self) -> f64 {
                self.$log
            }
            fn marginals(&self) -> &[Vec<f64>] {
                &self.marginals
            }
        }
    };
    ($ty:ty, $log:ident, moments) => {
        impl Posterior for $ty {
            fn log_prob_evidence(&self) -> f64 {
                self.$log
            }
            fn marginals(&self) -> &[Vec<f64>] {
                &self.marginals
            }
            fn mean(&self) -> &[f64] {
                &self.mean
            }
            fn variance(&self) -> &[f64] {
                &self.variance
            }
        }
    };
}

posterior!(Calibrated, log_prob_evidence);
posterior!(Posteriors, log_prob_evidence);
posterior!(ClgPosterior, log_prob_evidence, moments);
posterior!(AugmentedPosterior, log_prob_evidence, moments);
// The enumerated part: `log P(evidence)` is its lower bound.
posterior!(Enumerated, log_prob_evidence_lower, moments);
posterior!(Weighted, log_prob_evidence, moments);

/// How a query is answered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// The junction tree (discrete, Markov), the strong junction tree (CLG) or the augmented
    /// strong junction tree (softmax and nonlinear nodes, by quadrature).
    Exact,
    /// The anytime enumeration of at most this many discrete hypotheses, most probable first.
    Enumerate(usize),
    /// Likelihood weighting with this many samples.
    LikelihoodWeighting(usize),
}

impl FromStr for Method {
    type Err = BelError;
    /// `exact`, `enumerate:K` or `lw:N` (K, N > 0).
    fn from_str(text: &str) -> Result<Method> {
        let bad = || invalid(format!("unknown method {text:?}: exact, enumerate:K or lw:N (K, N > 0)"));
        let count = |n: &str| n.parse::<usize>().ok().filter(|&n| n > 0).ok_or_else(bad);
        match text.split_once(':') {
            None if text == "exact" => Ok(Method::Exact),
            Some(("enumerate", k)) => Ok(Method::Enumerate(count(k)?)),
            Some(("lw", n)) => Ok(Method::LikelihoodWeighting(count(n)?)),
            _ => Err(bad()),
        }
    }
}

/// What the methods take besides the evidence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Options {
    /// Likelihood weighting's seed.
    pub seed: u64,
    /// The quadrature of softmax products and nonlinear families (augmented networks).
    pub rule: Rule,
    /// Relinearisation passes of the augmented junction tree (exact method only).
    pub relinearize: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options { seed: 1, rule: Rule::GaussHermite { n: 20 }, relinearize: 0 }
    }
}

/// How far an answer's method went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum How {
    Exact,
    /// An enumeration: the hypotheses enumerated, whether they were all of them, and for a CLG
    /// network the prior mass left and the bound on the posterior mass outside (see
    /// [`Enumerated`]).
    Enumerated {
        hypotheses: usize,
        exhausted: bool,
        remaining_prior: Option<f64>,
        posterior_bound: Option<f64>,
    },
    Sampled {
        samples: usize,
        effective_samples: f64,
    },
}

/// One evidence case's answer, the same shape for every model and method.
#[derive(Clone, Debug, PartialEq)]
pub struct Answer {
    pub log_prob_evidence: f64,
    /// The ordinary discrete variables' marginals, in the network's order.
    pub marginals: Vec<Vec<f64>>,
    /// Posterior mean and variance of every continuous variable (an augmented network's
    /// nonlinear nodes after the CLG part's).
    pub mean: Vec<f64>,
    pub variance: Vec<f64>,
    /// Each continuous variable's posterior as a mixture: the exact CLG one, or the enumerated
    /// hypotheses' Gaussians; empty where the method gives moments only.
    pub mixtures: Vec<Vec<Component>>,
    /// Each softmax node's marginal (augmented networks).
    pub softmax_marginals: Vec<Vec<f64>>,
    pub how: How,
}

impl Answer {
    /// The common part of any engine's result.
    pub fn from_posterior(p: &impl Posterior, how: How) -> Answer {
        Answer {
            log_prob_evidence: p.log_prob_evidence(),
            marginals: p.marginals().to_vec(),
            mean: p.mean().to_vec(),
            variance: p.variance().to_vec(),
            mixtures: Vec::new(),
            softmax_marginals: Vec::new(),
            how,
        }
    }
}

/// A model compiled for a method.
enum Compiled<'m> {
    Discrete(JunctionTree),
    Clg(ClgJunctionTree),
    Augmented(&'m crate::pgm::AugmentedClg, Option<AugmentedJunctionTree>),
    Markov(JunctionTree, usize),
}

/// A model compiled once for a method, answering evidence cases.
pub struct Query<'m> {
    compiled: Compiled<'m>,
    method: Method,
    options: Options,
}

impl<'m> Query<'m> {
    /// Compiles `model` for `method`. A discrete network is a CLG network without continuous
    /// nodes for the enumeration and sampling; a Markov network has only the exact method.
    pub fn new(model: &'m Model, method: Method, options: Options) -> Result<Query<'m>> {
        let compiled = match (model, method) {
            (Model::Markov(_), Method::Enumerate(_) | Method::LikelihoodWeighting(_)) => {
                return Err(invalid(
                    "the enumeration and likelihood weighting take Bayesian and CLG networks, not Markov networks",
                ));
            }
            (Model::Markov(net), Method::Exact) => Compiled::Markov(net.junction_tree()?, net.cards.len()),
            (Model::Discrete(net), Method::Exact) => Compiled::Discrete(JunctionTree::build(net)?),
            (Model::Discrete(net), _) => Compiled::Clg(ClgJunctionTree::build(&ClgNet {
                name: net.name.clone(),
                discrete: net.clone(),
                continuous: Vec::new(),
            })?),
            (Model::Clg(net), _) => Compiled::Clg(ClgJunctionTree::build(net)?),
            (Model::Augmented(net), Method::Exact) => Compiled::Augmented(
                net,
                Some(AugmentedJunctionTree::build(net, &options.rule)?.relinearize(options.relinearize)),
            ),
            (Model::Augmented(net), _) => Compiled::Augmented(net, None),
        };
        if options.relinearize > 0 && matches!(compiled, Compiled::Augmented(_, None)) {
            return Err(invalid("relinearisation is for the exact method (the augmented junction tree)"));
        }
        Ok(Query { compiled, method, options })
    }

    pub fn method(&self) -> Method {
        self.method
    }

    /// The discrete junction tree behind an exact query on a Bayesian or Markov network (for
    /// batches of cases on a backend and for clique beliefs).
    pub fn junction_tree(&self) -> Option<&JunctionTree> {
        match &self.compiled {
            Compiled::Discrete(jt) | Compiled::Markov(jt, _) => Some(jt),
            _ => None,
        }
    }

    /// One case's answer. A Markov network's variables and states are named by their indices
    /// (`"3"` = `"1"`); it takes hard evidence only.
    pub fn answer(&self, engine: &Engine, evidence: &ClgEvidence) -> Result<Answer> {
        let stop = |method| match method {
            Method::Enumerate(k) => Stop { hypotheses: Some(k), ..Stop::default() },
            _ => Stop::default(),
        };
        match &self.compiled {
            Compiled::Discrete(jt) => {
                no_continuous(evidence)?;
                let hard: Vec<(&str, &str)> = evidence.discrete.iter().map(|(v, s)| (v.as_str(), s.as_str())).collect();
                let soft: Vec<(&str, Vec<f64>)> = evidence.soft.iter().map(|(v, l)| (v.as_str(), l.clone())).collect();
                Ok(Answer::from_posterior(&jt.calibrate_soft(&hard, &soft)?, How::Exact))
            }
            Compiled::Markov(jt, n) => {
                no_continuous(evidence)?;
                if !evidence.soft.is_empty() {
                    return Err(invalid("a Markov network takes hard evidence only"));
                }
                let states = evidence
                    .discrete
                    .iter()
                    .map(|(v, s)| match (v.parse::<usize>(), s.parse::<usize>()) {
                        (Ok(v), Ok(s)) if v < *n => Ok((v, s)),
                        _ => Err(invalid(format!(
                            "evidence {v}={s}: a Markov network's variables and states are indices, e.g. 3=1"
                        ))),
                    })
                    .collect::<Result<Vec<_>>>()?;
                Ok(Answer::from_posterior(&jt.calibrate_states(&states)?, How::Exact))
            }
            Compiled::Clg(jt) => {
                let net = jt.network();
                match self.method {
                    Method::Exact => {
                        let post = jt.infer(evidence)?;
                        let mixtures = post.mixtures.clone();
                        Ok(Answer { mixtures, ..Answer::from_posterior(&post, How::Exact) })
                    }
                    Method::Enumerate(_) => {
                        let mut e = Enumerator::new(net, evidence)?;
                        e.run(stop(self.method))?;
                        let post = e.posterior()?;
                        let how = How::Enumerated {
                            hypotheses: post.hypotheses,
                            exhausted: post.exhausted,
                            remaining_prior: Some(post.remaining_prior),
                            posterior_bound: post.posterior_bound,
                        };
                        // The hypotheses' Gaussians, weighted by their share of the enumerated
                        // evidence.
                        let hs = e.hypotheses();
                        let logs: Vec<f64> = hs.iter().map(|h| h.log_prior + h.log_likelihood).collect();
                        let top = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                        let total: f64 = logs.iter().map(|l| (l - top).exp()).sum();
                        let mixtures = (0..net.continuous.len())
                            .map(|x| {
                                hs.iter()
                                    .zip(&logs)
                                    .map(|(h, l)| ((l - top).exp() / total, h.mean[x], h.variance[x]))
                                    .collect()
                            })
                            .collect();
                        Ok(Answer { mixtures, ..Answer::from_posterior(&post, how) })
                    }
                    Method::LikelihoodWeighting(n) => {
                        let w = likelihood_weighting(engine, net, evidence, n, self.options.seed)?;
                        Ok(Answer::from_posterior(
                            &w,
                            How::Sampled { samples: w.samples, effective_samples: w.effective_samples },
                        ))
                    }
                }
            }
            Compiled::Augmented(net, tree) => match self.method {
                Method::LikelihoodWeighting(n) => {
                    let w = likelihood_weighting_augmented(engine, net, evidence, n, self.options.seed)?;
                    let how = How::Sampled { samples: w.samples, effective_samples: w.effective_samples };
                    Ok(Answer { softmax_marginals: w.softmax_marginals.clone(), ..Answer::from_posterior(&w, how) })
                }
                Method::Exact | Method::Enumerate(_) => {
                    let post = match tree {
                        Some(tree) => tree.infer(engine, evidence)?,
                        None => augmented::infer(engine, net, evidence, &self.options.rule, stop(self.method))?,
                    };
                    let how = match self.method {
                        Method::Exact => How::Exact,
                        _ => How::Enumerated {
                            hypotheses: post.hypotheses,
                            exhausted: post.exhausted,
                            remaining_prior: None,
                            posterior_bound: None,
                        },
                    };
                    Ok(Answer {
                        softmax_marginals: post.softmax_marginals.clone(),
                        ..Answer::from_posterior(&post, how)
                    })
                }
            },
        }
    }
    /// Many cases' answers, each its own `Ok` or `Err` (an impossible case, a state the
    /// network lacks) so that one bad case does not stop the rest. An exact query on a
    /// Bayesian network propagates all of them as one batch on `engine` (the `table_ops`
    /// kernel on a GPU, rayon over cases on the CPU); every other query answers them one by one.
    pub fn answer_batch(&self, engine: &Engine, cases: &[ClgEvidence]) -> Result<Vec<Result<Answer>>> {
        let Compiled::Discrete(jt) = &self.compiled else {
            return Ok(cases.iter().map(|c| self.answer(engine, c)).collect());
        };
        let mut ready = Vec::with_capacity(cases.len());
        let refused: Vec<Option<BelError>> = cases
            .iter()
            .map(|c| match no_continuous(c).and_then(|()| jt.likelihoods(&c.hard_refs(), &c.soft_refs())) {
                Ok(l) => {
                    ready.push(l);
                    None
                }
                Err(e) => Some(e),
            })
            .collect();
        let mut calibrated = jt.calibrate_batch(engine, &ready)?.into_iter();
        Ok(refused
            .into_iter()
            .zip(cases)
            .map(|(refused, c)| match refused {
                Some(e) => Err(e),
                None => calibrated
                    .next()
                    .flatten()
                    .map(|cal| Answer::from_posterior(&cal, How::Exact))
                    .ok_or_else(|| impossible_soft(&c.hard_refs(), &c.soft_refs())),
            })
            .collect())
    }

    /// Whether answers run anything on the engine: the discrete batches, likelihood
    /// weighting's random numbers and the augmented networks' quadrature. A caller may hand
    /// any other query a CPU engine rather than open a device for nothing.
    pub fn uses_engine(&self) -> bool {
        match &self.compiled {
            Compiled::Discrete(_) | Compiled::Augmented(..) => true,
            Compiled::Clg(_) => matches!(self.method, Method::LikelihoodWeighting(_)),
            Compiled::Markov(..) => false,
        }
    }
}

fn no_continuous(evidence: &ClgEvidence) -> Result<()> {
    match evidence.continuous.first() {
        Some((name, _)) => Err(invalid(format!("{name}: the network has no continuous variables"))),
        None => Ok(()),
    }
}

/// One case's answer: [`Query::new`] then [`Query::answer`].
pub fn infer(
    model: &Model,
    method: Method,
    evidence: &ClgEvidence,
    engine: &Engine,
    options: Options,
) -> Result<Answer> {
    Query::new(model, method, options)?.answer(engine, evidence)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pgm::io::read_model;
    use std::path::{Path, PathBuf};

    fn data(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bayesian-networks").join(name)
    }

    fn evidence(discrete: &[(&str, &str)], continuous: &[(&str, f64)]) -> ClgEvidence {
        ClgEvidence {
            discrete: discrete.iter().map(|(v, s)| (v.to_string(), s.to_string())).collect(),
            soft: Vec::new(),
            continuous: continuous.iter().map(|(v, x)| (v.to_string(), *x)).collect(),
        }
    }

    fn close(a: &[Vec<f64>], b: &[Vec<f64>], tol: f64) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.iter().zip(y).all(|(p, q)| (p - q).abs() <= tol))
    }

    #[test]
    fn every_method_on_a_discrete_network_answers_like_its_engine() {
        let model = read_model(&data("asia.bif")).unwrap();
        let Model::Discrete(net) = &model else { panic!("asia is discrete") };
        let e = evidence(&[("xray", "yes"), ("smoke", "yes")], &[]);
        let engine = Engine::cpu();
        let exact = infer(&model, Method::Exact, &e, &engine, Options::default()).unwrap();
        let hard: Vec<(&str, &str)> = e.discrete.iter().map(|(v, s)| (v.as_str(), s.as_str())).collect();
        let reference = crate::pgm::posteriors(net, &hard).unwrap();
        assert!(close(&exact.marginals, &reference.marginals, 1e-12));
        assert!((exact.log_prob_evidence - reference.log_prob_evidence).abs() < 1e-12);
        assert_eq!(exact.how, How::Exact);
        // The whole enumeration is exact; sampling is close.
        let all = infer(&model, Method::Enumerate(1 << 10), &e, &engine, Options::default()).unwrap();
        assert!(close(&all.marginals, &reference.marginals, 1e-9), "{:?}", all.marginals);
        assert!(matches!(all.how, How::Enumerated { exhausted: true, .. }));
        let lw = infer(&model, Method::LikelihoodWeighting(20_000), &e, &engine, Options::default()).unwrap();
        assert!(close(&lw.marginals, &reference.marginals, 0.03), "{:?}", lw.marginals);
        assert!(matches!(lw.how, How::Sampled { samples: 20_000, .. }));
        // A discrete network has no continuous variable to observe.
        let err = infer(&model, Method::Exact, &evidence(&[], &[("x", 1.0)]), &engine, Options::default());
        assert!(err.unwrap_err().to_string().contains("no continuous variables"));
    }

    #[test]
    fn clg_and_augmented_networks_answer_like_their_engines() {
        let engine = Engine::cpu();
        let model = read_model(&data("clg/incinerator.json")).unwrap();
        let Model::Clg(net) = &model else { panic!("the incinerator is a CLG network") };
        let e = evidence(&[], &[("Min", 2.0)]);
        let reference = ClgJunctionTree::build(net).unwrap().infer(&e).unwrap();
        let exact = infer(&model, Method::Exact, &e, &engine, Options::default()).unwrap();
        assert_eq!(exact.mean, reference.mean);
        assert_eq!(exact.mixtures, reference.mixtures);
        let all = infer(&model, Method::Enumerate(1 << 10), &e, &engine, Options::default()).unwrap();
        assert!(close(&all.marginals, &reference.marginals, 1e-9));
        assert!(all.mean.iter().zip(&reference.mean).all(|(a, b)| (a - b).abs() < 1e-9));
        // The hypotheses' mixture weights sum to 1.
        assert!(all.mixtures.iter().all(|m| (m.iter().map(|c| c.0).sum::<f64>() - 1.0).abs() < 1e-9));

        let model = read_model(&data("clg/crop.json")).unwrap();
        let Model::Augmented(net) = &model else { panic!("crop has a softmax node") };
        let e = evidence(&[("Buy", "yes")], &[]);
        let rule = Rule::GaussHermite { n: 20 };
        let tree = AugmentedJunctionTree::build(net, &rule).unwrap().infer(&engine, &e).unwrap();
        let got = infer(&model, Method::Exact, &e, &engine, Options::default()).unwrap();
        assert_eq!((got.mean.clone(), got.softmax_marginals.clone()), (tree.mean, tree.softmax_marginals));
        let enumerated = infer(&model, Method::Enumerate(8), &e, &engine, Options::default()).unwrap();
        assert!(enumerated.mean.iter().zip(&got.mean).all(|(a, b)| (a - b).abs() < 1e-6));
        let relinearised = Options { relinearize: 2, ..Options::default() };
        assert!(Query::new(&model, Method::Enumerate(8), relinearised).is_err());
    }

    #[test]
    fn a_markov_network_takes_indices_and_the_exact_method_only() {
        let net = crate::pgm::io::uai::parse_model("MARKOV\n2\n2 2\n1\n2 0 1\n4\n1 2 3 4\n", "m.uai").unwrap();
        let model = Model::Markov(net);
        let engine = Engine::cpu();
        let a = infer(&model, Method::Exact, &evidence(&[("0", "1")], &[]), &engine, Options::default()).unwrap();
        // Rows (0=1): 3 and 4, Z(e) = 7.
        assert!((a.log_prob_evidence - 7f64.ln()).abs() < 1e-12);
        assert!((a.marginals[1][1] - 4.0 / 7.0).abs() < 1e-12);
        let bad = infer(&model, Method::Exact, &evidence(&[("x", "1")], &[]), &engine, Options::default());
        assert!(bad.unwrap_err().to_string().contains("indices"));
        assert!(Query::new(&model, Method::Enumerate(3), Options::default()).is_err());
        assert_eq!("lw:50".parse::<Method>().unwrap(), Method::LikelihoodWeighting(50));
        assert!("lw:0".parse::<Method>().is_err() && "magic".parse::<Method>().is_err());
    }

    #[test]
    fn a_batch_answers_each_case_as_one_answer_would_and_keeps_going_past_bad_ones() {
        let model = read_model(&data("asia.bif")).unwrap();
        let engine = Engine::cpu();
        let query = Query::new(&model, Method::Exact, Options::default()).unwrap();
        let cases = [
            evidence(&[("xray", "yes"), ("smoke", "yes")], &[]),
            // tub=yes forces either=yes: impossible.
            evidence(&[("tub", "yes"), ("either", "no")], &[]),
            evidence(&[("dysp", "maybe")], &[]),
            evidence(&[], &[("x", 1.0)]),
            ClgEvidence { soft: vec![("smoke".into(), vec![0.2, 0.8])], ..ClgEvidence::default() },
        ];
        let batch = query.answer_batch(&engine, &cases).unwrap();
        assert_eq!(batch.len(), cases.len());
        for (got, case) in batch.iter().zip(&cases) {
            match (got, query.answer(&engine, case)) {
                (Ok(b), Ok(one)) => {
                    assert!(close(&b.marginals, &one.marginals, 1e-12));
                    assert!((b.log_prob_evidence - one.log_prob_evidence).abs() < 1e-12);
                }
                (Err(b), Err(one)) => assert_eq!(b.to_string(), one.to_string()),
                (b, one) => panic!("batch {b:?} against one case {one:?}"),
            }
        }
        assert!(batch[1].as_ref().unwrap_err().to_string().contains("impossible"));
        assert!(batch[2].as_ref().unwrap_err().to_string().contains("maybe"));
        assert!(batch[0].is_ok() && batch[4].is_ok());
        // Only the queries that run something on the engine ask for one.
        assert!(query.uses_engine());
        let clg = read_model(&data("clg/incinerator.json")).unwrap();
        assert!(!Query::new(&clg, Method::Exact, Options::default()).unwrap().uses_engine());
        assert!(Query::new(&clg, Method::LikelihoodWeighting(10), Options::default()).unwrap().uses_engine());
    }
}

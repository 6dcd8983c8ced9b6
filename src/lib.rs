//! bel: probabilistic reasoning over sensor data, with WGSL compute kernels and exact rayon CPU
//! twins. This facade re-exports the public API of the workspace crates; the `bel` binary is a
//! thin command line over it.
//!
//! # Examples
//!
//! Exact inference on a bundled Bayesian network ([`pgm::Query`], the front door `bel infer`
//! uses): an abnormal X-ray raises the probability of lung cancer.
//!
//! ```
//! use bel::pgm::{ClgEvidence, Method, Model, Options, Query, read_model};
//!
//! let path = concat!(env!("CARGO_MANIFEST_DIR"), "/data/bayesian-networks/asia.bif");
//! let model = read_model(path.as_ref())?;
//! let query = Query::new(&model, Method::Exact, Options::default())?;
//! let engine = bel::Engine::cpu();
//! let prior = query.answer(&engine, &ClgEvidence::default())?;
//! let xray = ClgEvidence { discrete: vec![("xray".into(), "yes".into())], ..ClgEvidence::default() };
//! let posterior = query.answer(&engine, &xray)?;
//! let Model::Discrete(net) = &model else { unreachable!("asia is a discrete network") };
//! let lung = net.variable_index("lung").expect("asia has lung");
//! let yes = net.variables[lung].states.iter().position(|s| s == "yes").unwrap();
//! assert!(posterior.marginals[lung][yes] > 5.0 * prior.marginals[lung][yes]);
//! # Ok::<(), bel::BelError>(())
//! ```
//!
//! Tracking a hybrid DBN ([`dbn::hybrid::run::track`], the front door of `bel track`): a
//! sampled run of the bundled float switch, its meter and switch read, filtered by Lerner's
//! tracker with 5 hypotheses and a smoothing lag of 2, which on this model follows the exact
//! filter over every history.
//!
//! ```
//! use bel::dbn::hybrid::HybridSlice;
//! use bel::dbn::hybrid::run::{Method, track};
//!
//! let net = bel::dbn::builders::float_switch();
//! let slices: Vec<HybridSlice> = net
//!     .sample(3, 30)?
//!     .into_iter()
//!     .map(|(d, x)| HybridSlice { discrete: vec![None, Some(d[1])], continuous: vec![None, Some(x[1])] })
//!     .collect();
//! let engine = bel::Engine::cpu();
//! let tracker = track(&net, &"hybrid:5:lag=2".parse()?, &engine, 1, &slices)?;
//! let exact = track(&net, &Method::Exact, &engine, 1, &slices)?;
//! for (a, b) in tracker.marginals.iter().zip(&exact.marginals) {
//!     assert!((a[0][1] - b[0][1]).abs() < 1e-3, "P(leak): {} vs {}", a[0][1], b[0][1]);
//! }
//! # Ok::<(), bel::BelError>(())
//! ```

pub use bel_geometry as geometry;
pub use bel_host::{
    Backend, BelError, Engine, GpuOptions, Result, articulate, dbn, diagnosis, objectmap, ops, pgm, quadrature,
    registration, runtime, slam,
};
pub use bel_kernels as kernels;

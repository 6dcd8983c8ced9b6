//! Dynamic Bayesian networks: two-slice temporal networks ([`model`]), bel's JSON format for
//! them ([`json`]), seeded networks on the BAT and WATER structures ([`builders`]), exact
//! filtering and smoothing over the interface ([`exact`]), the Boyen-Koller factored
//! approximation, filtering and smoothing ([`boyen_koller`]) and for many sequences at once on
//! a backend ([`batch`]), one entry point that runs and times either ([`run`]), and learning:
//! parameters by EM ([`em`], slice by slice while tracking in [`online`]) and structure by structural EM ([`structure`]).
//!
//! Observations are one `Vec<Option<usize>>` per slice with an entry per variable (`None`:
//! not observed, whether the variable is a sensor or not); marginals are
//! `marginals[t][v][s]`. Both filters propagate each step on a junction tree of the two slices
//! compiled once, so a step costs the tree's clique tables: the exact filter's hold the whole
//! interface, Boyen-Koller's only its clusters.

pub mod batch;
pub mod boyen_koller;
pub mod builders;
pub mod em;
pub mod exact;
pub mod filter;
pub mod hidden;
pub mod hybrid;
pub mod json;
pub mod model;
pub mod online;
pub mod particle;
pub mod run;
pub mod sequences;
pub mod structure;
mod tree;

pub use batch::BkBatch;
pub use boyen_koller::{BkFilter, Clusters};
pub use exact::{ExactFilter, ExpectedCounts, Filtered, Smoothed};
pub use filter::Filter;
pub use model::{Dbn, SliceVar, TemporalCpt};
pub use online::OnlineEm;
pub use particle::ParticleFilter;
pub use run::{Method, Summary, Track, track, track_stream, track_with};

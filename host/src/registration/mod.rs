//! Mesh registration: correlated correspondence (Anguelov et al. 2004) between a model mesh and
//! a scan mesh, solved by loopy belief propagation on the `loopy_bp` kernel, and the protocol
//! that scores it on the bundled pose pairs.

pub mod benchmark;
pub mod correlated;

pub use benchmark::{Score, Task, cut, make_task, score, score_many};
pub use correlated::{CorrelatedParams, Registration, register};

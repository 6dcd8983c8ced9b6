//! bel's host side: the runtime that runs each kernel on the CPU twin or the GPU behind one
//! call ([`runtime`]), the kernel operations algorithms use ([`ops`]), and the algorithms.

pub mod articulate;
pub mod dbn;
pub mod diagnosis;
pub mod objectmap;
pub mod ops;
pub mod pgm;
pub mod quadrature;
pub mod registration;
pub mod runtime;
pub mod slam;

pub use runtime::{Backend, BelError, Engine, GpuOptions, Result};

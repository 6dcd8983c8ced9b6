//! bel: probabilistic reasoning over sensor data, with WGSL compute kernels and exact rayon CPU
//! twins. This facade re-exports the public API of the workspace crates; the `bel` binary is a
//! thin command line over it.

pub use bel_geometry as geometry;
pub use bel_host::{
    Backend, BelError, Engine, GpuOptions, Result, articulate, dbn, diagnosis, objectmap, ops, pgm, quadrature,
    registration, runtime, slam,
};
pub use bel_kernels as kernels;

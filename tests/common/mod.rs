//! Shared test helpers: the GPU engine every equivalence test uses, and seeded inputs.

// Each test binary uses a subset of the helpers.
#![allow(dead_code)]

pub mod cli;

use std::sync::OnceLock;

use bel::{Engine, GpuOptions};

/// The adapter GPU tests run on: `BEL_ADAPTER` when set, else lavapipe ("llvmpipe").
pub fn adapter() -> String {
    std::env::var("BEL_ADAPTER").ok().filter(|s| !s.is_empty()).unwrap_or_else(|| "llvmpipe".into())
}

/// A GPU engine with `opts` on the test adapter. Panics (fails the test) with a clear message
/// when no such adapter exists: a GPU test never passes by skipping.
pub fn gpu_with(mut opts: GpuOptions) -> Engine {
    opts.adapter = Some(adapter());
    Engine::gpu(&opts).unwrap_or_else(|e| {
        panic!(
            "GPU test needs the adapter {:?} and could not get it: {e}\n\
             On Debian: apt-get install -y mesa-vulkan-drivers libvulkan1 (lavapipe), or set \
             BEL_ADAPTER to a substring of a hardware adapter's name.",
            adapter()
        )
    })
}

/// The shared default GPU engine.
pub fn gpu() -> &'static Engine {
    static GPU: OnceLock<Engine> = OnceLock::new();
    GPU.get_or_init(|| gpu_with(GpuOptions::default()))
}

/// A GPU engine whose dispatch and binding limits are tiny, so windowing and grid folding run
/// on small inputs.
pub fn gpu_constrained() -> &'static Engine {
    static GPU: OnceLock<Engine> = OnceLock::new();
    GPU.get_or_init(|| {
        gpu_with(GpuOptions {
            max_workgroups_per_dim: Some(64),
            max_binding_bytes: Some(64 * 1024),
            ..GpuOptions::default()
        })
    })
}

/// Sizes around the workgroup sizes (64, 256, 1024 items per block) and past a few blocks.
pub const SIZES: &[usize] = &[1, 2, 63, 64, 65, 255, 1023, 1024, 1025, 4097, 100_003];

/// Seeded uniforms for building test inputs (CPU Philox, independent of the code under test's
/// backend).
pub fn uniforms(seed: u64, n: usize) -> Vec<f32> {
    Engine::cpu().uniforms(seed, 0, 0, n).unwrap()
}

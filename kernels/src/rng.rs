//! Buffers of uniforms and standard normals: the CPU twin of `wgsl/rng.wgsl`.
//!
//! Output `i` of a stream is lane `i % 4` of Philox block `i / 4`, so any window of a stream can
//! be produced independently (the runtime splits large fills into windows). Tolerance: none,
//! bit-identical to the GPU.

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

use crate::philox;

/// Uniform parameters of `fill_uniform` / `fill_normal` (WGSL `RngParams`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct RngParams {
    pub key_lo: u32,
    pub key_hi: u32,
    pub stream: u32,
    pub counter_lo: u32,
    pub counter_hi: u32,
    /// Philox block of the window's first thread.
    pub first_block: u32,
    /// Threads in this dispatch.
    pub blocks: u32,
    /// Valid outputs in the bound window.
    pub len: u32,
}

/// Which distribution a fill draws from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Distribution {
    Uniform,
    Normal,
}

impl Distribution {
    pub fn entry_point(self) -> &'static str {
        match self {
            Distribution::Uniform => "fill_uniform",
            Distribution::Normal => "fill_normal",
        }
    }
}

/// The four outputs of one Philox block.
#[inline]
pub fn block_values(p: &RngParams, block: u32, dist: Distribution) -> [f32; 4] {
    let w = philox::draw([p.key_lo, p.key_hi], p.stream, [p.counter_lo, p.counter_hi], block);
    match dist {
        Distribution::Uniform => w.map(philox::uniform_from_bits),
        Distribution::Normal => {
            let a = philox::box_muller(w[0], w[1]);
            let b = philox::box_muller(w[2], w[3]);
            [a[0], a[1], b[0], b[1]]
        }
    }
}

/// Twin of both entry points over the same index space: `out` is the bound window.
pub fn fill_cpu(p: &RngParams, dist: Distribution, out: &mut [f32]) {
    let len = (p.len as usize).min(out.len());
    out[..len].par_chunks_mut(4).enumerate().for_each(|(t, chunk)| {
        let v = block_values(p, p.first_block + t as u32, dist);
        chunk.copy_from_slice(&v[..chunk.len()]);
    });
}

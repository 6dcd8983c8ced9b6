use bel_kernels::rng::{Distribution, RngParams, fill_cpu};
use bel_kernels::{RNG, philox};

use crate::runtime::{Engine, Result, invalid};

/// Outputs per window granule: 256 Philox blocks, 4 KiB, keeps binding offsets aligned.
const GRANULE: usize = 1024;

impl Engine {
    /// `n` uniforms on (0, 1), output i of the stream (seed, stream, counter); bit-identical on
    /// every backend.
    pub fn uniforms(&self, seed: u64, stream: u32, counter: u64, n: usize) -> Result<Vec<f32>> {
        self.fill(Distribution::Uniform, seed, stream, counter, n)
    }

    /// `n` standard normals, addressed like [`Engine::uniforms`]; bit-identical on every backend.
    pub fn normals(&self, seed: u64, stream: u32, counter: u64, n: usize) -> Result<Vec<f32>> {
        self.fill(Distribution::Normal, seed, stream, counter, n)
    }

    fn fill(&self, dist: Distribution, seed: u64, stream: u32, counter: u64, n: usize) -> Result<Vec<f32>> {
        if n as u64 > 4 * u64::from(u32::MAX) {
            return Err(invalid(format!("{n} random numbers exceed one stream (2^34)")));
        }
        let [key_lo, key_hi] = philox::key(seed);
        let [counter_lo, counter_hi] = philox::counter_words(counter);
        let params = |start: usize, end: usize| RngParams {
            key_lo,
            key_hi,
            stream,
            counter_lo,
            counter_hi,
            first_block: (start / 4) as u32,
            blocks: (end - start).div_ceil(4) as u32,
            len: (end - start) as u32,
        };
        let cpu = |()| {
            let mut out = vec![0f32; n];
            fill_cpu(&params(0, n), dist, &mut out);
            Ok(out)
        };
        self.run((), cpu, |gpu, ()| {
            gpu.items(&RNG, dist.entry_point(), n)
                .granule(GRANULE)
                .output::<f32>(1, 1)
                .run(params, |p, _| p.blocks.div_ceil(64))
        })
    }
}

//! Throughput of [`Engine::softmax_moments`] on synthetic components, for the criterion bench
//! and for choosing a backend and rule: the cost is components x points x (d^2 + K d).

use std::time::Instant;

use super::rules::Rule;
use crate::Engine;
use crate::ops::{MomentsComponent, SoftmaxBatch};
use crate::runtime::Result;

/// Owned synthetic inputs: deterministic (a fixed integer hash, no RNG state), well-conditioned
/// Cholesky factors and moderate logits, so every component succeeds with any rule.
#[derive(Clone, Debug)]
pub struct SyntheticBatch {
    pub dim: usize,
    pub classes: usize,
    pub means: Vec<f32>,
    pub chols: Vec<f32>,
    pub components: Vec<MomentsComponent>,
    pub families: Vec<f32>,
}

impl SyntheticBatch {
    /// `components` components over 16 softmax families.
    pub fn new(dim: usize, classes: usize, components: usize) -> SyntheticBatch {
        let families = 16;
        let mut rng = bel_kernels::philox::Sequence::new(1);
        let mut next = || (2.0 * rng.uniform() - 1.0) as f32;
        let mut b = SyntheticBatch {
            dim,
            classes,
            means: Vec::with_capacity(components * dim),
            chols: Vec::with_capacity(components * dim * (dim + 1) / 2),
            components: Vec::with_capacity(components),
            families: Vec::new(),
        };
        for c in 0..components {
            b.means.extend((0..dim).map(|_| next()));
            for i in 0..dim {
                for j in 0..=i {
                    let v = next();
                    b.chols.push(if i == j { 0.8 + 0.3 * v } else { 0.2 * v });
                }
            }
            b.components.push(MomentsComponent { family: (c % families) as u32, observed: (c % classes) as u32 });
        }
        for _ in 0..families * classes * (dim + 1) {
            b.families.push(next());
        }
        b
    }

    pub fn view(&self) -> SoftmaxBatch<'_> {
        SoftmaxBatch {
            dim: self.dim,
            classes: self.classes,
            means: &self.means,
            chols: &self.chols,
            components: &self.components,
            families: &self.families,
        }
    }
}

/// One throughput measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Throughput {
    pub seconds: f64,
    pub components_per_s: f64,
    /// Rule points evaluated per second (components x points / seconds).
    pub points_per_s: f64,
}

/// Times one call of `softmax_moments` on `components` synthetic components of dimension
/// `dim` with 4 classes, after one untimed call (pipeline compilation, buffer pool warm-up).
pub fn bench_points(engine: &Engine, components: usize, rule: &Rule, dim: usize) -> Result<Throughput> {
    let batch = SyntheticBatch::new(dim, 4, components);
    let points = rule.len(dim)?;
    engine.softmax_moments(&batch.view(), rule)?;
    let t = Instant::now();
    engine.softmax_moments(&batch.view(), rule)?;
    let seconds = t.elapsed().as_secs_f64().max(1e-9);
    Ok(Throughput {
        seconds,
        components_per_s: components as f64 / seconds,
        points_per_s: (components * points) as f64 / seconds,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quadrature_bench_runs_and_every_synthetic_component_succeeds() {
        let e = Engine::cpu();
        let t = bench_points(&e, 300, &Rule::Stroud5, 8).unwrap();
        assert!(t.components_per_s > 0.0 && t.points_per_s >= t.components_per_s);
        let b = SyntheticBatch::new(8, 4, 300);
        let out = e.softmax_moments(&b.view(), &Rule::Stroud5).unwrap();
        assert!(out.status.iter().all(|&s| s == 0));
    }
}

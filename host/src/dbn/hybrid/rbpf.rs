//! Rao-Blackwellised particle filtering of a hybrid DBN (Doucet, de Freitas, Murphy and
//! Russell 2000): each particle is a sampled discrete history with the exact Gaussian of the
//! continuous state given it, kept by one Kalman filter per particle. Each step draws every
//! particle's discrete slice from the transition (observed discrete variables clamped, their
//! CPT entries weighting the particle), runs its Kalman prediction and update, multiplies its
//! weight by the continuous evidence's density, and resamples on the engine's kernels when the
//! effective sample size falls below half the particles.
//!
//! Randomness is the discrete particle filter's ([`crate::dbn::particle`]): Philox keyed by
//! the seed, a block per particle, step and four variables, and systematic resampling's offset
//! from its own stream; the weights handed to the resampler are the host's f64 ones rounded
//! once, so a seed gives the same particles on every engine. The per-particle Kalman update
//! runs on the host (rayon): its WGSL kernel is not built yet.

use bel_kernels::philox;
use bel_kernels::resample::Scheme;
use rayon::prelude::*;

use super::HybridTracker;
use super::hypothesis::{self, Hypothesis, check_gaussians, check_slice, continuous_step};
use super::model::{HybridDbn, HybridSlice};
use crate::dbn::Dbn;
use crate::dbn::particle::{Family, RESAMPLE_BELOW, RESAMPLE_STREAM, draw_slice};
use crate::runtime::{Engine, Result, invalid, limits};

pub struct Rbpf<'n> {
    net: &'n HybridDbn,
    engine: Engine,
    seed: u64,
    n: usize,
    families: [Vec<Family>; 2],
    orders: [Vec<usize>; 2],
    continuous_orders: [Vec<usize>; 2],
    particles: Vec<Hypothesis>,
    steps: usize,
    resamples: usize,
}

impl<'n> Rbpf<'n> {
    /// `particles` particles drawn from `seed`. Errors on 0 particles, more than the particle
    /// limit, and a discrete variable of more than 256 states.
    pub fn new(net: &'n HybridDbn, engine: Engine, particles: usize, seed: u64) -> Result<Rbpf<'n>> {
        net.validate()?;
        if particles == 0 || particles > u32::MAX as usize {
            return Err(invalid(format!("{particles} particles: need between 1 and 2^32 - 1")));
        }
        limits::PARTICLES.check_usize(particles, "the Rao-Blackwellised particle filter")?;
        check_gaussians(particles, net.continuous.len(), "the Rao-Blackwellised particles")?;
        let dbn = &net.discrete;
        let cards = dbn.cardinalities();
        if let Some(v) = cards.iter().position(|&k| k > 256) {
            return Err(invalid(format!(
                "variable {} has {} states; particle filtering stores at most 256",
                dbn.variables[v].name, cards[v]
            )));
        }
        let fam = |cpts: &[crate::dbn::TemporalCpt]| cpts.iter().map(|c| Family::new(c, &cards)).collect();
        Ok(Rbpf {
            net,
            engine,
            seed,
            n: particles,
            families: [fam(&dbn.prior), fam(&dbn.transition)],
            orders: [Dbn::topological_order(&dbn.prior), Dbn::topological_order(&dbn.transition)],
            continuous_orders: [net.continuous_order(false), net.continuous_order(true)],
            particles: Vec::new(),
            steps: 0,
            resamples: 0,
        })
    }

    /// How many steps resampled.
    pub fn resamples(&self) -> usize {
        self.resamples
    }
}

impl HybridTracker for Rbpf<'_> {
    fn step(&mut self, evidence: &HybridSlice) -> Result<f64> {
        check_slice(self.net, evidence)?;
        let net = self.net;
        let cards = net.discrete.cardinalities();
        let which = usize::from(self.steps > 0);
        let (families, order, corder) = (&self.families[which], &self.orders[which], &self.continuous_orders[which]);
        let key = philox::key(self.seed);
        let counter = philox::counter_words(self.steps as u64);
        let empty = Hypothesis { states: Vec::new(), log_weight: 0.0, rank: 0.0, root: 0, mean: vec![], cov: vec![] };
        let previous = &self.particles;
        let next: Vec<Hypothesis> = (0..self.n)
            .into_par_iter()
            .map(|i| {
                let h = if which == 0 { &empty } else { &previous[i] };
                let prev: Vec<u8> = h.states.iter().map(|&s| s as u8).collect();
                let mut x = vec![0u8; cards.len()];
                let rng = (key, counter, i as u32);
                let log_p = draw_slice((families, order, &cards), &prev, &mut x, &evidence.discrete, |_| true, rng);
                let states: Vec<usize> = x.iter().map(|&s| usize::from(s)).collect();
                if log_p == f64::NEG_INFINITY {
                    return Ok(Hypothesis { states, log_weight: log_p, rank: log_p, root: 0, ..h.clone() });
                }
                let (mean, cov, log_density) = continuous_step(net, h, &states, corder, evidence, which == 1)?;
                let log_weight = h.log_weight + log_p + log_density;
                Ok(Hypothesis { states, log_weight, rank: log_weight, root: 0, mean, cov })
            })
            .collect::<Result<_>>()?;
        let mut next = next;
        if next.iter().all(|h| h.log_weight == f64::NEG_INFINITY) {
            return Err(invalid(format!(
                "slice {}: every one of the {} particles has weight 0 under the evidence",
                self.steps, self.n
            )));
        }
        // The previous weights were normalised, so the new total is the evidence's likelihood.
        let log_total = hypothesis::renormalise(&mut next);
        let weights: Vec<f64> = next.iter().map(|h| h.log_weight.exp()).collect();
        let ess = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        self.particles = next;
        self.steps += 1;
        if ess < RESAMPLE_BELOW * self.n as f64 {
            let w32: Vec<f32> = weights.iter().map(|&w| w as f32).collect();
            let anc = self.engine.resample(&w32, Scheme::Systematic, self.seed, RESAMPLE_STREAM, self.steps as u64)?;
            let uniform = -(self.n as f64).ln();
            self.particles = anc
                .iter()
                .map(|&a| Hypothesis { log_weight: uniform, rank: uniform, ..self.particles[a as usize].clone() })
                .collect();
            self.resamples += 1;
        }
        Ok(log_total)
    }

    fn hypotheses(&self) -> usize {
        self.n
    }

    mixture_answers!(particles);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::builders::manoeuvring_target;
    use crate::dbn::hybrid::HistoryFilter;

    fn slices(net: &HybridDbn, seed: u64, steps: usize) -> Vec<HybridSlice> {
        net.sample(seed, steps)
            .unwrap()
            .into_iter()
            .map(|(_, x)| HybridSlice { discrete: vec![None], continuous: vec![None, None, Some(x[2])] })
            .collect()
    }

    /// Over 40 filter seeds of 400 particles, the mean RBPF estimate of each mode marginal at
    /// every step is within five standard errors of the exact filter's.
    #[test]
    fn rbpf_converges_to_exact() {
        let net = manoeuvring_target();
        let run = slices(&net, 7, 6);
        let mut exact = HistoryFilter::new(&net, 10_000).unwrap();
        let truth: Vec<Vec<f64>> = run
            .iter()
            .map(|s| {
                exact.step(s).unwrap();
                exact.discrete_marginals()[0].clone()
            })
            .collect();
        let seeds = 40;
        let estimates: Vec<Vec<Vec<f64>>> = (0..seeds)
            .map(|seed| {
                let mut f = Rbpf::new(&net, Engine::cpu(), 400, seed).unwrap();
                run.iter()
                    .map(|s| {
                        f.step(s).unwrap();
                        f.discrete_marginals()[0].clone()
                    })
                    .collect()
            })
            .collect();
        for (t, p) in truth.iter().enumerate() {
            for (s, &exact) in p.iter().enumerate() {
                let xs: Vec<f64> = estimates.iter().map(|e| e[t][s]).collect();
                let mean = xs.iter().sum::<f64>() / seeds as f64;
                let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (seeds - 1) as f64;
                let se = (var / seeds as f64).sqrt().max(1e-6);
                assert!((mean - exact).abs() < 5.0 * se, "t {t} s {s}: {mean} vs {exact} (se {se})");
            }
        }
    }

    /// A seed gives the same particles twice; an observed mode is followed exactly; bad
    /// sizes are errors.
    #[test]
    fn rbpf_is_reproducible_and_checks_its_inputs() {
        let net = manoeuvring_target();
        let run = slices(&net, 3, 8);
        let go = |seed| {
            let mut f = Rbpf::new(&net, Engine::cpu(), 50, seed).unwrap();
            run.iter().map(|s| f.step(s).unwrap()).collect::<Vec<f64>>()
        };
        assert_eq!(go(1), go(1));
        assert_ne!(go(1), go(2));
        let mut f = Rbpf::new(&net, Engine::cpu(), 20, 1).unwrap();
        for s in &run {
            let clamped = HybridSlice { discrete: vec![Some(2)], ..s.clone() };
            f.step(&clamped).unwrap();
            let m = &f.discrete_marginals()[0];
            assert!(m[0] == 0.0 && m[1] == 0.0 && (m[2] - 1.0).abs() < 1e-12, "{m:?}");
        }
        assert!(Rbpf::new(&net, Engine::cpu(), 0, 1).is_err());
        // 1,000 particles of 600 continuous variables are 3.6e8 entries: past the table limit
        // before anything is allocated.
        let wide = crate::dbn::builders::random_hybrid(1, 1, 300);
        let err = Rbpf::new(&wide, Engine::cpu(), 1000, 1).err().unwrap().to_string();
        assert!(err.contains("Gaussians of the Rao-Blackwellised particles"), "{err}");
        assert!(f.step(&HybridSlice { discrete: vec![None], continuous: vec![None] }).is_err());
    }
}

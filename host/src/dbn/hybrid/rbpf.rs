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
//! once, so a seed gives the same particles on every engine.
//!
//! On a linear model every particle's Kalman prediction and update is one item of the engine's
//! Kalman batch ([`Engine::kalman_step`], f32 on either backend, the same arithmetic), against
//! the linear-Gaussian system of its drawn discrete slice ([`super::systems`]);
//! [`step_batch`] puts the particles of many filters, one per sequence, into one batch; a
//! slice that reads softmax sensors then tilts each particle's Gaussian by their readings on
//! the host in f64. A model with nonlinear terms is predicted on the host in f64, each
//! particle linearised at its own moments.

use bel_kernels::philox;
use bel_kernels::resample::Scheme;
use rayon::prelude::*;

use super::HybridTracker;
use super::hypothesis::{self, Hypothesis, check_gaussians, check_slice, continuous_step};
use super::kalman_batch::{Conditioned, Gathered, unpack};
use super::model::{HybridDbn, HybridSlice};
use super::systems::Systems;
use crate::dbn::Dbn;
use crate::dbn::particle::{Family, RESAMPLE_BELOW, RESAMPLE_STREAM, draw_slice};
use crate::runtime::{BelError, Engine, Result, invalid, limits};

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
    /// The linear-Gaussian systems met so far; `None` for a model with nonlinear terms.
    systems: Option<Systems>,
}

/// One particle's draw of its discrete slice: the states and the log-probability of the
/// clamped (observed) entries.
type Draw = (Vec<usize>, f64);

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
            systems: Systems::of(net),
        })
    }

    /// How many steps resampled.
    pub fn resamples(&self) -> usize {
        self.resamples
    }
}

impl Rbpf<'_> {
    /// Every particle's discrete slice, drawn from the transition (observed entries clamped).
    fn draw(&self, evidence: &HybridSlice) -> Vec<Draw> {
        let cards = self.net.discrete.cardinalities();
        let which = usize::from(self.steps > 0);
        let (families, order) = (&self.families[which], &self.orders[which]);
        let key = philox::key(self.seed);
        let counter = philox::counter_words(self.steps as u64);
        (0..self.n)
            .into_par_iter()
            .map(|i| {
                let prev: Vec<u8> =
                    if which == 0 { Vec::new() } else { self.particles[i].states.iter().map(|&s| s as u8).collect() };
                let mut x = vec![0u8; cards.len()];
                let rng = (key, counter, i as u32);
                let log_p = draw_slice(
                    (families, order, &cards),
                    &prev,
                    &mut x,
                    &evidence.discrete[..cards.len()],
                    |_| true,
                    rng,
                );
                (x.iter().map(|&s| usize::from(s)).collect(), log_p)
            })
            .collect()
    }

    /// The host path: each particle's prediction and update in f64 (`continuous_step`).
    fn condition_on_host(&self, draws: &[Draw], evidence: &HybridSlice) -> Result<Vec<Option<Conditioned>>> {
        let transition = self.steps > 0;
        let corder = &self.continuous_orders[usize::from(transition)];
        let start = Hypothesis::empty();
        draws
            .par_iter()
            .enumerate()
            .map(|(i, (states, log_p))| {
                if *log_p == f64::NEG_INFINITY {
                    return Ok(None);
                }
                let h = if transition { &self.particles[i] } else { &start };
                continuous_step(self.net, h, states, corder, evidence, transition).map(Some)
            })
            .collect()
    }

    /// Appends this filter's particles to a Kalman batch.
    fn gather(&mut self, draws: &[Draw], evidence: &HybridSlice, batch: &mut Gathered) {
        let systems = self.systems.as_mut().expect("the kernel path has systems");
        let transition = self.steps > 0;
        let particles = &self.particles;
        let starts = draws.iter().enumerate().map(|(i, (d, _))| {
            (d.as_slice(), transition.then(|| (particles[i].mean.as_slice(), particles[i].cov.as_slice())))
        });
        batch.push(self.net, systems, evidence, transition, starts);
    }

    /// Weights the particles by what the step gave them and normalises. Returns the evidence's
    /// log-likelihood, and the weights to resample by when the effective sample size fell below
    /// the threshold.
    fn weigh(&mut self, draws: Vec<Draw>, conditioned: Vec<Option<Conditioned>>) -> Result<(f64, Option<Vec<f32>>)> {
        let which = self.steps > 0;
        let mut next: Vec<Hypothesis> = draws
            .into_par_iter()
            .zip(conditioned)
            .enumerate()
            .map(|(i, ((states, log_p), c))| {
                let prior = if which { self.particles[i].log_weight } else { 0.0 };
                match c {
                    Some((mean, cov, log_density)) if log_p > f64::NEG_INFINITY => {
                        let log_weight = prior + log_p + log_density;
                        Hypothesis { states, log_weight, rank: log_weight, root: 0, mean, cov }
                    }
                    _ => {
                        let (mean, cov) = if which {
                            (self.particles[i].mean.clone(), self.particles[i].cov.clone())
                        } else {
                            (vec![], vec![])
                        };
                        Hypothesis {
                            states,
                            log_weight: f64::NEG_INFINITY,
                            rank: f64::NEG_INFINITY,
                            root: 0,
                            mean,
                            cov,
                        }
                    }
                }
            })
            .collect();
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
        let resample = ess < RESAMPLE_BELOW * self.n as f64;
        Ok((log_total, resample.then(|| weights.iter().map(|&w| w as f32).collect())))
    }

    /// Systematic resampling on the engine by `weights` (the host's f64 weights rounded once).
    fn resample(&mut self, weights: &[f32]) -> Result<()> {
        let anc = self.engine.resample(weights, Scheme::Systematic, self.seed, RESAMPLE_STREAM, self.steps as u64)?;
        let uniform = -(self.n as f64).ln();
        let old = &self.particles;
        self.particles = anc
            .par_iter()
            .map(|&a| Hypothesis { log_weight: uniform, rank: uniform, ..old[a as usize].clone() })
            .collect();
        self.resamples += 1;
        Ok(())
    }
}

/// Advances every filter by one slice, `evidence[i]` for `filters[i]` (all of one model, on
/// one engine): on a linear model the particles of every filter go through the engine in one
/// Kalman batch. Returns each filter's `ln P(slice | earlier evidence)`; an error comes with
/// the position of the filter whose input caused it (0 for the engine's own).
pub fn step_batch(
    filters: &mut [&mut Rbpf<'_>],
    evidence: &[&HybridSlice],
) -> std::result::Result<Vec<f64>, (usize, BelError)> {
    assert_eq!(filters.len(), evidence.len(), "one slice per filter");
    let at = |k: usize| move |e: BelError| (k, e);
    for (k, (f, e)) in filters.iter().zip(evidence).enumerate() {
        check_slice(f.net, e).map_err(at(k))?;
    }
    let draws: Vec<Vec<Draw>> = filters.par_iter().zip(evidence).map(|(f, e)| f.draw(e)).collect();
    let kernel = filters.iter().all(|f| f.systems.is_some() && !f.net.continuous.is_empty());
    let conditioned: Vec<Vec<Option<Conditioned>>> = if kernel && !filters.is_empty() {
        let slots = Gathered::slots_for(evidence);
        let (net, items) = (filters[0].net, draws.iter().map(Vec::len).sum::<usize>());
        let mut batch = Gathered::new(slots, items, net.continuous.len());
        for ((f, d), e) in filters.iter_mut().zip(&draws).zip(evidence) {
            f.gather(d, e, &mut batch);
        }
        let out = batch.run(&filters[0].engine, net.continuous.len()).map_err(at(0))?;
        let firsts: Vec<usize> = draws.iter().scan(0, |at, d| Some(std::mem::replace(at, *at + d.len()))).collect();
        let parts = draws.par_iter().zip(evidence).zip(firsts).enumerate();
        parts
            .map(|(k, ((d, e), first))| {
                let live: Vec<bool> = d.iter().map(|(_, log_p)| *log_p > f64::NEG_INFINITY).collect();
                let states: Vec<&[usize]> = d.iter().map(|(s, _)| s.as_slice()).collect();
                unpack(net, (&live, &states, filters[k].steps > 0), e, (&out, first, slots)).map_err(at(k))
            })
            .collect::<std::result::Result<_, _>>()?
    } else {
        let host = filters.par_iter().zip(&draws).zip(evidence).enumerate();
        host.map(|(k, ((f, d), e))| f.condition_on_host(d, e).map_err(at(k))).collect::<std::result::Result<_, _>>()?
    };
    let weighed: Vec<(f64, Option<Vec<f32>>)> = filters
        .par_iter_mut()
        .zip(draws)
        .zip(conditioned)
        .enumerate()
        .map(|(k, ((f, d), c))| f.weigh(d, c).map_err(at(k)))
        .collect::<std::result::Result<_, _>>()?;
    // Resampling runs on the engine, one filter at a time.
    let mut logs = Vec::with_capacity(filters.len());
    for (k, (f, (log, weights))) in filters.iter_mut().zip(weighed).enumerate() {
        if let Some(w) = weights {
            f.resample(&w).map_err(at(k))?;
        }
        logs.push(log);
    }
    Ok(logs)
}

impl HybridTracker for Rbpf<'_> {
    fn step(&mut self, evidence: &HybridSlice) -> Result<f64> {
        step_batch(&mut [self], &[evidence]).map(|logs| logs[0]).map_err(|(_, e)| e)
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

//! Particle filtering of a 2TBN: a set of `N` full slice assignments with log-weights.
//!
//! Each step samples every particle's slice in topological order from the CPTs (the prior for
//! slice 0, the transition after), given the particle's previous slice, and weights it by the
//! slice's evidence. Two proposals:
//! - **bootstrap**: every variable that is not a sensor ([`super::SliceVar::observed`]) is
//!   drawn from its CPT, observed or not, and the weight is the sensors' likelihood
//!   `prod P(y_v | parents)` times, for an observed non-sensor variable, the indicator that the
//!   draw hit its value: the transition is the proposal and the evidence only reweights it.
//! - **likelihood weighting**: every observed variable, sensor or not, is clamped to its value
//!   and the weight is the product of their CPT entries, so an observed hidden variable costs
//!   no particles (bootstrap discards the ones that missed it).
//!
//! With only sensor readings observed (what [`Dbn::observations`] gives) the two coincide.
//!
//! An [`Engine`]'s kernels compute the effective sample size (`normalize_log_weights`) and,
//! when it drops below `N / 2`, the systematic resampling's ancestors (`resample`). Draws come
//! from Philox keyed by the seed, and the weights handed to the resampler, the estimates and
//! the log-likelihood are computed here in f64, in the same order on every machine: a GPU's
//! `exp` differs from the CPU's by ulps, and the resampler is identical across engines only
//! for identical weights. A seed therefore gives the same particles on a CPU and a GPU engine.

use bel_kernels::philox;
use bel_kernels::resample::Scheme;
use rayon::prelude::*;

use super::model::{Dbn, TemporalCpt};
use crate::runtime::{Engine, Result, invalid, limits};

/// Philox stream of the resampling offsets; the slice draws use [`DRAW_STREAM`] onwards.
pub const RESAMPLE_STREAM: u32 = 15;
/// Variable `v`'s uniform at slice `t` for particle `i` is word `v % 4` of
/// `draw(key(seed), DRAW_STREAM + v / 4, counter_words(t), i)`: one Philox block per particle
/// and four variables.
pub const DRAW_STREAM: u32 = 16;
/// Resample when the effective sample size falls below this fraction of `N`.
pub const RESAMPLE_BELOW: f64 = 0.5;

/// One CPT with the multipliers that turn the parents' states into its row.
#[derive(Clone, Debug)]
pub(crate) struct Family {
    /// `(parent, in previous slice, stride)`.
    parents: Vec<(usize, bool, usize)>,
    table: Vec<f64>,
}

impl Family {
    pub(crate) fn new(cpt: &TemporalCpt, cards: &[usize]) -> Family {
        let list: Vec<(usize, bool)> =
            cpt.previous.iter().map(|&p| (p, true)).chain(cpt.current.iter().map(|&p| (p, false))).collect();
        let mut stride = 1;
        let mut parents = vec![(0, false, 0); list.len()];
        for (slot, &(p, prev)) in parents.iter_mut().zip(&list).rev() {
            *slot = (p, prev, stride);
            stride *= cards[p];
        }
        Family { parents, table: cpt.table.clone() }
    }

    fn row(&self, previous: &[u8], current: &[u8]) -> usize {
        self.parents.iter().map(|&(p, prev, s)| s * usize::from(if prev { previous[p] } else { current[p] })).sum()
    }
}

/// Draws particle `index`'s slice `x` variable by variable in `order` from its CPT row (the
/// slice's `families`, the variables' `cards`) given
/// the previous slice `prev` (empty in slice 0) and the slice so far; a variable observed and
/// `clamped` is set to its observation and its CPT entry joins the weight, one observed but
/// not clamped is drawn and the weight is 0 unless the draw hit it. Variable `v`'s uniform is
/// word `v % 4` of Philox block `DRAW_STREAM + v / 4` at `(key, counter, index)`. Returns the
/// log of the weight factor.
pub(crate) fn draw_slice(
    (families, order, cards): (&[Family], &[usize], &[usize]),
    prev: &[u8],
    x: &mut [u8],
    observation: &[Option<usize>],
    clamped: impl Fn(usize) -> bool,
    (key, counter, index): ([u32; 2], [u32; 2], u32),
) -> f64 {
    // The Philox block of the last variable group drawn: a block serves four variables.
    let mut cached = (u32::MAX, [0u32; 4]);
    let mut l = 0.0f64;
    for &v in order {
        let f = &families[v];
        let k = cards[v];
        let row = &f.table[f.row(prev, x) * k..][..k];
        x[v] = match observation[v].filter(|_| clamped(v)) {
            Some(s) => {
                l += row[s].ln();
                s as u8
            }
            None => {
                let block = DRAW_STREAM + (v / 4) as u32;
                if cached.0 != block {
                    cached = (block, philox::draw(key, block, counter, index));
                }
                let u = f64::from(cached.1[v % 4]) / 4294967296.0;
                let mut acc = 0.0;
                let s = row
                    .iter()
                    .position(|&p| {
                        acc += p;
                        u < acc
                    })
                    .unwrap_or(k - 1);
                if let Some(o) = observation[v]
                    && o != s
                {
                    l = f64::NEG_INFINITY;
                }
                s as u8
            }
        };
    }
    l
}

/// A particle filter over one observation sequence, a slice at a time.
pub struct ParticleFilter<'e> {
    engine: &'e Engine,
    cards: Vec<usize>,
    sensor: Vec<bool>,
    families: [Vec<Family>; 2],
    orders: [Vec<usize>; 2],
    n: usize,
    likelihood_weighted: bool,
    seed: u64,
    /// `states[i * vars + v]`: particle `i`'s state of variable `v` in the last slice.
    states: Vec<u8>,
    scratch: Vec<u8>,
    /// Log-weights relative to the largest, `0` right after a resampling.
    logw: Vec<f32>,
    t: u64,
    marginals: Vec<Vec<f64>>,
    log_likelihood: f64,
    resamples: usize,
    ancestry: u64,
}

impl<'e> ParticleFilter<'e> {
    /// `particles` particles drawn with `seed`. Errors on an invalid network, no particles, or a
    /// variable with more than 256 states (particles store one byte per variable).
    pub fn new(
        dbn: &Dbn,
        engine: &'e Engine,
        particles: usize,
        likelihood_weighted: bool,
        seed: u64,
    ) -> Result<ParticleFilter<'e>> {
        dbn.validate()?;
        if particles == 0 || particles > u32::MAX as usize {
            return Err(invalid(format!("{particles} particles: need between 1 and 2^32 - 1")));
        }
        limits::PARTICLES.check_usize(particles, "the particle filter")?;
        let cards = dbn.cardinalities();
        if let Some(v) = cards.iter().position(|&k| k > 256) {
            return Err(invalid(format!(
                "variable {} has {} states; particle filtering stores at most 256",
                dbn.variables[v].name, cards[v]
            )));
        }
        let fam = |cpts: &[TemporalCpt]| cpts.iter().map(|c| Family::new(c, &cards)).collect();
        Ok(ParticleFilter {
            engine,
            sensor: dbn.variables.iter().map(|v| v.observed).collect(),
            families: [fam(&dbn.prior), fam(&dbn.transition)],
            orders: [Dbn::topological_order(&dbn.prior), Dbn::topological_order(&dbn.transition)],
            n: particles,
            likelihood_weighted,
            seed,
            states: vec![0; particles * cards.len()],
            scratch: vec![0; particles * cards.len()],
            logw: vec![0.0; particles],
            cards,
            t: 0,
            marginals: Vec::new(),
            log_likelihood: 0.0,
            resamples: 0,
            ancestry: 0xcbf2_9ce4_8422_2325,
        })
    }

    /// Advances by one slice; returns the estimate of `log P(y_t | y_0..y_{t-1})`. Errors on an
    /// observation of the wrong shape and when every particle has weight 0.
    pub fn step(&mut self, observation: &[Option<usize>]) -> Result<f64> {
        let vars = self.cards.len();
        if observation.len() != vars {
            return Err(invalid(format!("observation has {} entries for {vars} variables", observation.len())));
        }
        if let Some((v, s)) =
            observation.iter().enumerate().find_map(|(v, s)| s.filter(|&s| s >= self.cards[v]).map(|s| (v, s)))
        {
            return Err(invalid(format!("observation: state {s} of variable {v}, which has {} states", self.cards[v])));
        }
        let first = self.t == 0;
        let which = usize::from(!first);
        let (families, order) = (&self.families[which], &self.orders[which]);
        let key = philox::key(self.seed);
        let counter = philox::counter_words(self.t);
        let (sensor, lw, cards) = (&self.sensor, self.likelihood_weighted, &self.cards);
        let previous = &self.states;
        // The incremental log-weight of each particle, in f64 then rounded once.
        let mut dlogw = vec![0f32; self.n];
        self.scratch.par_chunks_mut(vars).zip(dlogw.par_iter_mut()).enumerate().for_each(|(i, (x, dl))| {
            let prev = if first { &[][..] } else { &previous[i * vars..(i + 1) * vars] };
            let l = draw_slice(
                (families, order, cards),
                prev,
                x,
                observation,
                |v| lw || sensor[v],
                (key, counter, i as u32),
            );
            *dl = l as f32;
        });
        std::mem::swap(&mut self.states, &mut self.scratch);
        let before = log_sum_exp(&self.logw);
        for (l, d) in self.logw.iter_mut().zip(&dlogw) {
            *l += d;
        }
        let after = log_sum_exp(&self.logw);
        if !after.is_finite() {
            return Err(invalid(format!(
                "slice {}: every one of the {} particles has weight 0 under the evidence",
                self.t, self.n
            )));
        }
        let increment = after - before;
        self.log_likelihood += increment;
        // Estimates from the weighted particles, before resampling adds noise.
        let top = self.logw.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        for l in &mut self.logw {
            *l -= top;
        }
        let w: Vec<f64> = self.logw.iter().map(|&l| f64::from(l).exp()).collect();
        let total: f64 = w.iter().sum();
        self.marginals = self.cards.iter().map(|&k| vec![0.0; k]).collect();
        for (x, &w) in self.states.chunks_exact(vars).zip(&w) {
            for (m, &s) in self.marginals.iter_mut().zip(x) {
                m[usize::from(s)] += w / total;
            }
        }
        // The engine's reduction decides whether to resample (its ESS agrees across engines to
        // far better than any threshold crossing needs). The weights it resamples are the
        // host's f64 ones rounded once: the GPU's `exp` differs from the CPU's by ulps, and
        // resampling is identical on every engine only for identical weights.
        let normalized = self.engine.normalize_log_weights(&self.logw)?;
        if f64::from(normalized.ess) < RESAMPLE_BELOW * self.n as f64 {
            let weights: Vec<f32> = w.iter().map(|&x| (x / total) as f32).collect();
            let anc = self.engine.resample(&weights, Scheme::Systematic, self.seed, RESAMPLE_STREAM, self.t)?;
            for (i, &a) in anc.iter().enumerate() {
                let a = a as usize;
                self.scratch[i * vars..(i + 1) * vars].copy_from_slice(&self.states[a * vars..(a + 1) * vars]);
                self.ancestry = (self.ancestry ^ u64::from(a as u32)).wrapping_mul(0x100_0000_01b3);
            }
            std::mem::swap(&mut self.states, &mut self.scratch);
            self.logw.fill(0.0);
            self.resamples += 1;
        }
        self.t += 1;
        Ok(increment)
    }

    /// Every variable's estimated filtered marginal after the last step (an observed one's is
    /// its one-hot observation under likelihood weighting, and for a sensor either way).
    pub fn marginals(&self) -> &[Vec<f64>] {
        &self.marginals
    }

    /// The estimate of `log P(y_0..y_t)`: the sum of the log mean incremental weights.
    pub fn log_likelihood(&self) -> f64 {
        self.log_likelihood
    }

    /// How many steps resampled.
    pub fn resamples(&self) -> usize {
        self.resamples
    }

    /// An FNV-1a digest of every ancestor index drawn so far: equal digests mean equal
    /// resampling decisions, which is how CPU and GPU runs are compared.
    pub fn ancestry_digest(&self) -> u64 {
        self.ancestry
    }
}

/// `ln sum exp(l)` in f64, in index order: the same on every machine.
fn log_sum_exp(l: &[f32]) -> f64 {
    let top = l.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if top == f32::NEG_INFINITY {
        return f64::NEG_INFINITY;
    }
    let top = f64::from(top);
    top + l.iter().map(|&x| (f64::from(x) - top).exp()).sum::<f64>().ln()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::builders::water;
    use crate::dbn::exact::filter;
    use crate::dbn::exact::tests::tiny;

    fn run(dbn: &Dbn, obs: &[Vec<Option<usize>>], n: usize, lw: bool, seed: u64) -> (Vec<Vec<Vec<f64>>>, f64) {
        let engine = Engine::cpu();
        let mut f = ParticleFilter::new(dbn, &engine, n, lw, seed).unwrap();
        let mut out = Vec::new();
        for o in obs {
            f.step(o).unwrap();
            out.push(f.marginals().to_vec());
        }
        (out, f.log_likelihood())
    }

    /// Mean absolute error over the hidden variables' states (an observed one is exact either
    /// way and would only dilute the error).
    fn mean_abs_error(dbn: &Dbn, a: &[Vec<Vec<f64>>], b: &[Vec<Vec<f64>>]) -> f64 {
        let hidden = |m: &[Vec<f64>]| -> Vec<f64> {
            m.iter().zip(&dbn.variables).filter(|(_, v)| !v.observed).flat_map(|(p, _)| p.clone()).collect()
        };
        let d: Vec<f64> = a
            .iter()
            .zip(b)
            .flat_map(|(x, y)| hidden(x).into_iter().zip(hidden(y)).map(|(p, q)| (p - q).abs()))
            .collect();
        d.iter().sum::<f64>() / d.len() as f64
    }

    /// On WATER the estimates converge to the exact filter's as the particles grow, at about
    /// the Monte Carlo rate; the log-likelihood estimate too.
    #[test]
    fn particle_marginals_converge_to_exact_filtering() {
        let dbn = water(5).unwrap();
        let obs = dbn.observations(&dbn.sample(2, 30).unwrap());
        let exact = filter(&dbn, &obs).unwrap();
        for lw in [false, true] {
            let mut errors = Vec::new();
            for n in [100, 1000, 10_000] {
                let (m, ll) = run(&dbn, &obs, n, lw, 9);
                let e = mean_abs_error(&dbn, &m, &exact.marginals);
                println!(
                    "WATER PF ({}), {n} particles: mean abs marginal error {e:.5}, log-likelihood {ll:.3} (exact {:.3})",
                    if lw { "likelihood weighted" } else { "bootstrap" },
                    exact.log_likelihood
                );
                errors.push(e);
                if n == 10_000 {
                    assert!((ll - exact.log_likelihood).abs() < 0.5, "{ll} vs {}", exact.log_likelihood);
                }
            }
            assert!(errors[2] < 0.02, "{errors:?}");
            assert!(errors[2] < errors[0] / 3.0, "no convergence: {errors:?}");
        }
    }

    /// Observing a hidden variable: likelihood weighting clamps it, bootstrap keeps only the
    /// particles that drew it; both agree with the exact filter, and a seed repeats the run.
    #[test]
    fn observed_hidden_variables_are_clamped_or_rejected() {
        let dbn = tiny(3);
        let traj = dbn.sample(4, 20).unwrap();
        let mut obs = dbn.observations(&traj);
        for (t, o) in obs.iter_mut().enumerate() {
            if t % 3 == 0 {
                o[0] = Some(traj[t][0]);
            }
        }
        let exact = filter(&dbn, &obs).unwrap();
        for lw in [false, true] {
            let (m, ll) = run(&dbn, &obs, 20_000, lw, 1);
            let e = mean_abs_error(&dbn, &m, &exact.marginals);
            assert!(e < 0.02, "lw {lw}: {e}");
            assert!((ll - exact.log_likelihood).abs() < 0.2, "lw {lw}: {ll} vs {}", exact.log_likelihood);
            for (t, mt) in m.iter().enumerate().step_by(3) {
                assert!((mt[0][traj[t][0]] - 1.0).abs() < 1e-9, "observed A at {t}");
            }
            assert_eq!(run(&dbn, &obs, 500, lw, 8), run(&dbn, &obs, 500, lw, 8));
            assert_ne!(run(&dbn, &obs, 500, lw, 8).1, run(&dbn, &obs, 500, lw, 9).1);
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let dbn = tiny(1);
        let engine = Engine::cpu();
        assert!(ParticleFilter::new(&dbn, &engine, 0, false, 1).is_err());
        let mut f = ParticleFilter::new(&dbn, &engine, 10, true, 1).unwrap();
        assert!(f.step(&[None]).is_err());
        assert!(f.step(&[None, Some(3), None]).unwrap_err().to_string().contains("state 3"));
    }
}

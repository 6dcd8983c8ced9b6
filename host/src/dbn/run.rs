//! One entry point that runs a filter over a sequence and times it, for the command line and
//! for comparisons between methods.

use std::time::Instant;

use super::boyen_koller::{BkFilter, Clusters, kl_divergence, resolve_clusters};
use super::exact::ExactFilter;
use super::filter::Filter;
use super::model::Dbn;
use super::particle::ParticleFilter;
use crate::runtime::{Engine, Result, invalid};

/// Above this many interface entries [`track`] does not run the exact filter beside an
/// approximation (1 Mi entries, 8 MiB per table).
pub const MAX_KL_ENTRIES: usize = 1 << 20;

/// Which filter [`track`] runs.
#[derive(Clone, Debug, PartialEq)]
pub enum Method {
    Exact,
    Bk(Clusters),
    /// A particle filter ([`ParticleFilter`]) with this many particles; bootstrap proposals,
    /// or clamped evidence when `likelihood_weighted`.
    Pf {
        particles: usize,
        likelihood_weighted: bool,
    },
}

impl Method {
    /// `exact`; `bk` (clusters found automatically, cliques up to 16 entries), `bk:ff` (fully
    /// factored), `bk:whole`, `bk:auto:N` or `bk:A+B,C+D` (named clusters, checked against
    /// `dbn`); `pf:N` or `pf:N:lw` (likelihood-weighted proposals).
    pub fn parse(dbn: &Dbn, text: &str) -> Result<Method> {
        let bad = || invalid(format!("unknown method {text:?}: exact, bk[:ff|auto|auto:N|A+B,C+D] or pf:N[:lw]"));
        let (head, rest) = text.split_once(':').unwrap_or((text, ""));
        match head {
            "exact" if rest.is_empty() => Ok(Method::Exact),
            "bk" => {
                let clusters = match rest {
                    "" | "auto" => Clusters::Auto { max_entries: 16 },
                    "ff" => Clusters::FullyFactored,
                    "whole" => Clusters::Whole,
                    r if r.starts_with("auto:") => {
                        Clusters::Auto { max_entries: r[5..].parse().ok().filter(|&n| n > 0).ok_or_else(bad)? }
                    }
                    groups => Clusters::Named(
                        groups.split(',').map(|g| g.split('+').map(|s| s.trim().to_string()).collect()).collect(),
                    ),
                };
                resolve_clusters(dbn, &clusters)?;
                Ok(Method::Bk(clusters))
            }
            "pf" => {
                let (n, lw) = rest.split_once(':').unwrap_or((rest, ""));
                let particles = n.parse().ok().filter(|&n| n > 0).ok_or_else(bad)?;
                match lw {
                    "" => Ok(Method::Pf { particles, likelihood_weighted: false }),
                    "lw" => Ok(Method::Pf { particles, likelihood_weighted: true }),
                    _ => Err(bad()),
                }
            }
            _ => Err(bad()),
        }
    }
}

/// A filter's run over a sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    /// `marginals[t][v][s]`: every variable's filtered marginal at slice `t`.
    pub marginals: Vec<Vec<Vec<f64>>>,
    /// The (estimated, for an approximation) log-likelihood of the sequence.
    pub log_likelihood: f64,
    /// Wall-clock seconds of the filter alone: compilation and every step (which computes the
    /// marginals), not the copying of each step's marginals into this record, which is the
    /// same for every method and would otherwise be a fifth of a factored step.
    pub seconds: f64,
    /// Per slice, `D(exact || approximation)` of the interface belief, for Boyen-Koller
    /// when the interface joint has at most [`MAX_KL_ENTRIES`] entries. A particle filter has
    /// no joint to compare (a sample's KL is infinite wherever it misses a state), so it gets
    /// the sum over variables of the marginals' `D(exact || estimate)` instead, with a 1e-12
    /// floor on the estimate.
    pub kl: Option<Vec<f64>>,
    /// Seconds spent on the exact filter and the divergences, kept out of `seconds`.
    pub kl_seconds: f64,
    /// Entries of the largest clique of one step's tree.
    pub largest_clique: usize,
}

/// Runs `method` over `observations` (one entry per variable per slice, `None` where not
/// observed); a particle filter runs on the CPU with seed 0. Errors on bad observations,
/// impossible evidence and bad clusters.
pub fn track(dbn: &Dbn, observations: &[Vec<Option<usize>>], method: &Method) -> Result<Track> {
    track_with(dbn, observations, method, &Engine::cpu(), 0)
}

/// [`track`] with the engine a particle filter's weights and resampling run on and its seed
/// (the exact and Boyen-Koller filters do not use either).
pub fn track_with(
    dbn: &Dbn,
    observations: &[Vec<Option<usize>>],
    method: &Method,
    engine: &Engine,
    seed: u64,
) -> Result<Track> {
    dbn.check_observations(observations)?;
    let mut marginals = Vec::with_capacity(observations.len());
    let mut kl = Vec::new();
    let summary = track_stream(dbn, observations.iter().cloned().map(Ok), method, engine, seed, |_, m, d| {
        marginals.push(m.to_vec());
        kl.extend(d);
        Ok(())
    })?;
    Ok(Track {
        marginals,
        log_likelihood: summary.log_likelihood,
        seconds: summary.seconds,
        kl: summary.compared.then_some(kl),
        kl_seconds: summary.kl_seconds,
        largest_clique: summary.largest_clique,
    })
}

/// What [`track_stream`] reports once the stream ends.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub steps: usize,
    pub log_likelihood: f64,
    /// As [`Track::seconds`].
    pub seconds: f64,
    /// Whether each step was compared with exact filtering (see [`Track::kl`]).
    pub compared: bool,
    pub kl_seconds: f64,
    pub largest_clique: usize,
}

/// Slices a stream is read and filtered in at a time: large enough that a chunk of
/// approximate steps runs alone (interleaved with the exact filter and the divergences, a
/// step would find its tables evicted and cost several times more), small enough that
/// memory does not grow with the stream.
pub const CHUNK: usize = 4096;

/// The filter [`track_stream`] runs.
/// [`track_with`] over a stream of slices read [`CHUNK`] at a time: `each(t, marginals, kl)`
/// gets every slice's filtered marginals as soon as its chunk is done, with its divergence
/// from exact filtering where that is computed (see [`Track::kl`]), so memory stays flat
/// however long the stream. A slice the stream fails to give, or `each`'s error, stops the
/// run.
pub fn track_stream(
    dbn: &Dbn,
    slices: impl IntoIterator<Item = Result<Vec<Option<usize>>>>,
    method: &Method,
    engine: &Engine,
    seed: u64,
    mut each: impl FnMut(usize, &[Vec<f64>], Option<f64>) -> Result<()>,
) -> Result<Summary> {
    let start = Instant::now();
    let mut f: Box<dyn Filter + '_> = match method {
        Method::Exact => Box::new(ExactFilter::new(dbn)?),
        Method::Bk(clusters) => Box::new(BkFilter::new(dbn, clusters)?),
        &Method::Pf { particles, likelihood_weighted } => {
            Box::new(ParticleFilter::new(dbn, engine, particles, likelihood_weighted, seed)?)
        }
    };
    let mut seconds = start.elapsed().as_secs_f64();
    let compared = *method != Method::Exact && exact_entries(dbn).is_some_and(|e| e <= MAX_KL_ENTRIES);
    let mut exact = if compared { Some(ExactFilter::new(dbn)?) } else { None };
    let mut again = match method {
        Method::Bk(clusters) if compared => Some(BkFilter::new(dbn, clusters)?),
        _ => None,
    };
    let mut slices = slices.into_iter();
    let (mut chunk, mut marginals, mut kl) = (Vec::with_capacity(CHUNK), Vec::new(), Vec::new());
    let (mut steps, mut kl_seconds) = (0, 0.0);
    loop {
        chunk.clear();
        for slice in slices.by_ref().take(CHUNK) {
            chunk.push(slice?);
        }
        if chunk.is_empty() {
            break;
        }
        dbn.check_observations(&chunk)?;
        marginals.resize_with(chunk.len(), Vec::new);
        for (obs, m) in chunk.iter().zip(&mut marginals) {
            let timer = Instant::now();
            f.step(obs)?;
            seconds += timer.elapsed().as_secs_f64();
            copy_into(m, f.marginals());
        }
        let timer = Instant::now();
        kl.clear();
        if let Some(exact) = exact.as_mut() {
            for (obs, m) in chunk.iter().zip(&marginals) {
                exact.step(obs)?;
                kl.push(match again.as_mut() {
                    Some(again) => {
                        again.step(obs)?;
                        exact.belief()?.map(|p| kl_divergence(&p, &again.joint()?)).transpose()?
                    }
                    None => Some(marginal_kl(exact.marginals(), m)),
                });
            }
        }
        kl_seconds += timer.elapsed().as_secs_f64();
        for (i, m) in marginals.iter().enumerate() {
            each(steps + i, m, kl.get(i).copied().flatten())?;
        }
        steps += chunk.len();
    }
    let (log_likelihood, largest_clique) = (f.log_likelihood(), f.largest_clique());
    Ok(Summary { steps, log_likelihood, seconds, compared, kl_seconds, largest_clique })
}

/// `to = from`, reusing `to`'s allocations.
fn copy_into(to: &mut Vec<Vec<f64>>, from: &[Vec<f64>]) {
    to.resize_with(from.len(), Vec::new);
    for (a, b) in to.iter_mut().zip(from) {
        a.clone_from(b);
    }
}

/// Entries of the exact belief over the interface, `None` past `usize`.
fn exact_entries(dbn: &Dbn) -> Option<usize> {
    let cards = dbn.cardinalities();
    dbn.interface().iter().try_fold(1usize, |e, &v| e.checked_mul(cards[v]))
}

/// `sum_v D(p_v || q_v)` over per-variable marginals, `q` floored at 1e-12.
fn marginal_kl(p: &[Vec<f64>], q: &[Vec<f64>]) -> f64 {
    p.iter()
        .zip(q)
        .flat_map(|(p, q)| p.iter().zip(q))
        .filter(|(p, _)| **p > 0.0)
        .map(|(p, q)| p * (p / q.max(1e-12)).ln())
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::builders::bat;

    /// Boyen & Koller's Figure 1 on BAT over 1000 slices: the KL divergence of the factored
    /// beliefs stays bounded, and a step costs a fraction of an exact one. Prints the numbers.
    #[test]
    fn bat_figure_one() {
        let dbn = bat(2024).unwrap();
        let obs = dbn.observations(&dbn.sample(1, 1000).unwrap());
        let exact = track(&dbn, &obs, &Method::Exact).unwrap();
        println!(
            "exact: {:.4} s, largest clique {} entries, log-likelihood {:.3}",
            exact.seconds, exact.largest_clique, exact.log_likelihood
        );
        for (name, clusters) in
            [("fully factored", Clusters::FullyFactored), ("auto (16 entries)", Clusters::Auto { max_entries: 16 })]
        {
            let t = track(&dbn, &obs, &Method::Bk(clusters)).unwrap();
            let kl = t.kl.as_ref().unwrap();
            let mean = kl.iter().sum::<f64>() / kl.len() as f64;
            let max = kl.iter().copied().fold(0.0, f64::max);
            println!(
                "BK {name}: {:.4} s ({:.1}x faster), largest clique {}, mean KL {mean:.5}, max KL {max:.5}, \
                 log-likelihood {:.3}, KL reporting {:.3} s",
                t.seconds,
                exact.seconds / t.seconds,
                t.largest_clique,
                t.log_likelihood,
                t.kl_seconds
            );
            assert!(max < 0.5 && mean < 0.1, "{name}: mean {mean}, max {max}");
            // The per-slice log-likelihood estimate stays close to the exact one.
            assert!((t.log_likelihood - exact.log_likelihood).abs() / 1000.0 < 0.05);
            assert!(t.largest_clique * 4 < exact.largest_clique, "{name}: cliques not smaller than the exact filter's");
        }
    }
}

//! Boyen-Koller over a batch of sequences: on the CPU it is the single-sequence filter run per
//! sequence (beliefs, overlap totals and log-likelihoods routed to the right sequence), and the
//! GPU's f32 batch on the lowered plan agrees with it within the `table_ops` tolerance.

mod common;

use bel::Engine;
use bel_host::dbn::{BkBatch, BkFilter, Clusters, Dbn, builders::bat};

type Sequence = Vec<Vec<Option<usize>>>;
/// `marginals[t][i][v][s]`: sequence `i`'s marginals after slice `t`.
type PerStep = Vec<Vec<Vec<Vec<f64>>>>;

/// Sequences sampled from `dbn`, every fifth sensor reading dropped.
fn sequences(dbn: &Dbn, count: usize, steps: usize) -> Vec<Sequence> {
    (0..count)
        .map(|i| {
            let mut obs = dbn.observations(&dbn.sample(100 + i as u64, steps).unwrap());
            for (t, slice) in obs.iter_mut().enumerate() {
                for (v, o) in slice.iter_mut().enumerate() {
                    if (t * 7 + v * 3 + i) % 5 == 0 {
                        *o = None;
                    }
                }
            }
            obs
        })
        .collect()
}

/// Per slice, every sequence's marginals, and the final log-likelihoods.
fn run_batch(engine: &Engine, dbn: &Dbn, clusters: &Clusters, seqs: &[Sequence]) -> (PerStep, Vec<f64>) {
    let mut batch = BkBatch::new(engine, dbn, clusters, seqs.len()).unwrap();
    let mut per_step = Vec::new();
    batch.run(seqs, |_, b| per_step.push(b.marginals().to_vec())).unwrap();
    (per_step, batch.log_likelihood().to_vec())
}

fn largest_difference(a: &[Vec<Vec<Vec<f64>>>], b: &[Vec<Vec<Vec<f64>>>]) -> f64 {
    let flat = |x: &[Vec<Vec<Vec<f64>>>]| -> Vec<f64> { x.iter().flatten().flatten().flatten().copied().collect() };
    let (a, b) = (flat(a), flat(b));
    assert_eq!(a.len(), b.len());
    a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

fn clusterings(dbn: &Dbn) -> Vec<Clusters> {
    let interface: Vec<String> = dbn.interface().iter().map(|&v| dbn.variables[v].name.clone()).collect();
    // Two overlapping halves: the renormalised product of BkFilter.
    let half = interface.len() / 2;
    let overlapping = vec![interface[..half + 2].to_vec(), interface[half - 2..].to_vec()];
    vec![Clusters::FullyFactored, Clusters::Auto { max_entries: 16 }, Clusters::Named(overlapping)]
}

#[test]
fn cpu_batch_is_the_single_sequence_filter() {
    let dbn = bat(1).unwrap();
    let seqs = sequences(&dbn, 6, 25);
    for clusters in clusterings(&dbn) {
        let (batch, ll) = run_batch(&Engine::cpu(), &dbn, &clusters, &seqs);
        for (i, seq) in seqs.iter().enumerate() {
            let mut f = BkFilter::new(&dbn, &clusters).unwrap();
            for (t, o) in seq.iter().enumerate() {
                f.step(o).unwrap();
                let d = largest_difference(&[vec![f.marginals().to_vec()]], &[vec![batch[t][i].clone()]]);
                assert!(d < 1e-9, "{clusters:?}: sequence {i} slice {t}: marginals differ by {d}");
            }
            let rel = (f.log_likelihood() - ll[i]).abs() / f.log_likelihood().abs();
            assert!(rel < 1e-10, "{clusters:?}: log-likelihood {} vs {}", f.log_likelihood(), ll[i]);
        }
    }
}

#[test]
fn gpu_batch_agrees_with_cpu_batch() {
    let dbn = bat(1).unwrap();
    let seqs = sequences(&dbn, 40, 20);
    for clusters in clusterings(&dbn) {
        let (cpu, cpu_ll) = run_batch(&Engine::cpu(), &dbn, &clusters, &seqs);
        let (gpu, gpu_ll) = run_batch(common::gpu(), &dbn, &clusters, &seqs);
        let d = largest_difference(&cpu, &gpu);
        assert!(d < 1e-4, "{clusters:?}: CPU and GPU marginals differ by {d}");
        for (c, g) in cpu_ll.iter().zip(&gpu_ll) {
            assert!((c - g).abs() < 1e-4 * c.abs(), "{clusters:?}: log-likelihood {c} (CPU) vs {g} (GPU)");
        }
    }
}

#[test]
fn batch_rejects_bad_input() {
    let dbn = bat(1).unwrap();
    let engine = Engine::cpu();
    let mut batch = BkBatch::new(&engine, &dbn, &Clusters::FullyFactored, 3).unwrap();
    let slice = vec![None; dbn.variables.len()];
    let err = batch.step(&[slice.clone(), slice.clone()]).unwrap_err().to_string();
    assert!(err.contains("3 sequences got 2"), "{err}");
    let mut bad = slice.clone();
    bad[0] = Some(99);
    assert!(batch.step(&[slice.clone(), bad, slice.clone()]).is_err());
    let seqs = vec![vec![slice.clone(); 4], vec![slice.clone(); 3], vec![slice; 4]];
    let err = batch.run(&seqs, |_, _| ()).unwrap_err().to_string();
    assert!(err.contains("sequence 1 has 3 slices"), "{err}");
}

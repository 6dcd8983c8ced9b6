//! The Kalman batch (`Engine::kalman_step`, `kernels/wgsl/kalman.wgsl`) on lavapipe against
//! its CPU twin, and the filters that run on it: the Rao-Blackwellised particle filter (the
//! same particles on either engine, one batch over many sequences equal to one filter each)
//! and the hypothesis trackers (the f64 host filter's answers to f32 precision).

mod common;

use bel::Engine;
use bel::dbn::builders::{float_switch, manoeuvring_target, two_tanks};
use bel::dbn::hybrid::run::{Method, track, track_many};
use bel::dbn::hybrid::sequences::HybridSequence;
use bel::dbn::hybrid::{HybridDbn, HybridSlice};
use bel::kernels::kalman::{EMPTY, state_len, system_len};
use bel::ops::{KalmanBatch, KalmanOut};

/// A batch's arrays: systems, system per item, states, observed components and values.
type Batch = (Vec<f32>, Vec<u32>, Vec<f32>, Vec<u32>, Vec<f32>);

/// A seeded batch: `systems` random stable systems of dimension `dim`, `items` items with
/// positive-definite covariances, and up to `slots` observed components each (some empty).
fn batch(seed: u64, dim: usize, systems: usize, items: usize, slots: usize) -> Batch {
    let u = common::uniforms(seed, systems * system_len(dim) + items * (state_len(dim) + 2 * slots + 1));
    let mut at = 0;
    let mut next = || {
        at += 1;
        u[at - 1]
    };
    let mut sys = Vec::new();
    for _ in 0..systems {
        let a: Vec<f32> = (0..dim * dim).map(|k| if k % (dim + 1) == 0 { 0.9 } else { 0.3 * (next() - 0.5) }).collect();
        let b: Vec<f32> = (0..dim).map(|_| next() - 0.5).collect();
        // Q = L L^T + 0.1 I with L lower-triangular.
        let l: Vec<f32> = (0..dim * dim).map(|k| if k % dim <= k / dim { next() - 0.5 } else { 0.0 }).collect();
        let q: Vec<f32> = (0..dim * dim)
            .map(|e| {
                let (i, j) = (e / dim, e % dim);
                (0..dim).map(|k| l[i * dim + k] * l[j * dim + k]).sum::<f32>() + if i == j { 0.1 } else { 0.0 }
            })
            .collect();
        sys.extend(a.into_iter().chain(b).chain(q));
    }
    let system_of: Vec<u32> = (0..items).map(|_| (next() * systems as f32) as u32 % systems as u32).collect();
    let mut states = Vec::new();
    for _ in 0..items {
        states.extend((0..dim).map(|_| 4.0 * (next() - 0.5)));
        states.extend((0..dim * dim).map(|e| if e / dim == e % dim { 0.5 + next() } else { 0.0 }));
    }
    let obs_index: Vec<u32> =
        (0..items * slots).map(|k| if next() < 0.2 { EMPTY } else { ((k % slots) * 7 % dim) as u32 }).collect();
    // Each slot observes a distinct component per item or is empty.
    let obs_index: Vec<u32> = obs_index
        .chunks(slots.max(1))
        .flat_map(|c| {
            let mut seen = Vec::new();
            c.iter()
                .map(|&x| {
                    if x == EMPTY || seen.contains(&x) {
                        EMPTY
                    } else {
                        seen.push(x);
                        x
                    }
                })
                .collect::<Vec<_>>()
        })
        .collect();
    let obs_value: Vec<f32> = (0..items * slots).map(|_| 6.0 * (next() - 0.5)).collect();
    (sys, system_of, states, obs_index, obs_value)
}

/// The engine's view of a batch's arrays.
fn view(dim: usize, slots: usize, b: &Batch) -> KalmanBatch<'_> {
    KalmanBatch { dim, systems: &b.0, system_of: &b.1, states: &b.2, observed: slots, obs_index: &b.3, obs_value: &b.4 }
}

fn run(engine: &Engine, dim: usize, slots: usize, b: &Batch) -> KalmanOut {
    engine.kalman_step(&view(dim, slots, b)).unwrap()
}

/// lavapipe gives the twin's states and innovations to f32 rounding (1e-4 of the scale) at
/// dimensions 1 to 70 (past one workgroup's 64 threads), on the default engine and on one
/// whose small binding limit splits the items into windows and folds the grid.
#[test]
fn the_gpu_batch_is_the_twin() {
    for (seed, dim, items, slots) in [(1, 1, 300, 1), (2, 4, 1000, 3), (3, 9, 257, 4), (4, 70, 20, 5), (5, 3, 600, 0)] {
        let b = batch(seed, dim, 3, items, slots);
        let cpu = run(&Engine::cpu(), dim, slots, &b);
        // 32 items of dimension 70 (the smallest aligned window) pass the small binding limit.
        let engines = if dim < 70 { vec![common::gpu(), common::gpu_constrained()] } else { vec![common::gpu()] };
        for gpu in engines {
            let got = run(gpu, dim, slots, &b);
            let scale = cpu.states.iter().fold(1.0f32, |m, x| m.max(x.abs()));
            for (k, (c, g)) in cpu.states.iter().zip(&got.states).enumerate() {
                assert!((c - g).abs() < 1e-4 * scale, "dim {dim} entry {k}: {c} vs {g}");
            }
            assert_eq!(cpu.innovations.len(), got.innovations.len());
            for (c, g) in cpu.innovations.iter().zip(&got.innovations) {
                assert!((c[0] - g[0]).abs() < 1e-4 * scale && (c[1] - g[1]).abs() < 1e-4 * scale, "{c:?} vs {g:?}");
            }
        }
        // Exact conditioning: an observed component ends at its value with no variance.
        for (i, obs) in b.3.chunks(slots.max(1)).enumerate().take(50) {
            for (k, &c) in obs.iter().enumerate().filter(|(_, c)| **c != EMPTY) {
                let st = &cpu.states[i * state_len(dim)..];
                assert_eq!(st[c as usize], b.4[i * slots + k]);
                assert_eq!(st[dim + c as usize * (dim + 1)], 0.0);
            }
        }
    }
}

/// Bad batches are errors before anything runs, on both engines.
#[test]
fn bad_batches_are_errors() {
    let (dim, slots) = (3, 2);
    let b = batch(9, dim, 2, 4, slots);
    for engine in [&Engine::cpu(), common::gpu()] {
        let base = view(dim, slots, &b);
        let go = |k: KalmanBatch| engine.kalman_step(&k).unwrap_err().to_string();
        assert!(go(KalmanBatch { dim: 0, ..base }).contains("dimension 0"));
        assert!(go(KalmanBatch { dim: 257, ..base }).contains("dimension 257"));
        assert!(go(KalmanBatch { systems: &b.0[1..], ..base }).contains("not whole systems"));
        assert!(go(KalmanBatch { states: &b.2[1..], ..base }).contains("state floats"));
        assert!(go(KalmanBatch { system_of: &[0, 1, 2, 0], ..base }).contains("item 2 names system 2 of 2"));
        let far = [0u32, 3, EMPTY, EMPTY, EMPTY, EMPTY, EMPTY, EMPTY];
        assert!(go(KalmanBatch { obs_index: &far, ..base }).contains("item 0 observes component 3 of 3"));
        let mut nan = b.2.clone();
        nan[5] = f32::NAN;
        assert!(go(KalmanBatch { states: &nan, ..base }).contains("NaN or infinite"));
    }
}

/// Seeded runs as the sensors see them.
fn observed_runs(net: &HybridDbn, runs: u64, steps: usize) -> Vec<HybridSequence> {
    (0..runs)
        .map(|r| {
            let evidence = net
                .sample(40 + r, steps)
                .unwrap()
                .into_iter()
                .map(|(d, x)| {
                    // The 2TBN's observed variables, then every softmax sensor's reading.
                    let nd = net.discrete.variables.len();
                    let own = net.discrete.variables.iter().zip(&d).map(|(v, &s)| v.observed.then_some(s));
                    HybridSlice {
                        discrete: own.chain(d[nd..].iter().map(|&s| Some(s))).collect(),
                        continuous: net.continuous.iter().zip(&x).map(|(c, &v)| c.observed.then_some(v)).collect(),
                    }
                })
                .collect();
            HybridSequence { evidence, truth: Vec::new() }
        })
        .collect()
}

/// The particle filter on lavapipe follows the CPU engine's particles: the same seeds, the
/// same resampling, and the Kalman batch equal to f32 rounding, so every step's marginals
/// agree to 1e-4 on the target and the tanks. Batched over sequences (one Kalman batch per
/// step for all of them, sequences of unequal length) it equals one filter per sequence
/// exactly on the CPU.
#[test]
fn the_particle_filter_runs_on_the_kalman_batch() {
    let rbpf = Method::Rbpf { particles: 300 };
    for net in [manoeuvring_target(), two_tanks()] {
        let mut runs = observed_runs(&net, 4, 12);
        runs[2].evidence.truncate(7);
        let cpu = track_many(&net, &rbpf, &Engine::cpu(), 5, &runs).unwrap();
        for (i, s) in runs.iter().enumerate() {
            let one = track(&net, &rbpf, &Engine::cpu(), 5 + i as u64, &s.evidence).unwrap();
            assert_eq!(one.marginals, cpu[i].marginals, "{} sequence {i}", net.discrete.name);
            assert_eq!(one.means, cpu[i].means);
            assert_eq!(one.log_likelihood, cpu[i].log_likelihood);
        }
        assert_eq!(cpu[2].marginals.len(), 7);
        let gpu = track_many(&net, &rbpf, common::gpu(), 5, &runs).unwrap();
        for (c, g) in cpu.iter().zip(&gpu) {
            for (cs, gs) in c.marginals.iter().zip(&g.marginals) {
                for (cv, gv) in cs.iter().zip(gs) {
                    for (a, b) in cv.iter().zip(gv) {
                        assert!((a - b).abs() < 1e-4, "{}: {a} vs {b}", net.discrete.name);
                    }
                }
            }
            assert!((c.log_likelihood - g.log_likelihood).abs() < 1e-3 * c.log_likelihood.abs().max(1.0));
        }
    }
}

/// The largest difference between two tracks' discrete marginals, and between their
/// log-likelihoods relative to the larger of 1 and the first's.
fn gap(a: &bel::dbn::hybrid::run::Track, b: &bel::dbn::hybrid::run::Track) -> (f64, f64) {
    let mut most: f64 = 0.0;
    for (sa, sb) in a.marginals.iter().zip(&b.marginals) {
        for (va, vb) in sa.iter().zip(sb) {
            for (x, y) in va.iter().zip(vb) {
                most = most.max((x - y).abs());
            }
        }
    }
    (most, (a.log_likelihood - b.log_likelihood).abs() / a.log_likelihood.abs().max(1.0))
}

/// The hypothesis trackers' successors (IMM's modes, the factored filter's joint successors,
/// every round of the smoothed and the lagged factored filters' windows) of every sequence as
/// one Kalman batch: on lavapipe (`track_many` on a GPU engine) and
/// through the twin (`exact::step_batch` on the CPU) they
/// follow the f64 host filter to 1e-4 in the marginals and 1e-4 relative in `ln P(evidence)`;
/// a batch of several filters answers each as a batch of one does, bit for bit; a model
/// without a fixed system is an error.
#[test]
fn the_hypothesis_trackers_run_on_the_kalman_batch() {
    use bel::dbn::hybrid::exact::step_batch;
    use bel::dbn::hybrid::{HistoryFilter, HybridTracker, Reduction};
    for (net, steps, methods) in [
        (manoeuvring_target(), 6, &["exact", "prune:5", "hybrid:5", "imm", "hybrid:3:lag=2"][..]),
        (
            two_tanks(),
            8,
            &[
                "prune:20",
                "hybrid:5",
                "gpb2",
                "imm",
                "hybrid:5:decompose=auto",
                "prune:3:decompose=auto",
                "prune:2:lag=3",
                "prune:2:lag=3:decompose=auto",
                "hybrid:3:lag=2:decompose=auto",
            ],
        ),
        // Softmax sensors: the kernel's Gaussians tilted on the host after the batch.
        (float_switch(), 8, &["exact", "prune:3", "hybrid:3", "imm", "hybrid:2:lag=2"][..]),
    ] {
        let mut runs = observed_runs(&net, 3, steps);
        runs[1].evidence.truncate(steps - 2);
        for &method in methods {
            let m: Method = method.parse().unwrap();
            let host = track_many(&net, &m, &Engine::cpu(), 1, &runs).unwrap();
            let gpu = track_many(&net, &m, common::gpu(), 1, &runs).unwrap();
            let mut rounded = false;
            for (h, g) in host.iter().zip(&gpu) {
                assert_eq!(h.marginals.len(), g.marginals.len());
                let (dp, dl) = gap(h, g);
                assert!(dp < 1e-4 && dl < 1e-4, "{} {method} on lavapipe: {dp} {dl}", net.discrete.name);
                rounded |= dl > 0.0;
            }
            // f32 arithmetic leaves its mark: the GPU answer is not the host's f64 one.
            assert!(rounded, "{} {method}: the GPU run did not go through the kernel", net.discrete.name);
            assert_eq!(gpu[1].marginals.len(), steps - 2);
        }
        // The twin, batched and one by one.
        let cpu = Engine::cpu();
        let make = || HistoryFilter::with_reduction(&net, Reduction::Collapse(5)).unwrap();
        let mut together: Vec<HistoryFilter> = (0..2).map(|_| make()).collect();
        let (mut alone, mut host) = ((make(), make()), (make(), make()));
        for t in 0..steps - 2 {
            let (e0, e1) = (&runs[0].evidence[t], &runs[2].evidence[t]);
            let mut refs: Vec<&mut HistoryFilter> = together.iter_mut().collect();
            let both = step_batch(&cpu, &mut refs, &[e0, e1]).unwrap();
            let one = [
                step_batch(&cpu, &mut [&mut alone.0], &[e0]).unwrap()[0],
                step_batch(&cpu, &mut [&mut alone.1], &[e1]).unwrap()[0],
            ];
            assert_eq!(both, one);
            assert_eq!(together[0].discrete_marginals(), alone.0.discrete_marginals());
            assert_eq!(together[1].continuous_moments(), alone.1.continuous_moments());
            let f64s = [host.0.step(e0).unwrap(), host.1.step(e1).unwrap()];
            for (a, b) in both.iter().zip(f64s) {
                assert!((a - b).abs() < 1e-4 * b.abs().max(1.0), "{}: step {t}: {a} vs {b}", net.discrete.name);
            }
            for (x, y) in together[1].discrete_marginals().concat().iter().zip(host.1.discrete_marginals().concat()) {
                assert!((x - y).abs() < 1e-4, "{}: step {t}", net.discrete.name);
            }
        }
    }
    // A nonlinear term: no fixed system, so no batch.
    let nonlinear = {
        let text = bel::dbn::json::write_hybrid(&manoeuvring_target(), None).unwrap();
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["continuous"][1]["transition"]["table"][0]["f"] = "0.1 * prev_Velocity^2".into();
        bel::dbn::json::parse_hybrid(&v.to_string(), "nonlinear.json").unwrap()
    };
    let slice = &observed_runs(&nonlinear, 1, 1)[0].evidence[0];
    let mut imm = bel::dbn::hybrid::Imm::new(&nonlinear).unwrap();
    let (_, err) = bel::dbn::hybrid::imm::step_batch(&Engine::cpu(), &mut [&mut imm], &[slice]).unwrap_err();
    assert!(err.to_string().contains("needs a model without nonlinear terms"), "{err}");
    // The lagged factored filter's batch through the twin: several filters as each alone,
    // and near the f64 host filter.
    let tanks = two_tanks();
    let parts = bel::dbn::hybrid::factored::subsystems_from_structure(&tanks);
    let make = || bel::dbn::hybrid::FactoredFilter::new(&tanks, Reduction::Prune(2), &parts).unwrap().with_lag(2);
    let runs = observed_runs(&tanks, 2, 6);
    let (mut together, mut alone, mut host) = ([make(), make()], [make(), make()], make());
    for t in 0..6 {
        let (e0, e1) = (&runs[0].evidence[t], &runs[1].evidence[t]);
        let [a, b] = &mut together;
        let both = bel::dbn::hybrid::factored::step_batch(&Engine::cpu(), &mut [a, b], &[e0, e1]).unwrap();
        let [c, d] = &mut alone;
        let one = [
            bel::dbn::hybrid::factored::step_batch(&Engine::cpu(), &mut [c], &[e0]).unwrap()[0],
            bel::dbn::hybrid::factored::step_batch(&Engine::cpu(), &mut [d], &[e1]).unwrap()[0],
        ];
        assert_eq!(both, one);
        assert_eq!(together[1].discrete_marginals(), alone[1].discrete_marginals());
        let f64s = host.step(e0).unwrap();
        assert!((both[0] - f64s).abs() < 1e-4 * f64s.abs().max(1.0), "step {t}: {} vs {f64s}", both[0]);
        for (x, y) in together[0].discrete_marginals().concat().iter().zip(host.discrete_marginals().concat()) {
            assert!((x - y).abs() < 1e-4, "step {t}");
        }
    }
    // One batch takes lagged filters or unlagged ones, not both.
    let mut plain = bel::dbn::hybrid::FactoredFilter::new(&tanks, Reduction::Prune(2), &parts).unwrap();
    let (k, err) = bel::dbn::hybrid::factored::step_batch(
        &Engine::cpu(),
        &mut [&mut plain, &mut together[0]],
        &[&runs[0].evidence[0], &runs[0].evidence[0]],
    )
    .unwrap_err();
    assert!(k == 1 && err.to_string().contains("with a lag or filters without"), "{k} {err}");
    let mut f = HistoryFilter::new(&nonlinear, 10).unwrap();
    let (_, err) = step_batch(&Engine::cpu(), &mut [&mut f], &[slice]).unwrap_err();
    assert!(err.to_string().contains("needs a model without nonlinear terms"), "{err}");
}

//! Batched junction-tree propagation: the GPU (f32) agrees with the CPU twin (f64) on many
//! evidence cases at once, across chunked submissions, and impossible cases are reported.

mod common;

use std::path::Path;

use bel::Engine;
use bel::pgm::io::bif;
use bel::pgm::{JunctionTree, Likelihoods};

fn network(name: &str) -> bel::pgm::BayesNet {
    bif::read(&Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("data/bayesian-networks/{name}"))).unwrap()
}

/// Cases observing every `stride`-th variable of a forward sample (so each has P > 0), the
/// first variables of some cases soft instead of hard.
fn cases(net: &bel::pgm::BayesNet, n: usize, stride: usize) -> Vec<Likelihoods> {
    net.sample(7, n)
        .unwrap()
        .iter()
        .enumerate()
        .map(|(c, x)| {
            (c % stride..net.variables.len())
                .step_by(stride)
                .map(|v| {
                    let k = net.variables[v].states.len();
                    let soft = c % 3 == 0 && v < 4;
                    (
                        v,
                        (0..k)
                            .map(|s| {
                                if s == x[v] {
                                    1.0
                                } else if soft {
                                    0.3
                                } else {
                                    0.0
                                }
                            })
                            .collect(),
                    )
                })
                .collect()
        })
        .collect()
}

fn compare(jt: &JunctionTree, gpu: &Engine, cases: &[Likelihoods], what: &str) {
    let cpu = jt.calibrate_batch(&Engine::cpu(), cases).unwrap();
    let got = jt.calibrate_batch(gpu, cases).unwrap();
    let (mut marg, mut logp) = (0f64, 0f64);
    for (c, g) in cpu.iter().zip(&got) {
        let (c, g) = (c.as_ref().unwrap(), g.as_ref().unwrap());
        logp = logp.max((c.log_prob_evidence - g.log_prob_evidence).abs() / c.log_prob_evidence.abs().max(1.0));
        for (x, y) in c.marginals.iter().flatten().zip(g.marginals.iter().flatten()) {
            marg = marg.max((x - y).abs());
        }
    }
    println!(
        "{what}: {} cases, max marginal difference {marg:e}, max relative log P(e) difference {logp:e}",
        cases.len()
    );
    assert!(marg <= 1e-4, "{what}: marginals differ by {marg:e}");
    assert!(logp <= 1e-4, "{what}: log P(evidence) differs by {logp:e}");
}

#[test]
fn gpu_batches_agree_with_the_cpu_twin() {
    for (name, n, stride) in [("alarm.bif", 300, 4), ("hailfinder.bif", 40, 5), ("water.bif", 3, 3)] {
        let net = network(name);
        let jt = JunctionTree::build(&net).unwrap();
        compare(&jt, common::gpu(), &cases(&net, n, stride), name);
    }
}

#[test]
fn small_bindings_split_the_batch_and_agree() {
    let net = network("insurance.bif");
    let jt = JunctionTree::build(&net).unwrap();
    // Insurance's largest clique alone has 28,800 entries, more than a 64 KiB binding holds.
    let err = jt.calibrate_batch(common::gpu_constrained(), &cases(&net, 2, 3)).unwrap_err().to_string();
    assert!(err.contains("junction tree tables of one case"), "{err}");
    let net = network("asia.bif");
    let jt = JunctionTree::build(&net).unwrap();
    compare(&jt, common::gpu_constrained(), &cases(&net, 700, 2), "asia, chunked");
}

#[test]
fn batch_cases_match_single_calibration_and_report_impossible_evidence() {
    let net = network("asia.bif");
    let jt = JunctionTree::build(&net).unwrap();
    let mut batch = vec![
        jt.likelihoods(&[("dysp", "yes")], &[]).unwrap(),
        jt.likelihoods(&[("tub", "yes"), ("either", "no")], &[]).unwrap(),
        Vec::new(),
    ];
    batch.push(jt.likelihoods(&[], &[("xray", vec![0.2, 0.9])]).unwrap());
    for engine in [Engine::cpu(), common::gpu().clone()] {
        let got = jt.calibrate_batch(&engine, &batch).unwrap();
        assert!(got[1].is_none(), "{:?}: tub=yes with either=no is impossible", engine.backend());
        let single = jt.calibrate(&[("dysp", "yes")]).unwrap();
        let first = got[0].as_ref().unwrap();
        assert!((first.log_prob_evidence - single.log_prob_evidence).abs() < 1e-5);
        assert_eq!(got[2].as_ref().unwrap().log_prob_evidence, 0.0);
        let soft = jt.calibrate_soft(&[], &[("xray", vec![0.2, 0.9])]).unwrap();
        for (x, y) in got[3].as_ref().unwrap().marginals.iter().flatten().zip(soft.marginals.iter().flatten()) {
            assert!((x - y).abs() < 1e-5);
        }
    }
    let err = jt.calibrate_batch(&Engine::cpu(), &[vec![(99, vec![1.0])]]).unwrap_err().to_string();
    assert!(err.contains("variable 99"), "{err}");
}

/// EM's E-step on a GPU: the cases that need ALARM's whole tree go through the table kernels
/// (f32) as batches, and the learned tables and log-likelihoods follow the host's f64 EM
/// (tables to 1e-4, `ln P(data)` to 1e-6 relative), not bit for bit, since the kernels ran.
#[test]
fn em_on_a_gpu_follows_the_host() {
    use bel::pgm::{ParameterOptions, learn_parameters, learn_parameters_on};
    let net = network("alarm.bif");
    let mut data: Vec<Vec<Option<usize>>> =
        net.sample(3, 400).unwrap().into_iter().map(|x| x.into_iter().map(Some).collect()).collect();
    for (i, row) in data.iter_mut().enumerate() {
        for (v, s) in row.iter_mut().enumerate() {
            if (i * 7 + v * 3) % 10 == 0 {
                *s = None;
            }
        }
    }
    let opts = ParameterOptions { pseudo_count: 1.0, iterations: 4, ..Default::default() };
    let host = learn_parameters(&net, &data, &opts).unwrap();
    let gpu = learn_parameters_on(common::gpu(), &net, &data, &opts).unwrap();
    assert_eq!(host.log_likelihoods.len(), gpu.log_likelihoods.len());
    for (a, b) in host.log_likelihoods.iter().zip(&gpu.log_likelihoods) {
        assert!((a - b).abs() < 1e-6 * a.abs(), "{a} vs {b}");
    }
    assert_ne!(host.log_likelihoods, gpu.log_likelihoods, "the GPU run did not go through the kernels");
    for (a, b) in host.net.cpts.iter().zip(&gpu.net.cpts) {
        for (p, q) in a.table.iter().zip(&b.table) {
            assert!((p - q).abs() < 1e-4, "{p} vs {q}");
        }
    }
}

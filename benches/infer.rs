//! Criterion bench of exact inference: junction-tree compile and one propagation with no
//! evidence on bundled networks, and a batch of 100 sampled evidence cases on the CPU and,
//! when one is available (`BEL_ADAPTER=llvmpipe` or a hardware GPU), the GPU. `bel bench
//! infer` covers every network and compares with pyAgrum.

use std::path::Path;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};

use bel::pgm::io::bif;
use bel::pgm::{JunctionTree, Likelihoods};
use bel::{Backend, Engine};

fn network(name: &str) -> bel::pgm::BayesNet {
    bif::read(&Path::new(env!("CARGO_MANIFEST_DIR")).join("data/bayesian-networks").join(name)).unwrap()
}

fn single(c: &mut Criterion) {
    let mut g = c.benchmark_group("infer");
    g.sample_size(10);
    for name in ["alarm.bif", "hailfinder.bif", "water.bif", "pathfinder.bif.gz"] {
        let net = network(name);
        g.bench_function(BenchmarkId::new("compile", name), |b| b.iter(|| JunctionTree::build(&net).unwrap()));
        let jt = JunctionTree::build(&net).unwrap();
        g.bench_function(BenchmarkId::new("propagate", name), |b| b.iter(|| jt.calibrate(&[]).unwrap()));
    }
    g.finish();
}

fn batch(c: &mut Criterion) {
    let net = network("alarm.bif");
    let jt = JunctionTree::build(&net).unwrap();
    let one_hot = |k: usize, s: usize| (0..k).map(|t| if t == s { 1.0 } else { 0.0 }).collect::<Vec<f64>>();
    let cases: Vec<Likelihoods> = net
        .sample(1, 100)
        .unwrap()
        .iter()
        .map(|x| (0..x.len()).step_by(4).map(|v| (v, one_hot(net.variables[v].states.len(), x[v]))).collect())
        .collect();
    let mut engines = vec![("cpu", Engine::cpu())];
    match Engine::new(Backend::Gpu) {
        Ok(e) => engines.push(("gpu", e)),
        Err(e) => eprintln!("infer bench: GPU not measured: {e}"),
    }
    let mut g = c.benchmark_group("infer_batch_alarm");
    g.sample_size(10).throughput(Throughput::Elements(cases.len() as u64));
    for (name, engine) in &engines {
        g.bench_function(*name, |b| b.iter(|| jt.calibrate_batch(engine, &cases).unwrap()));
    }
    g.finish();
}

criterion_group!(benches, single, batch);
criterion_main!(benches);

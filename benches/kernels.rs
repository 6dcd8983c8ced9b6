//! Criterion benches of the foundation kernels on the CPU twins and, when `BEL_ADAPTER` names
//! an adapter (e.g. `BEL_ADAPTER=llvmpipe`) or a hardware GPU exists, on the GPU.
//! `bel bench kernels` writes the same figures as JSON/CSV for larger sizes.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};

use bel::ops::Scheme;
use bel::{Backend, Engine};

fn engines() -> Vec<(String, Engine)> {
    let mut v = vec![("cpu".to_string(), Engine::cpu())];
    match Engine::new(Backend::Gpu) {
        Ok(e) => v.push(("gpu".to_string(), e)),
        Err(e) => eprintln!("kernels bench: GPU not measured: {e}"),
    }
    v
}

fn kernels(c: &mut Criterion) {
    let engines = engines();
    for &n in &[1_000usize, 100_000] {
        let cpu = Engine::cpu();
        let resid = cpu.normals(1, 0, 0, 2 * n).unwrap();
        let cov: Vec<f32> = (0..n).flat_map(|i| [1.0 + (i % 5) as f32, 0.3, 2.0]).collect();
        let logw: Vec<f32> = cpu.uniforms(2, 0, 0, n).unwrap().into_iter().map(|u| 10.0 * u).collect();
        let weights = cpu.normalize_log_weights(&logw).unwrap().weights;
        let mut g = c.benchmark_group(format!("kernels/{n}"));
        g.throughput(Throughput::Elements(n as u64));
        g.sample_size(20);
        for (name, e) in &engines {
            g.bench_function(BenchmarkId::new("normals", name), |b| b.iter(|| e.normals(3, 0, 0, n).unwrap()));
            g.bench_function(BenchmarkId::new("gauss_logpdf_d2", name), |b| {
                b.iter(|| e.gauss_logpdf(2, &resid, &cov).unwrap())
            });
            g.bench_function(BenchmarkId::new("normalize_log_weights", name), |b| {
                b.iter(|| e.normalize_log_weights(&logw).unwrap())
            });
            g.bench_function(BenchmarkId::new("resample_systematic", name), |b| {
                b.iter(|| e.resample(&weights, Scheme::Systematic, 4, 0, 0).unwrap())
            });
        }
        g.finish();
    }
}

criterion_group!(benches, kernels);
criterion_main!(benches);

//! Criterion bench of softmax-tilted moments (`Engine::softmax_moments`): components/s for
//! 1 to 1,000,000 components and a few rules, on the CPU twin and, when `BEL_ADAPTER` names an
//! adapter (e.g. `BEL_ADAPTER=llvmpipe`) or a hardware GPU exists, on the GPU. The million-
//! component size runs only the cheapest rule, to keep a run within minutes on two cores.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};

use bel::{Backend, Engine};
use bel_host::quadrature::{Rule, SyntheticBatch};

fn engines() -> Vec<(String, Engine)> {
    let mut v = vec![("cpu".to_string(), Engine::cpu())];
    match Engine::new(Backend::Gpu) {
        Ok(e) => v.push(("gpu".to_string(), e)),
        Err(e) => eprintln!("quadrature bench: GPU not measured: {e}"),
    }
    v
}

fn quadrature(c: &mut Criterion) {
    let engines = engines();
    let rules: [(&str, usize, Rule); 4] = [
        ("gh10_d2", 2, Rule::GaussHermite { n: 10 }),
        ("stroud5_d4", 4, Rule::Stroud5),
        ("unscented3_d8", 8, Rule::Unscented3),
        ("smolyak2_d6", 6, Rule::Smolyak { level: 2 }),
    ];
    for &n in &[1usize, 100, 10_000, 1_000_000] {
        let mut g = c.benchmark_group(format!("quadrature/{n}"));
        g.throughput(Throughput::Elements(n as u64));
        g.sample_size(10);
        for &(label, dim, rule) in &rules {
            if n == 1_000_000 && label != "unscented3_d8" {
                continue;
            }
            let batch = SyntheticBatch::new(dim, 4, n);
            for (name, e) in &engines {
                g.bench_function(BenchmarkId::new(label, name), |b| {
                    b.iter(|| e.softmax_moments(&batch.view(), &rule).unwrap())
                });
            }
        }
        g.finish();
    }
}

criterion_group!(benches, quadrature);
criterion_main!(benches);

//! Criterion bench of discrete DBN filtering on the BAT and WATER 2TBNs (seeded tables, 1,000
//! sampled slices): compiling each filter, and a whole run (compile and every step), for the
//! exact filter and Boyen-Koller with automatic clusters (`bk`) and fully factored (`bk:ff`).
//! `bel track bat --figure` reports the same speed-ups with the divergences beside them.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

use bel::dbn::builders::{bat, water};
use bel::dbn::{BkFilter, Clusters, Dbn, ExactFilter, Filter};

fn methods() -> [(&'static str, Option<Clusters>); 3] {
    [("exact", None), ("bk", Some(Clusters::Auto { max_entries: 16 })), ("bk:ff", Some(Clusters::FullyFactored))]
}

fn filter<'a>(dbn: &'a Dbn, clusters: &Option<Clusters>) -> Box<dyn Filter + 'a> {
    match clusters {
        None => Box::new(ExactFilter::new(dbn).unwrap()),
        Some(c) => Box::new(BkFilter::new(dbn, c).unwrap()),
    }
}

fn filtering(c: &mut Criterion) {
    for (name, dbn) in [("bat", bat(3).unwrap()), ("water", water(3).unwrap())] {
        let observations = dbn.observations(&dbn.sample(3, 1000).unwrap());
        let mut g = c.benchmark_group(format!("dbn_{name}"));
        g.sample_size(20);
        for (method, clusters) in methods() {
            g.bench_function(BenchmarkId::new("compile", method), |b| {
                b.iter(|| filter(&dbn, &clusters).largest_clique())
            });
            g.bench_function(BenchmarkId::new("run_1000", method), |b| {
                b.iter(|| {
                    let mut f = filter(&dbn, &clusters);
                    for obs in &observations {
                        f.step(obs).unwrap();
                    }
                    f.log_likelihood()
                })
            });
        }
        g.finish();
    }
}

criterion_group!(benches, filtering);
criterion_main!(benches);

//! Criterion bench of augmented CLG inference (softmax children of continuous parents): the
//! augmented strong junction tree against the exhaustive hypothesis enumeration, which compute
//! the same posterior, on seeded random augmented networks ([`random_augmented`]: binary
//! fault-like discrete variables, 12 continuous of which 4 observed, 2 observed softmax nodes)
//! of 4, 8, 12 and 16 discrete variables, on the CPU with the 8-point Gauss-Hermite rule.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

use bel::Engine;
use bel_host::pgm::infer::augmented;
use bel_host::pgm::{AugmentedJunctionTree, RandomClg, Stop, random_augmented};
use bel_host::quadrature::Rule;

fn inference(c: &mut Criterion) {
    let engine = Engine::cpu();
    let rule = Rule::GaussHermite { n: 8 };
    let mut g = c.benchmark_group("augmented");
    g.sample_size(10);
    for discrete in [4usize, 8, 12, 16] {
        let spec = RandomClg { discrete, continuous: 12, states: 2, max_parents: 2, observed: 4 };
        let (net, evidence) = random_augmented(&spec, 2, 1).unwrap();
        let tree = AugmentedJunctionTree::build(&net, &rule).unwrap();
        g.bench_function(BenchmarkId::new("junction_tree", discrete), |b| {
            b.iter(|| tree.infer(&engine, &evidence).unwrap())
        });
        g.bench_function(BenchmarkId::new("enumeration", discrete), |b| {
            b.iter(|| augmented::infer(&engine, &net, &evidence, &rule, Stop::default()).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, inference);
criterion_main!(benches);

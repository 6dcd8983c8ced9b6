//! DBN particle filtering, discrete and Rao-Blackwellised, on CPU and GPU engines: the same
//! seed gives the same resampling decisions (ancestors) and the same marginals, since every
//! draw is Philox on the host and the engines' resampling is identical for the same weights.

mod common;

use bel::Engine;
use bel_host::dbn::hybrid::{HybridSlice, HybridTracker, Rbpf};
use bel_host::dbn::{ParticleFilter, builders::two_tanks, builders::water};

fn run(engine: &Engine, lw: bool) -> (Vec<Vec<Vec<f64>>>, u64, usize, f64) {
    let dbn = water(5).unwrap();
    let mut obs = dbn.observations(&dbn.sample(2, 40).unwrap());
    obs[7][0] = Some(1);
    let mut f = ParticleFilter::new(&dbn, engine, 3000, lw, 11).unwrap();
    let mut out = Vec::new();
    for o in &obs {
        f.step(o).unwrap();
        out.push(f.marginals().to_vec());
    }
    (out, f.ancestry_digest(), f.resamples(), f.log_likelihood())
}

#[test]
fn cpu_and_gpu_particle_filters_agree() {
    for lw in [false, true] {
        let cpu = run(&Engine::cpu(), lw);
        let gpu = run(common::gpu(), lw);
        assert!(cpu.2 > 0, "the run never resampled, so it tests nothing");
        assert_eq!(cpu.1, gpu.1, "lw {lw}: ancestors differ");
        assert_eq!(cpu.2, gpu.2);
        assert_eq!(cpu.0, gpu.0, "lw {lw}: marginals differ");
        assert_eq!(cpu.3, gpu.3);
    }
}

#[test]
fn cpu_and_gpu_rao_blackwellised_filters_agree() {
    let net = two_tanks();
    let run: Vec<HybridSlice> = net
        .sample(4, 30)
        .unwrap()
        .into_iter()
        .map(|(_, x)| HybridSlice { discrete: vec![None; 5], continuous: vec![None, None, Some(x[2]), Some(x[3])] })
        .collect();
    let go = |engine: &Engine| {
        let mut f = Rbpf::new(&net, engine.clone(), 2000, 9).unwrap();
        // Per step: the log-likelihood increment, the discrete marginals, the moments.
        let out: Vec<_> =
            run.iter().map(|s| (f.step(s).unwrap(), f.discrete_marginals(), f.continuous_moments())).collect();
        (out, f.resamples())
    };
    let (cpu, resampled) = go(&Engine::cpu());
    assert!(resampled > 0, "the run never resampled, so it tests nothing");
    let (gpu, gpu_resampled) = go(common::gpu());
    assert_eq!(resampled, gpu_resampled);
    assert_eq!(cpu, gpu);
}

//! Systematic and stratified resampling: identical ancestors on CPU and GPU (also windowed and
//! folded), offspring counts that match the weights, and errors on bad weights.

mod common;

use bel::Engine;
use bel::ops::Scheme;

fn normalized(n: usize, seed: u64, spread: f32) -> Vec<f32> {
    let logw: Vec<f32> = common::uniforms(seed, n).into_iter().map(|u| spread * u).collect();
    Engine::cpu().normalize_log_weights(&logw).unwrap().weights
}

#[test]
fn ancestors_are_identical_on_cpu_and_gpu() {
    let cpu = Engine::cpu();
    for gpu in [common::gpu(), common::gpu_constrained()] {
        for &n in common::SIZES.iter().chain(&[300_007]) {
            let w = normalized(n, n as u64, 12.0);
            for scheme in [Scheme::Systematic, Scheme::Stratified] {
                let a = cpu.resample(&w, scheme, 5, 3, 11).unwrap();
                let b = gpu.resample(&w, scheme, 5, 3, 11).unwrap();
                assert_eq!(a.len(), n);
                assert!(
                    a == b,
                    "{scheme:?} n={n} on {}: first difference at {:?}",
                    gpu.describe(),
                    a.iter().zip(&b).position(|(x, y)| x != y)
                );
            }
        }
    }
}

#[test]
fn offspring_counts_follow_the_weights() {
    let n = 20_000;
    let w = normalized(n, 77, 8.0);
    for scheme in [Scheme::Systematic, Scheme::Stratified] {
        let anc = Engine::cpu().resample(&w, scheme, 1, 0, 0).unwrap();
        assert!(anc.windows(2).all(|p| p[0] <= p[1]), "ancestors are sorted");
        let mut count = vec![0u32; n];
        anc.iter().for_each(|&a| count[a as usize] += 1);
        for i in 0..n {
            let expect = n as f64 * f64::from(w[i]);
            let slack = if scheme == Scheme::Systematic { 1.0 } else { 2.0 };
            assert!(
                (f64::from(count[i]) - expect).abs() < slack + 1e-3,
                "{scheme:?} particle {i}: {} vs {expect}",
                count[i]
            );
        }
    }
}

#[test]
fn one_heavy_particle_takes_every_offspring() {
    let mut w = vec![0.0f32; 5000];
    w[4321] = 1.0;
    for engine in [&Engine::cpu(), common::gpu(), common::gpu_constrained()] {
        let anc = engine.resample(&w, Scheme::Stratified, 0, 0, 0).unwrap();
        assert!(anc.iter().all(|&a| a == 4321), "{}", engine.describe());
    }
}

#[test]
fn bad_weights_are_errors() {
    for engine in [&Engine::cpu(), common::gpu()] {
        assert!(engine.resample(&[], Scheme::Systematic, 0, 0, 0).is_err());
        assert!(engine.resample(&[0.5, f32::NAN], Scheme::Systematic, 0, 0, 0).is_err());
        assert!(engine.resample(&[0.5, -0.1], Scheme::Systematic, 0, 0, 0).is_err());
        assert!(engine.resample(&[3.0, 1.0], Scheme::Systematic, 0, 0, 0).is_err());
        assert!(engine.resample(&[0.0, 0.0], Scheme::Systematic, 0, 0, 0).is_err());
        assert!(
            engine.resample(&[1e-12, 1e-12], Scheme::Systematic, 0, 0, 0).unwrap_err().to_string().contains("2^-31")
        );
    }
}

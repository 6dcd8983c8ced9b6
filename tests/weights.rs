//! Log-sum-exp, effective sample size and normalisation against an f64 reference, on CPU and
//! GPU, with -inf weights, errors on bad input, and windowed/folded work.

mod common;

use bel::Engine;

fn log_weights(n: usize, seed: u64, spread: f32) -> Vec<f32> {
    common::uniforms(seed, n).into_iter().map(|u| spread * (u - 0.5) - 300.0).collect()
}

fn reference(logw: &[f32]) -> (f64, f64, Vec<f64>) {
    let m = logw.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    let s: f64 = logw.iter().map(|&l| (f64::from(l) - m).exp()).sum();
    let lse = m + s.ln();
    let w: Vec<f64> = logw.iter().map(|&l| (f64::from(l) - lse).exp()).collect();
    let ess = 1.0 / w.iter().map(|x| x * x).sum::<f64>();
    (lse, ess, w)
}

fn check(engine: &Engine, logw: &[f32]) {
    let (lse, ess, w) = reference(logw);
    let got = engine.normalize_log_weights(logw).unwrap();
    let what = format!("{} n={}", engine.describe(), logw.len());
    assert!(
        (f64::from(got.log_total) - lse).abs() <= 2e-5 * lse.abs().max(1.0) + 1e-5,
        "{what}: lse {} vs {lse}",
        got.log_total
    );
    assert!((f64::from(got.ess) - ess).abs() <= 1e-4 * ess, "{what}: ess {} vs {ess}", got.ess);
    for (i, (&a, &b)) in got.weights.iter().zip(&w).enumerate() {
        if logw[i] == f32::NEG_INFINITY {
            assert_eq!(a, 0.0, "{what}: w[{i}] of a -inf log-weight");
            continue;
        }
        let rel = (f64::from(logw[i]) - lse).abs().max(1.0);
        assert!((f64::from(a) - b).abs() <= 2e-5 * rel * b + 1e-30, "{what}: w[{i}] {a} vs {b}");
    }
    let sum: f64 = got.weights.iter().map(|&x| f64::from(x)).sum();
    assert!((sum - 1.0).abs() < 1e-4, "{what}: weights sum to {sum}");
    let state = engine.log_sum_exp(logw).unwrap();
    assert_eq!(state.log_total(), got.log_total);
}

#[test]
fn normalisation_matches_f64_on_cpu_and_gpu() {
    for engine in [&Engine::cpu(), common::gpu(), common::gpu_constrained()] {
        for &n in common::SIZES.iter().chain(&[1_000_003]) {
            check(engine, &log_weights(n, n as u64, 40.0));
        }
    }
}

#[test]
fn minus_infinity_is_a_zero_weight() {
    let mut logw = log_weights(5000, 9, 10.0);
    for i in (0..5000).step_by(3) {
        logw[i] = f32::NEG_INFINITY;
    }
    for engine in [&Engine::cpu(), common::gpu()] {
        check(engine, &logw);
        let got = engine.normalize_log_weights(&logw).unwrap();
        assert!((0..5000).step_by(3).all(|i| got.weights[i] == 0.0));
    }
}

#[test]
fn bad_log_weights_are_errors() {
    for engine in [&Engine::cpu(), common::gpu()] {
        let mut logw = log_weights(3000, 1, 1.0);
        logw[2500] = f32::NAN;
        let e = engine.normalize_log_weights(&logw).unwrap_err().to_string();
        assert!(e.contains("1 of 3000"), "{e}");
        logw[2500] = f32::INFINITY;
        assert!(engine.log_sum_exp(&logw).is_err());
        assert!(engine.log_sum_exp(&[f32::NEG_INFINITY; 7]).unwrap_err().to_string().contains("zero"));
        assert!(engine.log_sum_exp(&[]).is_err());
    }
}

#[test]
fn equal_weights_have_full_effective_sample_size() {
    for engine in [&Engine::cpu(), common::gpu()] {
        let got = engine.normalize_log_weights(&vec![-7.0; 10_000]).unwrap();
        assert!((got.ess - 10_000.0).abs() < 1.0, "{}", got.ess);
        assert!((got.log_total - (-7.0 + 10_000f32.ln())).abs() < 1e-4);
    }
}

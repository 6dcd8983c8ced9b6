//! Batched Gaussian log-density: CPU twin and GPU against the f64 reference, statuses for
//! non-positive-definite and non-finite input, and work past one dispatch.

mod common;

use bel::Engine;
use bel::kernels::gauss_logpdf::{STATUS_NONFINITE, gauss_logpdf_f64, packed_len};
use bel::ops::GaussFailure;

/// n random residuals and SPD covariances S = A A^T + 0.1 I (condition number well below 1e4).
fn batch(dim: usize, n: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
    let u = common::uniforms(seed, n * (dim + dim * dim));
    let mut resid = Vec::with_capacity(n * dim);
    let mut cov = Vec::with_capacity(n * packed_len(dim));
    for item in u.chunks(dim + dim * dim) {
        resid.extend(item[..dim].iter().map(|x| 4.0 * x - 2.0));
        let a = &item[dim..];
        for i in 0..dim {
            for j in 0..=i {
                let mut s: f32 = (0..dim).map(|k| (2.0 * a[i * dim + k] - 1.0) * (2.0 * a[j * dim + k] - 1.0)).sum();
                if i == j {
                    s += 0.1;
                }
                cov.push(s);
            }
        }
    }
    (resid, cov)
}

fn reference(dim: usize, resid: &[f32], cov: &[f32]) -> Vec<f64> {
    let tri = packed_len(dim);
    resid
        .chunks(dim)
        .zip(cov.chunks(tri))
        .map(|(r, c)| {
            let r: Vec<f64> = r.iter().map(|&x| f64::from(x)).collect();
            let c: Vec<f64> = c.iter().map(|&x| f64::from(x)).collect();
            gauss_logpdf_f64(dim, &r, &c).expect("SPD by construction")
        })
        .collect()
}

#[test]
fn cpu_and_gpu_agree_with_the_f64_reference() {
    let cpu = Engine::cpu();
    for gpu in [common::gpu(), common::gpu_constrained()] {
        for dim in 1..=4 {
            for &n in common::SIZES {
                let (resid, cov) = batch(dim, n, 100 + dim as u64);
                let want = reference(dim, &resid, &cov);
                let c = cpu.gauss_logpdf(dim, &resid, &cov).unwrap();
                let g = gpu.gauss_logpdf(dim, &resid, &cov).unwrap();
                for i in 0..n {
                    let tol = 1e-4 * (1.0 + want[i].abs());
                    assert_eq!((c[i].status, g[i].status), (0, 0), "dim {dim} n {n} item {i}");
                    assert!(
                        (f64::from(c[i].logpdf) - want[i]).abs() <= tol,
                        "cpu dim {dim} item {i}: {} vs {}",
                        c[i].logpdf,
                        want[i]
                    );
                    assert!(
                        (f64::from(g[i].logpdf) - want[i]).abs() <= tol,
                        "gpu dim {dim} item {i}: {} vs {}",
                        g[i].logpdf,
                        want[i]
                    );
                }
            }
        }
    }
}

#[test]
fn bad_covariances_get_a_status_not_a_nan() {
    // dim 2: [[1, 2], [2, 1]] is indefinite (second pivot), [[0, 0], [0, 1]] fails at the first,
    // a NaN residual is flagged, and a good item in between is unaffected.
    let resid = [0.5, 0.5, 0.1, 0.2, f32::NAN, 0.0, 1.0, -1.0];
    let cov = [1.0, 2.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 2.0, 0.5, 1.0];
    for engine in [&Engine::cpu(), common::gpu()] {
        let out = engine.gauss_logpdf(2, &resid, &cov).unwrap();
        let status: Vec<u32> = out.iter().map(|o| o.status).collect();
        assert_eq!(status, vec![2, 1, STATUS_NONFINITE, 0], "{}", engine.describe());
        assert!(out.iter().all(|o| o.logpdf.is_finite()));
        assert_eq!(GaussFailure::from_status(2), Some(GaussFailure::NotPositiveDefinite { pivot: 1 }));
        assert_eq!(GaussFailure::from_status(STATUS_NONFINITE), Some(GaussFailure::NonFinite));
        let want = gauss_logpdf_f64(2, &[1.0, -1.0], &[2.0, 0.5, 1.0]).unwrap();
        assert!((f64::from(out[3].logpdf) - want).abs() < 1e-5);
    }
}

#[test]
fn malformed_batches_are_errors() {
    let e = Engine::cpu();
    assert!(e.gauss_logpdf(5, &[0.0; 5], &[1.0; 15]).is_err());
    assert!(e.gauss_logpdf(0, &[], &[]).is_err());
    assert!(e.gauss_logpdf(2, &[0.0; 3], &[1.0; 3]).is_err());
    assert!(e.gauss_logpdf(2, &[0.0; 4], &[1.0; 3]).is_err());
}

/// More than 65,535 workgroups of 64 in one call: the grid folds into two dimensions.
#[test]
fn a_batch_past_one_dispatch_matches_the_cpu() {
    let n = 65_535 * 64 + 1000;
    let (resid, cov) = batch(1, n, 7);
    let c = Engine::cpu().gauss_logpdf(1, &resid, &cov).unwrap();
    let g = common::gpu().gauss_logpdf(1, &resid, &cov).unwrap();
    assert!(common::gpu().device().unwrap().max_workgroups_per_dim() < (n / 64) as u32);
    let worst =
        c.iter().zip(&g).map(|(a, b)| (a.logpdf - b.logpdf).abs() / (1.0 + a.logpdf.abs())).fold(0f32, f32::max);
    assert!(worst < 1e-5, "worst relative difference {worst}");
    assert!(g.iter().all(|o| o.status == 0));
}

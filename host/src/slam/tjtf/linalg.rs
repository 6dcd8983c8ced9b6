//! The small dense operations of cluster marginals: row-major `Vec<f64>` blocks of a few dozen
//! rows, where faer's symmetric eigendecomposition does the one thing that needs care
//! (pseudo-inverses and log-determinants of covariances that may be singular: the pose starts
//! known exactly, and one odometry step's noise has rank 2).

use faer::{Mat, Side};

/// Eigenvalues below this fraction of the largest are taken as zero.
const RELATIVE_TOLERANCE: f64 = 1e-8;

/// Rows `rows` and columns `cols` of the n-column row-major `a`.
pub fn pick(a: &[f64], n: usize, rows: &[usize], cols: &[usize]) -> Vec<f64> {
    rows.iter().flat_map(|&i| cols.iter().map(move |&j| a[i * n + j])).collect()
}

/// Replaces the n x n `a` by (a + a^T) / 2.
pub fn symmetrize(a: &mut [f64], n: usize) {
    for i in 0..n {
        for j in 0..i {
            let v = 0.5 * (a[i * n + j] + a[j * n + i]);
            a[i * n + j] = v;
            a[j * n + i] = v;
        }
    }
}

/// (r x k) times (k x c).
pub fn mul(a: &[f64], b: &[f64], r: usize, k: usize, c: usize) -> Vec<f64> {
    let mut out = vec![0.0; r * c];
    for i in 0..r {
        for l in 0..k {
            let ail = a[i * k + l];
            if ail != 0.0 {
                for j in 0..c {
                    out[i * c + j] += ail * b[l * c + j];
                }
            }
        }
    }
    out
}

/// The r x c transpose of the c x r `a`.
pub fn transpose(a: &[f64], r: usize, c: usize) -> Vec<f64> {
    (0..r * c).map(|k| a[(k % c) * r + k / c]).collect()
}

fn eigen(a: &[f64], n: usize) -> (Vec<f64>, Mat<f64>) {
    let m = Mat::from_fn(n, n, |i, j| 0.5 * (a[i * n + j] + a[j * n + i]));
    match m.self_adjoint_eigen(Side::Lower) {
        Ok(e) => ((0..n).map(|i| e.S().column_vector()[i]).collect(), e.U().to_owned()),
        // Only a matrix with NaNs fails; its pseudo-inverse is taken as zero.
        Err(_) => (vec![0.0; n], Mat::zeros(n, n)),
    }
}

fn threshold(values: &[f64]) -> f64 {
    RELATIVE_TOLERANCE * values.iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

/// The inverse of the symmetric `a` by Cholesky, when that is certainly what [`pinv`] would
/// give: `1 / tr(a^-1) <= λ_min` and `λ_max <= tr(a)`, so `1 / tr(a^-1) > tol tr(a)` means no
/// eigenvalue is below the pseudo-inverse's cut. `None` otherwise (singular or nearly so).
/// Written out because the blocks are a few dozen rows at most, where the factorisation is a
/// fraction of a microsecond and faer's general machinery would cost more than it does; the
/// thin filter's regressions are mostly on well-conditioned separators.
fn cholesky_inverse(a: &[f64], n: usize) -> Option<Vec<f64>> {
    // L (row-major, lower) with a = L L^T.
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let dot: f64 = (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum();
            let v = 0.5 * (a[i * n + j] + a[j * n + i]) - dot;
            if i == j {
                if v.is_nan() || v <= 0.0 {
                    return None;
                }
                l[i * n + i] = v.sqrt();
            } else {
                l[i * n + j] = v / l[j * n + j];
            }
        }
    }
    // M = L^-1 (lower), then a^-1 = M^T M.
    let mut m = vec![0.0; n * n];
    for c in 0..n {
        m[c * n + c] = 1.0 / l[c * n + c];
        for i in c + 1..n {
            let dot: f64 = (c..i).map(|k| l[i * n + k] * m[k * n + c]).sum();
            m[i * n + c] = -dot / l[i * n + i];
        }
    }
    let mut inv = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let v: f64 = (i..n).map(|k| m[k * n + i] * m[k * n + j]).sum();
            inv[i * n + j] = v;
            inv[j * n + i] = v;
        }
    }
    let trace: f64 = (0..n).map(|i| a[i * n + i]).sum();
    let trace_inv: f64 = (0..n).map(|i| inv[i * n + i]).sum();
    (trace_inv.is_finite() && 1.0 / trace_inv > RELATIVE_TOLERANCE * trace).then_some(inv)
}

/// Moore-Penrose pseudo-inverse of the symmetric positive semi-definite n x n `a`.
pub fn pinv(a: &[f64], n: usize) -> Vec<f64> {
    if let Some(inv) = cholesky_inverse(a, n) {
        return inv;
    }
    let (s, u) = eigen(a, n);
    let tol = threshold(&s);
    let mut out = vec![0.0; n * n];
    for (k, &sk) in s.iter().enumerate() {
        if sk > tol {
            for i in 0..n {
                let w = u[(i, k)] / sk;
                for j in 0..n {
                    out[i * n + j] += w * u[(j, k)];
                }
            }
        }
    }
    out
}

/// ln det of the symmetric positive semi-definite `a` over its range (the sum of the logs of
/// its non-zero eigenvalues), and its rank.
pub fn log_det(a: &[f64], n: usize) -> (f64, usize) {
    let (s, _) = eigen(a, n);
    let tol = threshold(&s);
    s.iter().filter(|v| **v > tol).fold((0.0, 0), |(l, r), v| (l + v.ln(), r + 1))
}

/// The smallest eigenvalue of the symmetric `a`.
pub fn min_eigenvalue(a: &[f64], n: usize) -> f64 {
    eigen(a, n).0.into_iter().fold(f64::INFINITY, f64::min)
}

/// Covariance of rows `v` given rows `given` of the covariance `a` (n columns):
/// A_vv - A_vg A_gg^+ A_gv.
pub fn conditional(a: &[f64], n: usize, v: &[usize], given: &[usize]) -> Vec<f64> {
    let avv = pick(a, n, v, v);
    if given.is_empty() {
        return avv;
    }
    let (d, g) = (v.len(), given.len());
    let avg = pick(a, n, v, given);
    let b = mul(&avg, &pinv(&pick(a, n, given, given), g), d, g, g);
    let red = mul(&b, &transpose(&avg, g, d), d, g, d);
    avv.iter().zip(&red).map(|(x, y)| x - y).collect()
}

/// I(v; r | g) of a Gaussian with covariance `a`: half the log ratio of v's conditional
/// variances given g and given g and r, the KL divergence that dropping the direct dependence of
/// v on r costs (Paskin's thinning cost).
pub fn mutual_information(a: &[f64], n: usize, v: &[usize], r: &[usize], g: &[usize]) -> f64 {
    if r.is_empty() {
        return 0.0;
    }
    let both: Vec<usize> = g.iter().chain(r).copied().collect();
    let (l0, _) = log_det(&conditional(a, n, v, g), v.len());
    let (l1, _) = log_det(&conditional(a, n, v, &both), v.len());
    (0.5 * (l0 - l1)).max(0.0)
}

/// KL(p || q) between two Gaussians over the same variables, the entry `angle` of the mean
/// difference wrapped (the heading).
pub fn kl_divergence(p: (&[f64], &[f64]), q: (&[f64], &[f64]), angle: usize) -> f64 {
    let n = p.0.len();
    let qi = pinv(q.1, n);
    let d: Vec<f64> =
        p.0.iter()
            .zip(q.0)
            .enumerate()
            .map(|(i, (a, b))| if i == angle { bel_kernels::slam_model::wrap(a - b) } else { a - b })
            .collect();
    let trace: f64 = (0..n).map(|i| (0..n).map(|k| qi[i * n + k] * p.1[k * n + i]).sum::<f64>()).sum();
    let maha: f64 = (0..n).map(|i| d[i] * (0..n).map(|k| qi[i * n + k] * d[k]).sum::<f64>()).sum();
    let (lq, _) = log_det(q.1, n);
    let (lp, _) = log_det(p.1, n);
    0.5 * (trace + maha - n as f64 + lq - lp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pseudo_inverse_of_a_singular_covariance() {
        // Rank 1: [1 2; 2 4] = v v^T with v = (1, 2); pinv = v v^T / |v|^4.
        let p = pinv(&[1.0, 2.0, 2.0, 4.0], 2);
        for (g, w) in p.iter().zip([1.0, 2.0, 2.0, 4.0].map(|x| x / 25.0)) {
            assert!((g - w).abs() < 1e-12, "{p:?}");
        }
        let p = pinv(&[4.0, 1.0, 1.0, 3.0], 2);
        let id = mul(&p, &[4.0, 1.0, 1.0, 3.0], 2, 2, 2);
        assert!((id[0] - 1.0).abs() < 1e-12 && id[1].abs() < 1e-12 && (id[3] - 1.0).abs() < 1e-12);
        assert_eq!(log_det(&[1.0, 2.0, 2.0, 4.0], 2).1, 1);
    }

    #[test]
    fn the_cholesky_path_cuts_what_the_eigendecomposition_cuts() {
        // Eigenvalues 1 and 1e-9 along (1, 1) / sqrt 2 and (1, -1) / sqrt 2: positive definite,
        // so Cholesky succeeds, but the small one is below the cut and must be dropped.
        let (big, small) = (1.0, 1e-9);
        let a = [(big + small) / 2.0, (big - small) / 2.0, (big - small) / 2.0, (big + small) / 2.0];
        let p = pinv(&a, 2);
        assert!(p.iter().all(|x| (x - 0.5).abs() < 1e-6), "{p:?}");
        // Well conditioned: the inverse.
        let b = [2.0, 0.5, 0.1, 0.5, 1.0, 0.2, 0.1, 0.2, 3.0];
        let id = mul(&pinv(&b, 3), &b, 3, 3, 3);
        assert!(id.iter().enumerate().all(|(k, x)| (x - f64::from(u8::from(k % 4 == 0))).abs() < 1e-12), "{id:?}");
    }

    #[test]
    fn mutual_information_of_a_correlated_pair() {
        // Unit variances, correlation rho: I = -ln(1 - rho^2) / 2.
        let rho: f64 = 0.6;
        let a = [1.0, rho, rho, 1.0];
        let i = mutual_information(&a, 2, &[0], &[1], &[]);
        assert!((i + 0.5 * (1.0 - rho * rho).ln()).abs() < 1e-12, "{i}");
        assert_eq!(mutual_information(&[1.0, 0.0, 0.0, 1.0], 2, &[0], &[1], &[]), 0.0);
    }
}

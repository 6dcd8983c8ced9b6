//! Moment matching in f64 with a quadrature [`Rule`]: points `x = mu + L z` of N(mu, L L^T).
//!
//! - [`tilt_log`] / [`tilt`]: for a nonnegative factor g (e.g. the softmax probability of an
//!   observed class given continuous parents x), Z = E[g(x)] and the mean and covariance of the
//!   tilted density g(x) N(x; mu, Sigma) / Z, the Gaussian that replaces the product.
//! - [`nonlinear_joint`]: for a nonlinear CPD y = f(x) + e, e ~ N(0, R), the Gaussian with the
//!   mean and covariance of (x, y) (the unscented / cubature transform).
//!
//! The log-factor form is the primary one: the factor's values are shifted by their maximum
//! before exponentiating (log-sum-exp), so a factor far in its tail (a softmax probability of
//! 1e-300) neither underflows Z to 0 nor loses the moments. Covariances are accumulated in two
//! passes about the mean, so no E[x x^T] - m m^T cancellation.

use super::rules::Rule;
use crate::runtime::{Result, invalid};

/// A Gaussian N(mu, L L^T) by its mean and lower Cholesky factor (d x d, row-major).
#[derive(Clone, Debug, PartialEq)]
pub struct Gaussian {
    mean: Vec<f64>,
    chol: Vec<f64>,
}

impl Gaussian {
    /// From a mean and a symmetric positive-definite covariance (d x d, row-major).
    pub fn new(mean: Vec<f64>, cov: &[f64]) -> Result<Gaussian> {
        let d = mean.len();
        if d == 0 || cov.len() != d * d {
            return Err(invalid(format!("a Gaussian of dimension {d} needs {} covariance entries", d * d)));
        }
        if !cov.iter().all(|v| v.is_finite()) {
            return Err(invalid("covariance holds a NaN or an infinity"));
        }
        let mut l = vec![0.0; d * d];
        for j in 0..d {
            let s = cov[j * d + j] - (0..j).map(|k| l[j * d + k] * l[j * d + k]).sum::<f64>();
            if s <= 0.0 {
                return Err(invalid(format!("covariance is not positive definite (pivot {j})")));
            }
            l[j * d + j] = s.sqrt();
            for i in j + 1..d {
                let v = cov[i * d + j] - (0..j).map(|k| l[i * d + k] * l[j * d + k]).sum::<f64>();
                l[i * d + j] = v / l[j * d + j];
            }
        }
        Gaussian::from_cholesky(mean, l)
    }

    /// From a mean and a lower-triangular factor with positive diagonal (entries above the
    /// diagonal must be 0, so a full matrix passed by mistake is caught).
    pub fn from_cholesky(mean: Vec<f64>, chol: Vec<f64>) -> Result<Gaussian> {
        let d = mean.len();
        if d == 0 || chol.len() != d * d {
            return Err(invalid(format!("a Gaussian of dimension {d} needs {} Cholesky entries", d * d)));
        }
        if !mean.iter().chain(&chol).all(|v| v.is_finite()) {
            return Err(invalid("mean or Cholesky factor holds a NaN or an infinity"));
        }
        for i in 0..d {
            if chol[i * d + i] <= 0.0 || (i + 1..d).any(|j| chol[i * d + j] != 0.0) {
                return Err(invalid(format!(
                    "Cholesky factor row {i} is not lower triangular with a positive diagonal"
                )));
            }
        }
        Ok(Gaussian { mean, chol })
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }
    /// The lower Cholesky factor, d x d row-major.
    pub fn chol(&self) -> &[f64] {
        &self.chol
    }
    /// Sigma = L L^T, d x d row-major.
    pub fn cov(&self) -> Vec<f64> {
        let d = self.dim();
        let mut s = vec![0.0; d * d];
        for i in 0..d {
            for j in 0..d {
                s[i * d + j] = (0..=i.min(j)).map(|k| self.chol[i * d + k] * self.chol[j * d + k]).sum();
            }
        }
        s
    }

    /// delta = L z (the offset of the rule point from the mean).
    fn offset(&self, z: &[f64], delta: &mut [f64]) {
        let d = self.dim();
        for (i, di) in delta.iter_mut().enumerate().take(d) {
            *di = (0..=i).map(|k| self.chol[i * d + k] * z[k]).sum();
        }
    }
}

/// A tilted Gaussian's moments: log Z = log E[g(x)], and the mean and covariance (d x d,
/// row-major) of g(x) N(x; mu, Sigma) / Z.
#[derive(Clone, Debug, PartialEq)]
pub struct Tilted {
    pub log_z: f64,
    pub mean: Vec<f64>,
    pub cov: Vec<f64>,
}

/// The Gaussian approximation of (x, y) for y = f(x) + e: mean (d + m) and covariance
/// ((d + m) x (d + m), row-major), x first.
#[derive(Clone, Debug, PartialEq)]
pub struct JointGaussian {
    pub mean: Vec<f64>,
    pub cov: Vec<f64>,
}

/// Tilted moments of N(mu, Sigma) by a factor given as its logarithm `log_g` (-inf for a zero).
/// Errors: `log_g` returns NaN or +inf; the factor is zero at every point; the rule's signed
/// weights make Z non-positive (possible with [`Rule::Stroud5`] for d > 4).
pub fn tilt_log(gauss: &Gaussian, rule: &Rule, log_g: impl Fn(&[f64]) -> f64) -> Result<Tilted> {
    let (points, weights) = rule.points_and_weights(gauss.dim())?;
    tilt_log_with(gauss, &points, &weights, log_g)
}

/// [`tilt_log`] with the rule's standard-normal `points` and `weights` given, for callers that
/// tilt many Gaussians of one dimension with one rule and build it once.
pub fn tilt_log_with(
    gauss: &Gaussian,
    points: &[Vec<f64>],
    weights: &[f64],
    log_g: impl Fn(&[f64]) -> f64,
) -> Result<Tilted> {
    let d = gauss.dim();
    if points.len() != weights.len() || points.iter().any(|z| z.len() != d) {
        return Err(invalid(format!(
            "{} points and {} weights for a {d}-dimensional Gaussian",
            points.len(),
            weights.len()
        )));
    }
    let mut x = vec![0.0; d];
    let mut deltas = Vec::with_capacity(points.len());
    let mut logs = Vec::with_capacity(points.len());
    for z in points {
        let mut delta = vec![0.0; d];
        gauss.offset(z, &mut delta);
        for i in 0..d {
            x[i] = gauss.mean[i] + delta[i];
        }
        let a = log_g(&x);
        if a.is_nan() || a == f64::INFINITY {
            return Err(invalid(format!("log-factor is {a} at x = {x:?}")));
        }
        logs.push(a);
        deltas.push(delta);
    }
    let top = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if top == f64::NEG_INFINITY {
        return Err(invalid("the factor is zero at every quadrature point"));
    }
    let e: Vec<f64> = logs.iter().zip(weights).map(|(a, w)| w * (a - top).exp()).collect();
    let s0: f64 = e.iter().sum();
    // Every term is finite (finite weight times exp of a non-positive number), so s0 is too.
    if s0 <= 0.0 {
        return Err(invalid(format!("the rule's signed weights give a non-positive normaliser {s0}")));
    }
    let mut m = vec![0.0; d];
    for (ep, delta) in e.iter().zip(&deltas) {
        for i in 0..d {
            m[i] += ep * delta[i] / s0;
        }
    }
    let mut cov = vec![0.0; d * d];
    for (ep, delta) in e.iter().zip(&deltas) {
        for i in 0..d {
            for j in 0..d {
                cov[i * d + j] += ep * (delta[i] - m[i]) * (delta[j] - m[j]) / s0;
            }
        }
    }
    let mean = (0..d).map(|i| gauss.mean[i] + m[i]).collect();
    Ok(Tilted { log_z: top + s0.ln(), mean, cov })
}

/// [`tilt_log`] for a factor given directly; its values must be finite and nonnegative.
pub fn tilt(gauss: &Gaussian, rule: &Rule, g: impl Fn(&[f64]) -> f64) -> Result<Tilted> {
    tilt_log(gauss, rule, |x| {
        let v = g(x);
        // A negative factor is not a density weight: report it as NaN, which tilt_log rejects.
        if v >= 0.0 { v.ln() } else { f64::NAN }
    })
}

/// log softmax_k(W x + b) for a K-class softmax with weights `w` (K x d, row-major) and biases
/// `b` (K), by log-sum-exp so no class probability underflows to log 0.
pub fn softmax_log_prob(w: &[f64], b: &[f64], class: usize, x: &[f64]) -> f64 {
    let d = x.len();
    // The logits on the stack for up to 16 classes: this runs at every quadrature point.
    let (mut stack, mut heap) = ([0.0f64; 16], Vec::new());
    let logits: &mut [f64] = if b.len() <= stack.len() {
        &mut stack[..b.len()]
    } else {
        heap.resize(b.len(), 0.0);
        &mut heap
    };
    for (j, (l, bj)) in logits.iter_mut().zip(b).enumerate() {
        *l = bj + (0..d).map(|i| w[j * d + i] * x[i]).sum::<f64>();
    }
    let top = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let lse = top + logits.iter().map(|l| (l - top).exp()).sum::<f64>().ln();
    logits[class] - lse
}

/// Gaussian approximation of (x, y) for y = f(x) + e, x ~ N(mu, Sigma), e ~ N(0, R) with `R`
/// (m x m, row-major) and `f` writing its m outputs into the slice it is given. The x block is
/// Sigma itself; the rule supplies `E[f]`, `Cov(x, f)` and `Cov(f)`, to which R is added.
pub fn nonlinear_joint(
    gauss: &Gaussian,
    rule: &Rule,
    m: usize,
    f: impl Fn(&[f64], &mut [f64]),
    noise_cov: &[f64],
) -> Result<JointGaussian> {
    let d = gauss.dim();
    if m == 0 || noise_cov.len() != m * m {
        return Err(invalid(format!("noise covariance of {} entries for {m} outputs", noise_cov.len())));
    }
    if !noise_cov.iter().all(|v| v.is_finite()) {
        return Err(invalid("noise covariance holds a NaN or an infinity"));
    }
    let (points, weights) = rule.points_and_weights(d)?;
    let mut x = vec![0.0; d];
    let mut deltas = Vec::with_capacity(points.len());
    let mut ys = Vec::with_capacity(points.len());
    for z in &points {
        let mut delta = vec![0.0; d];
        gauss.offset(z, &mut delta);
        for i in 0..d {
            x[i] = gauss.mean[i] + delta[i];
        }
        let mut y = vec![0.0; m];
        f(&x, &mut y);
        if !y.iter().all(|v| v.is_finite()) {
            return Err(invalid(format!("f(x) = {y:?} is not finite at x = {x:?}")));
        }
        ys.push(y);
        deltas.push(delta);
    }
    let mut ybar = vec![0.0; m];
    for (w, y) in weights.iter().zip(&ys) {
        for k in 0..m {
            ybar[k] += w * y[k];
        }
    }
    let n = d + m;
    let mut cov = vec![0.0; n * n];
    let sigma = gauss.cov();
    for i in 0..d {
        cov[i * n..i * n + d].copy_from_slice(&sigma[i * d..(i + 1) * d]);
    }
    for (w, (delta, y)) in weights.iter().zip(deltas.iter().zip(&ys)) {
        for k in 0..m {
            let dy = y[k] - ybar[k];
            for i in 0..d {
                cov[i * n + d + k] += w * delta[i] * dy;
            }
            for l in 0..m {
                cov[(d + k) * n + d + l] += w * dy * (y[l] - ybar[l]);
            }
        }
    }
    for k in 0..m {
        for i in 0..d {
            cov[(d + k) * n + i] = cov[i * n + d + k];
        }
        for l in 0..m {
            cov[(d + k) * n + d + l] += noise_cov[k * m + l];
        }
    }
    let mean = gauss.mean.iter().copied().chain(ybar).collect();
    Ok(JointGaussian { mean, cov })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gauss2() -> Gaussian {
        Gaussian::new(vec![0.3, -0.5], &[1.0, 0.4, 0.4, 0.8]).unwrap()
    }

    #[test]
    fn a_constant_factor_returns_the_gaussian_itself() {
        let g = gauss2();
        for rule in [Rule::GaussHermite { n: 3 }, Rule::Unscented3, Rule::Stroud5] {
            let t = tilt(&g, &rule, |_| 2.0).unwrap();
            assert!((t.log_z - 2f64.ln()).abs() < 1e-12);
            for (a, b) in t.mean.iter().zip(g.mean()) {
                assert!((a - b).abs() < 1e-12);
            }
            for (a, b) in t.cov.iter().zip(g.cov()) {
                assert!((a - b).abs() < 1e-12, "{rule:?}");
            }
        }
    }

    #[test]
    fn a_gaussian_factor_gives_the_exact_product() {
        // g(x) = exp(-(x - 1)^2 / 2) on N(0, 1): Z = N(1; 0, 2) sqrt(2 pi), mean 1/2, var 1/2; not a
        // polynomial, so 20 points are accurate to about 1e-10, not exact.
        let g = Gaussian::new(vec![0.0], &[1.0]).unwrap();
        let t = tilt_log(&g, &Rule::GaussHermite { n: 20 }, |x| -0.5 * (x[0] - 1.0).powi(2)).unwrap();
        let z = (-0.25f64).exp() / 2f64.sqrt();
        assert!((t.log_z - z.ln()).abs() < 1e-8, "{}", t.log_z);
        assert!((t.mean[0] - 0.5).abs() < 1e-8 && (t.cov[0] - 0.5).abs() < 1e-8, "{t:?}");
    }

    #[test]
    fn an_extreme_tail_factor_keeps_its_moments() {
        // log g = -2000 + x: the constant would underflow exp; the shift keeps it. Tilting
        // N(0, 1) by e^x gives N(1, 1) and Z = e^{-2000 + 1/2}.
        let g = Gaussian::new(vec![0.0], &[1.0]).unwrap();
        let t = tilt_log(&g, &Rule::GaussHermite { n: 30 }, |x| -2000.0 + x[0]).unwrap();
        assert!((t.log_z - (-1999.5)).abs() < 1e-9 && (t.mean[0] - 1.0).abs() < 1e-9 && (t.cov[0] - 1.0).abs() < 1e-8);
    }

    #[test]
    fn a_linear_cpd_gives_the_exact_joint() {
        // y = A x + c + e: mean A mu + c, Cov(x, y) = Sigma A^T, Cov(y) = A Sigma A^T + R.
        let g = gauss2();
        let j = nonlinear_joint(&g, &Rule::Unscented3, 1, |x, y| y[0] = 2.0 * x[0] - x[1] + 0.5, &[0.1]).unwrap();
        let s = g.cov();
        assert!((j.mean[2] - (2.0 * 0.3 + 0.5 + 0.5)).abs() < 1e-12);
        let sxy = [2.0 * s[0] - s[1], 2.0 * s[2] - s[3]];
        assert!((j.cov[2] - sxy[0]).abs() < 1e-12 && (j.cov[5] - sxy[1]).abs() < 1e-12 && j.cov[6] == j.cov[2]);
        assert!((j.cov[8] - (2.0 * sxy[0] - sxy[1] + 0.1)).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        assert!(Gaussian::new(vec![0.0, 0.0], &[1.0, 2.0, 2.0, 1.0]).is_err());
        assert!(Gaussian::from_cholesky(vec![0.0, 0.0], vec![1.0, 0.5, 0.0, 1.0]).is_err());
        let g = gauss2();
        assert!(tilt(&g, &Rule::Unscented3, |_| -1.0).is_err());
        assert!(tilt(&g, &Rule::Unscented3, |_| 0.0).is_err());
        assert!(tilt_log(&g, &Rule::Unscented3, |_| f64::NAN).is_err());
        assert!(nonlinear_joint(&g, &Rule::Unscented3, 1, |_, y| y[0] = f64::INFINITY, &[1.0]).is_err());
        // Degree-5 rule in 6 dimensions: negative axis weights and a factor living on the axes.
        let g6 = Gaussian::new(vec![0.0; 6], &identity(6)).unwrap();
        let axis_only = |x: &[f64]| if x.iter().filter(|v| v.abs() > 1e-9).count() == 1 { 1.0 } else { 0.0 };
        assert!(tilt(&g6, &Rule::Stroud5, axis_only).is_err());
    }

    fn identity(d: usize) -> Vec<f64> {
        (0..d * d).map(|k| if k % (d + 1) == 0 { 1.0 } else { 0.0 }).collect()
    }
}

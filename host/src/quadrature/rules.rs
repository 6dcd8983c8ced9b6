//! Quadrature rules for integrals against the standard normal N(0, I_d): points z_p and weights
//! w_p with sum_p w_p h(z_p) = E[h(z)] exactly for every polynomial h of total degree at most the
//! rule's [`Rule::degree`].
//!
//! - [`Rule::GaussHermite`]: the tensor product of the n-point Gauss-Hermite rule (n^d points).
//!   Exact for each exponent up to 2n - 1, hence total degree 2n - 1; it is the accurate choice
//!   in low dimension and the only one whose accuracy grows without limit.
//! - [`Rule::Unscented3`]: the spherical-radial degree-3 rule of the cubature Kalman filter
//!   (the unscented transform with kappa = 0): 2d points +-sqrt(d) e_i, weight 1/(2d).
//! - [`Rule::Stroud5`]: a degree-5 rule with 2d^2 + 1 points (the centre, +-sqrt(d+2) e_i, and
//!   +-sqrt((d+2)/2)(e_i +- e_j)). Its axis weights (4 - d) / (2 (d+2)^2) are negative for
//!   d > 4, so a tilted normaliser computed with it can come out non-positive.
//! - [`Rule::Smolyak`]: the Smolyak sparse grid of level k over the 1-D Gauss-Hermite rules
//!   with 1, 2, ..., k + 1 points (Novak and Ritter's construction): the combination
//!   sum over |i| in [q - d + 1, q] of (-1)^(q - |i|) C(d - 1, q - |i|) Q_(i_1) x ... x Q_(i_d),
//!   q = d + k, coincident points merged. It is exact for total degree 2k + 1 with far fewer
//!   points than the tensor rule of that degree in high dimension (d = 10, degree 5: 221
//!   points against 3^10 = 59,049). Its weights are negative, and large, at the centre and on
//!   the axes (the 1-D rules are not nested), so sharply peaked integrands cancel badly in f32:
//!   it suits smooth integrands in moderate dimension. Written here
//!   because no maintained crate builds Gaussian-weight sparse grids.
//!
//! The 1-D Gauss-Hermite rule comes from Golub-Welsch: the nodes are the eigenvalues of the
//! Jacobi matrix of the probabilists' Hermite polynomials (zero diagonal, sqrt(k) off it) and the
//! weights are the squared first components of its unit eigenvectors. The eigenproblem is solved
//! here by implicit QL on the tridiagonal matrix, tracking only the eigenvectors' first row,
//! which keeps the cost O(n^2) and needs no linear-algebra dependency.

use crate::runtime::{BelError, Result, invalid};

/// The most points a rule may have, so a tensor rule in a high dimension is an error instead of
/// an allocation that cannot finish.
pub const MAX_RULE_POINTS: usize = 1 << 22;

/// The most 1-D Gauss-Hermite points: past this the smallest weights underflow f64.
pub const MAX_HERMITE_POINTS: usize = 200;

/// A quadrature rule for N(0, I_d), given its dimension when points are asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rule {
    /// Tensor-product Gauss-Hermite with `n` points per dimension.
    GaussHermite { n: usize },
    /// Spherical-radial degree-3 rule (2d points).
    Unscented3,
    /// Stroud-type degree-5 rule (2d^2 + 1 points).
    Stroud5,
    /// Smolyak sparse grid of level `level` (degree 2 level + 1).
    Smolyak { level: usize },
}

/// The highest Smolyak level: its largest 1-D rule has `MAX_SMOLYAK_LEVEL + 1` points.
pub const MAX_SMOLYAK_LEVEL: usize = 20;

impl std::str::FromStr for Rule {
    type Err = crate::runtime::BelError;

    /// `gh:N` (N > 0), `ut3`, `stroud5` or `smolyak:K` (K up to [`MAX_SMOLYAK_LEVEL`]).
    fn from_str(text: &str) -> Result<Rule> {
        let bad = || invalid(format!("unknown rule {text:?}: gh:N (N > 0), ut3, stroud5 or smolyak:K"));
        match text.split_once(':') {
            Some(("gh", n)) => Ok(Rule::GaussHermite { n: n.parse().ok().filter(|&n| n > 0).ok_or_else(bad)? }),
            Some(("smolyak", k)) => {
                Ok(Rule::Smolyak { level: k.parse().ok().filter(|&k| k <= MAX_SMOLYAK_LEVEL).ok_or_else(bad)? })
            }
            None if text == "ut3" => Ok(Rule::Unscented3),
            None if text == "stroud5" => Ok(Rule::Stroud5),
            _ => Err(bad()),
        }
    }
}

impl Rule {
    /// The total polynomial degree the rule integrates exactly (it fails for some monomial of
    /// the next degree, which the tests check).
    pub fn degree(&self) -> usize {
        match *self {
            Rule::GaussHermite { n } => (2 * n).saturating_sub(1),
            Rule::Unscented3 => 3,
            Rule::Stroud5 => 5,
            Rule::Smolyak { level } => 2 * level + 1,
        }
    }

    /// Number of points in dimension `d`, or an error when it would pass [`MAX_RULE_POINTS`].
    pub fn len(&self, d: usize) -> Result<usize> {
        check(self, d)?;
        let n = match *self {
            Rule::GaussHermite { n } => {
                let too_many = || BelError::TooLarge {
                    what: format!("{n}-point Gauss-Hermite tensor rule in {d} dimensions"),
                    needed: u64::MAX,
                    limit: MAX_RULE_POINTS as u64,
                };
                let mut total = 1usize;
                for _ in 0..d {
                    total = total.checked_mul(n).ok_or_else(too_many)?;
                }
                total
            }
            Rule::Unscented3 => 2 * d,
            Rule::Stroud5 => 2 * d * d + 1,
            Rule::Smolyak { level } => smolyak(d, level)?.1.len(),
        };
        if n > MAX_RULE_POINTS {
            return Err(BelError::TooLarge {
                what: format!("{self:?} rule in {d} dimensions"),
                needed: n as u64,
                limit: MAX_RULE_POINTS as u64,
            });
        }
        Ok(n)
    }

    /// Whether the rule has no points (never, for a valid rule; kept for clippy's `len` rule).
    pub fn is_empty(&self, d: usize) -> Result<bool> {
        Ok(self.len(d)? == 0)
    }

    /// The points (each of length `d`) and weights (summing to 1) in dimension `d`.
    pub fn points_and_weights(&self, d: usize) -> Result<(Vec<Vec<f64>>, Vec<f64>)> {
        if let Rule::Smolyak { level } = *self {
            check(self, d)?;
            return smolyak(d, level);
        }
        let count = self.len(d)?;
        let mut points = Vec::with_capacity(count);
        let mut weights = Vec::with_capacity(count);
        match *self {
            Rule::GaussHermite { n } => {
                let (x, w) = gauss_hermite(n)?;
                let mut idx = vec![0usize; d];
                for _ in 0..count {
                    points.push(idx.iter().map(|&i| x[i]).collect());
                    weights.push(idx.iter().map(|&i| w[i]).product());
                    // Odometer over the n^d index tuples, last dimension fastest.
                    for slot in idx.iter_mut().rev() {
                        *slot += 1;
                        if *slot < n {
                            break;
                        }
                        *slot = 0;
                    }
                }
            }
            Rule::Unscented3 => {
                let r = (d as f64).sqrt();
                for i in 0..d {
                    for sign in [1.0, -1.0] {
                        let mut p = vec![0.0; d];
                        p[i] = sign * r;
                        points.push(p);
                        weights.push(0.5 / d as f64);
                    }
                }
            }
            Rule::Stroud5 => {
                let df = d as f64;
                let (r, s) = ((df + 2.0).sqrt(), ((df + 2.0) / 2.0).sqrt());
                let q = (df + 2.0) * (df + 2.0);
                points.push(vec![0.0; d]);
                weights.push(2.0 / (df + 2.0));
                for i in 0..d {
                    for sign in [1.0, -1.0] {
                        let mut p = vec![0.0; d];
                        p[i] = sign * r;
                        points.push(p);
                        weights.push((4.0 - df) / (2.0 * q));
                    }
                }
                for i in 0..d {
                    for j in i + 1..d {
                        for (si, sj) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                            let mut p = vec![0.0; d];
                            p[i] = si * s;
                            p[j] = sj * s;
                            points.push(p);
                            weights.push(1.0 / q);
                        }
                    }
                }
            }
            Rule::Smolyak { .. } => unreachable!("returned above"),
        }
        Ok((points, weights))
    }

    /// The rule flattened to f32 for the kernel: points row by row (`len * d` floats) and weights.
    pub fn points_and_weights_f32(&self, d: usize) -> Result<(Vec<f32>, Vec<f32>)> {
        let (p, w) = self.points_and_weights(d)?;
        Ok((p.iter().flatten().map(|&v| v as f32).collect(), w.iter().map(|&v| v as f32).collect()))
    }
}

fn check(rule: &Rule, d: usize) -> Result<()> {
    if d == 0 {
        return Err(invalid("a quadrature rule needs dimension >= 1"));
    }
    if let Rule::GaussHermite { n } = *rule
        && !(1..=MAX_HERMITE_POINTS).contains(&n)
    {
        return Err(invalid(format!("Gauss-Hermite points {n} outside 1..={MAX_HERMITE_POINTS}")));
    }
    if let Rule::Smolyak { level } = *rule
        && level > MAX_SMOLYAK_LEVEL
    {
        return Err(invalid(format!("Smolyak level {level} outside 0..={MAX_SMOLYAK_LEVEL}")));
    }
    Ok(())
}

/// Binomial coefficient C(n, k) in f64 (exact for the small arguments used here).
fn binomial(n: usize, k: usize) -> f64 {
    (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
}

/// The Smolyak grid of [`Rule::Smolyak`]: every level vector i (entries >= 1) with
/// q - d + 1 <= |i| <= q contributes its tensor rule with the combination coefficient; points
/// equal to the last bit (the 1-D nodes are symmetric and the centre node is exactly 0) are
/// merged, and points whose weights cancel are dropped.
fn smolyak(d: usize, level: usize) -> Result<(Vec<Vec<f64>>, Vec<f64>)> {
    if d == 0 {
        return Err(invalid("a quadrature rule needs dimension >= 1"));
    }
    let rules: Vec<(Vec<f64>, Vec<f64>)> = (1..=level + 1)
        .map(|n| {
            gauss_hermite(n).map(|(x, w)| {
                // Snap the centre node and mirror the rest, so equal nodes of different rules
                // and +-x pairs compare equal bit for bit.
                let x = (0..n).map(|i| if 2 * i + 1 == n { 0.0 } else { x[i] - x[n - 1 - i] } / 2.0).collect();
                (x, w)
            })
        })
        .collect::<Result<_>>()?;
    let q = d + level;
    let mut merged: std::collections::BTreeMap<Vec<u64>, f64> = std::collections::BTreeMap::new();
    let mut seen = 0usize;
    // Every level vector with entries in 1..=level + 1 and |i| <= q, by odometer.
    let mut idx = vec![1usize; d];
    loop {
        let sum: usize = idx.iter().sum();
        if sum + d > q && sum <= q {
            let c = binomial(d - 1, q - sum) * if (q - sum).is_multiple_of(2) { 1.0 } else { -1.0 };
            let count: usize = idx.iter().product();
            seen = seen.saturating_add(count);
            if seen > MAX_RULE_POINTS {
                return Err(BelError::TooLarge {
                    what: format!("Smolyak level {level} rule in {d} dimensions"),
                    needed: seen as u64,
                    limit: MAX_RULE_POINTS as u64,
                });
            }
            let mut j = vec![0usize; d];
            for _ in 0..count {
                let key: Vec<u64> = (0..d).map(|k| rules[idx[k] - 1].0[j[k]].to_bits()).collect();
                let w: f64 = (0..d).map(|k| rules[idx[k] - 1].1[j[k]]).product();
                *merged.entry(key).or_insert(0.0) += c * w;
                for k in (0..d).rev() {
                    j[k] += 1;
                    if j[k] < idx[k] {
                        break;
                    }
                    j[k] = 0;
                }
            }
        }
        // Next level vector, last entry fastest, entries kept so |i| <= q.
        let mut k = d;
        loop {
            if k == 0 {
                let (points, weights) = merged
                    .into_iter()
                    .filter(|(_, w)| w.abs() > 1e-15)
                    .map(|(key, w)| (key.into_iter().map(f64::from_bits).collect(), w))
                    .unzip();
                return Ok((points, weights));
            }
            k -= 1;
            idx[k] += 1;
            if idx.iter().sum::<usize>() <= q {
                break;
            }
            idx[k] = 1;
        }
    }
}

/// The n-point Gauss-Hermite rule for the probabilists' weight exp(-x^2/2)/sqrt(2 pi): nodes in
/// increasing order and weights summing to 1, exact for polynomials of degree up to 2n - 1.
pub fn gauss_hermite(n: usize) -> Result<(Vec<f64>, Vec<f64>)> {
    if !(1..=MAX_HERMITE_POINTS).contains(&n) {
        return Err(invalid(format!("Gauss-Hermite points {n} outside 1..={MAX_HERMITE_POINTS}")));
    }
    // Jacobi matrix of He_k: x He_k = He_{k+1} + k He_{k-1}, so off-diagonal sqrt(k), diagonal 0.
    let mut diag = vec![0.0; n];
    let mut off: Vec<f64> = (1..=n).map(|k| if k < n { (k as f64).sqrt() } else { 0.0 }).collect();
    let mut first = vec![0.0; n];
    first[0] = 1.0;
    tridiagonal_ql(&mut diag, &mut off, &mut first)?;
    let mut pairs: Vec<(f64, f64)> = diag.into_iter().zip(first.into_iter().map(|v| v * v)).collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    // The rule is symmetric in exact arithmetic: impose it so odd moments vanish to rounding.
    let mut x = vec![0.0; n];
    let mut w = vec![0.0; n];
    for i in 0..n {
        let j = n - 1 - i;
        x[i] = 0.5 * (pairs[i].0 - pairs[j].0);
        w[i] = 0.5 * (pairs[i].1 + pairs[j].1);
    }
    let total: f64 = w.iter().sum();
    w.iter_mut().for_each(|v| *v /= total);
    Ok((x, w))
}

/// Implicit QL with Wilkinson shifts on the symmetric tridiagonal matrix with diagonal `d` and
/// off-diagonal `e` (`e[i]` couples i and i + 1; `e[n-1]` is ignored). On return `d` holds the
/// eigenvalues and `z` (the first row of the identity on entry) the first row of the
/// eigenvector matrix: the plane rotations act on each row independently, so one row suffices.
fn tridiagonal_ql(d: &mut [f64], e: &mut [f64], z: &mut [f64]) -> Result<()> {
    let n = d.len();
    for l in 0..n {
        let mut iterations = 0;
        loop {
            let mut m = l;
            while m + 1 < n {
                let scale = d[m].abs() + d[m + 1].abs();
                if e[m].abs() <= f64::EPSILON * scale {
                    break;
                }
                m += 1;
            }
            if m == l {
                break;
            }
            iterations += 1;
            if iterations > 60 {
                return Err(invalid(format!("tridiagonal eigenvalue {l} of {n} did not converge")));
            }
            let mut g = (d[l + 1] - d[l]) / (2.0 * e[l]);
            let mut r = g.hypot(1.0);
            g = d[m] - d[l] + e[l] / (g + r.copysign(g));
            let (mut s, mut c, mut p) = (1.0, 1.0, 0.0);
            let mut deflated = false;
            let mut i = m;
            while i > l {
                i -= 1;
                let f = s * e[i];
                let b = c * e[i];
                r = f.hypot(g);
                e[i + 1] = r;
                if r == 0.0 {
                    d[i + 1] -= p;
                    e[m] = 0.0;
                    deflated = true;
                    break;
                }
                s = f / r;
                c = g / r;
                g = d[i + 1] - p;
                r = (d[i] - g) * s + 2.0 * c * b;
                p = s * r;
                d[i + 1] = g + p;
                g = c * r - b;
                let zi1 = z[i + 1];
                z[i + 1] = s * z[i] + c * zi1;
                z[i] = c * z[i] - s * zi1;
            }
            if deflated {
                continue;
            }
            d[l] -= p;
            e[l] = g;
            e[m] = 0.0;
        }
    }
    Ok(())
}

impl crate::ops::QuadratureRule for Rule {
    fn points_and_weights_f32(&self, dim: usize) -> Result<(Vec<f32>, Vec<f32>)> {
        Rule::points_and_weights_f32(self, dim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// E[z^k] for z ~ N(0, 1): (k-1)!! for even k, 0 for odd.
    fn normal_moment(k: usize) -> f64 {
        if k % 2 == 1 { 0.0 } else { (1..k).step_by(2).map(|v| v as f64).product() }
    }

    /// Every exponent vector of length d with total degree exactly `deg`.
    fn monomials(d: usize, deg: usize) -> Vec<Vec<usize>> {
        if d == 1 {
            return vec![vec![deg]];
        }
        let mut out = Vec::new();
        for first in 0..=deg {
            for mut rest in monomials(d - 1, deg - first) {
                rest.insert(0, first);
                out.push(rest);
            }
        }
        out
    }

    /// (rule value, exact value, scale) of a monomial; the scale rounds odd exponents up so
    /// odd monomials, exactly 0, are judged against the size of the terms that cancel.
    fn integrate(points: &[Vec<f64>], weights: &[f64], exps: &[usize]) -> (f64, f64, f64) {
        let got: f64 = points
            .iter()
            .zip(weights)
            .map(|(p, w)| w * p.iter().zip(exps).map(|(x, &k)| x.powi(k as i32)).product::<f64>())
            .sum();
        let exact: f64 = exps.iter().map(|&k| normal_moment(k)).product();
        let scale: f64 = exps.iter().map(|&k| normal_moment(k + k % 2)).product();
        (got, exact, scale.max(1.0))
    }

    fn rules_to_check() -> Vec<(Rule, usize)> {
        let mut v = Vec::new();
        for d in 1..=4 {
            for n in 1..=6 {
                v.push((Rule::GaussHermite { n }, d));
            }
        }
        for d in 1..=8 {
            v.push((Rule::Unscented3, d));
            v.push((Rule::Stroud5, d));
        }
        for d in 1..=5 {
            for level in 0..=3 {
                v.push((Rule::Smolyak { level }, d));
            }
        }
        v.push((Rule::Smolyak { level: 2 }, 8));
        v
    }

    #[test]
    fn every_rule_is_exact_to_its_degree_and_fails_just_past_it() {
        for (rule, d) in rules_to_check() {
            let (points, weights) = rule.points_and_weights(d).unwrap();
            assert_eq!(points.len(), rule.len(d).unwrap());
            assert!(points.iter().all(|p| p.len() == d));
            assert!((weights.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{rule:?} d {d}: weights sum");
            for deg in 0..=rule.degree() {
                for exps in monomials(d, deg) {
                    let (got, exact, scale) = integrate(&points, &weights, &exps);
                    assert!((got - exact).abs() <= 1e-10 * scale, "{rule:?} d {d} {exps:?}: {got} vs {exact}");
                }
            }
            let fails = (rule.degree() + 1..=rule.degree() + 2).any(|deg| {
                monomials(d, deg).iter().any(|exps| {
                    let (got, exact, scale) = integrate(&points, &weights, exps);
                    (got - exact).abs() > 1e-6 * scale
                })
            });
            assert!(fails, "{rule:?} d {d}: stated degree {} is not tight", rule.degree());
        }
    }

    #[test]
    fn gauss_hermite_matches_known_rules_and_stays_accurate_for_many_points() {
        let (x, w) = gauss_hermite(3).unwrap();
        let r3 = 3f64.sqrt();
        for (a, b) in x.iter().zip([-r3, 0.0, r3]) {
            assert!((a - b).abs() < 1e-14);
        }
        for (a, b) in w.iter().zip([1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0]) {
            assert!((a - b).abs() < 1e-14);
        }
        // 40 points: exact to degree 79; check the low even moments relative to their size.
        let (x, w) = gauss_hermite(40).unwrap();
        for k in (0..=30).step_by(2) {
            let got: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(k as i32)).sum();
            assert!((got / normal_moment(k) - 1.0).abs() < 1e-10, "k {k}: {got}");
        }
        assert_eq!(gauss_hermite(MAX_HERMITE_POINTS).unwrap().0.len(), MAX_HERMITE_POINTS);
    }

    #[test]
    fn bad_rules_are_typed_errors() {
        assert!(gauss_hermite(0).is_err());
        assert!(gauss_hermite(MAX_HERMITE_POINTS + 1).is_err());
        assert!(Rule::Unscented3.points_and_weights(0).is_err());
        assert!(matches!(Rule::GaussHermite { n: 10 }.len(8), Err(BelError::TooLarge { .. })));
        assert!(matches!(Rule::GaussHermite { n: 200 }.len(100), Err(BelError::TooLarge { .. })));
        assert_eq!(Rule::GaussHermite { n: 4 }.len(3).unwrap(), 64);
        assert_eq!(Rule::Stroud5.len(8).unwrap(), 129);
        assert!(Rule::Smolyak { level: MAX_SMOLYAK_LEVEL + 1 }.len(2).is_err());
        assert!(Rule::Smolyak { level: 1 }.points_and_weights(0).is_err());
        assert!(matches!(Rule::Smolyak { level: 20 }.len(40), Err(BelError::TooLarge { .. })));
        // Sparse against tensor at degree 5 in 10 dimensions.
        assert_eq!(Rule::Smolyak { level: 2 }.len(10).unwrap(), 221);
        assert_eq!(Rule::Smolyak { level: 0 }.len(6).unwrap(), 1);
    }
}

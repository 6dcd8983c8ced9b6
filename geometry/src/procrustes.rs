//! Least-squares rigid fits (orthogonal Procrustes): the rotation that best aligns two centred
//! point sets given their cross-covariance, used by rigid CPD's M-step with its soft weights
//! and by mesh registration's local fits with hard pairs. One SVD (faer) serves both; the sign
//! of its last singular direction keeps the result a rotation, never a reflection.

use faer::Mat;

use crate::error::{GeometryError, Result};

/// The rotation maximising tr(A^T R) (Umeyama 1991; the CPD paper's Fig. 2):
/// `R = U diag(1, .., det(U V^T)) V^T` from the SVD `A = U S V^T`.
pub fn rotation<const D: usize>(a: &[[f64; D]; D]) -> Result<[[f64; D]; D]> {
    let am = Mat::<f64>::from_fn(D, D, |i, j| a[i][j]);
    let svd = am
        .svd()
        .map_err(|e| GeometryError::Dense { which: "SVD of a Procrustes cross-covariance", why: format!("{e:?}") })?;
    let (u, v) = (svd.U(), svd.V());
    let det = (u * v.transpose()).determinant();
    let mut r = [[0.0; D]; D];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, e) in row.iter_mut().enumerate() {
            *e = (0..D).map(|k| u[(i, k)] * v[(j, k)] * if k + 1 == D { det.signum() } else { 1.0 }).sum();
        }
    }
    if r.iter().flatten().any(|e| !e.is_finite()) {
        return Err(GeometryError::Dense {
            which: "SVD of a Procrustes cross-covariance",
            why: "non-finite result".into(),
        });
    }
    Ok(r)
}

/// The rotation `R` and translation `t` minimising `sum |R p + t - q|^2` over the pairs
/// `(p, q)` (Kabsch): [`fit_rigid_weighted`] with unit weights.
pub fn fit_rigid<const D: usize>(pairs: &[([f64; D], [f64; D])]) -> Result<([[f64; D]; D], [f64; D])> {
    fit_rigid_weighted(pairs.iter().map(|&(p, q)| (p, q, 1.0)))
}

/// The rotation `R` and translation `t` minimising `sum w |R p + t - q|^2` over the weighted
/// pairs `(p, q, w)` (Kabsch/Horn with weights): `R` from the weighted centred
/// cross-covariance `sum w (q - q̄)(p - p̄)^T`, then `t = q̄ - R p̄` with weighted means. Fewer
/// than `D` independent pairs leave the rotation underdetermined; it is still a rotation.
/// Errors when no pair has a positive weight or a weight is negative or not finite.
pub fn fit_rigid_weighted<const D: usize>(
    pairs: impl Iterator<Item = ([f64; D], [f64; D], f64)> + Clone,
) -> Result<([[f64; D]; D], [f64; D])> {
    let mut total = 0.0;
    let (mut cp, mut cq) = ([0.0; D], [0.0; D]);
    for (p, q, w) in pairs.clone() {
        if !(w >= 0.0 && w.is_finite()) {
            return Err(GeometryError::Degenerate(format!("a rigid fit's weight is {w}")));
        }
        total += w;
        for i in 0..D {
            cp[i] += w * p[i];
            cq[i] += w * q[i];
        }
    }
    if total <= 0.0 {
        return Err(GeometryError::Degenerate("a rigid fit needs at least one pair of positive weight".into()));
    }
    for i in 0..D {
        cp[i] /= total;
        cq[i] /= total;
    }
    let mut a = [[0.0; D]; D];
    for (p, q, w) in pairs {
        for i in 0..D {
            for j in 0..D {
                a[i][j] += w * (q[i] - cq[i]) * (p[j] - cp[j]);
            }
        }
    }
    let r = rotation(&a)?;
    let t = std::array::from_fn(|i| cq[i] - (0..D).map(|j| r[i][j] * cp[j]).sum::<f64>());
    Ok((r, t))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn apply<const D: usize>(r: &[[f64; D]; D], t: &[f64; D], p: &[f64; D]) -> [f64; D] {
        std::array::from_fn(|i| (0..D).map(|j| r[i][j] * p[j]).sum::<f64>() + t[i])
    }

    #[test]
    fn a_rotated_and_moved_copy_is_fitted_exactly() {
        let q = glam::DQuat::from_euler(glam::EulerRot::XYZ, 2.0, -0.7, 1.3);
        let m = glam::DMat3::from_quat(q);
        let t = [1.0, -2.0, 0.5];
        let pts = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 2.0, 3.0], [-1.0, 0.5, 0.2]];
        let pairs: Vec<([f64; 3], [f64; 3])> = pts
            .iter()
            .map(|p| (*p, (m * glam::DVec3::from_array(*p) + glam::DVec3::from_array(t)).to_array()))
            .collect();
        let (r, tt) = fit_rigid(&pairs).unwrap();
        for (p, q) in &pairs {
            let got = apply(&r, &tt, p);
            assert!((0..3).all(|i| (got[i] - q[i]).abs() < 1e-12), "{got:?} vs {q:?}");
        }
    }

    #[test]
    fn a_mirrored_set_still_gets_a_rotation() {
        let pts = [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0], [1.0, 1.0, 1.0]];
        let pairs: Vec<_> = pts.iter().map(|p| (*p, [-p[0], p[1], p[2]])).collect();
        let (r, _) = fit_rigid(&pairs).unwrap();
        let det = glam::DMat3::from_cols_array_2d(&r).determinant();
        assert!((det - 1.0).abs() < 1e-12, "det {det}");
        assert!(fit_rigid::<3>(&[]).is_err());
    }

    /// Weights act as repeated pairs: weight 3 on a pair is the pair three times.
    #[test]
    fn a_weight_is_a_repeated_pair() {
        let pts = [([0.0, 0.0], [0.1, 0.0]), ([1.0, 0.0], [1.0, 0.3]), ([0.0, 1.0], [-0.2, 0.9])];
        let repeated: Vec<_> = [pts[0], pts[1], pts[1], pts[1], pts[2]].to_vec();
        let (r1, t1) = fit_rigid(&repeated).unwrap();
        let w = [1.0, 3.0, 1.0];
        let (r2, t2) = fit_rigid_weighted(pts.iter().zip(w).map(|(&(p, q), w)| (p, q, w))).unwrap();
        for i in 0..2 {
            assert!((t1[i] - t2[i]).abs() < 1e-12);
            for j in 0..2 {
                assert!((r1[i][j] - r2[i][j]).abs() < 1e-12);
            }
        }
        assert!(fit_rigid_weighted(pts.iter().map(|&(p, q)| (p, q, 0.0))).is_err());
        assert!(fit_rigid_weighted(pts.iter().map(|&(p, q)| (p, q, -1.0))).is_err());
    }
}

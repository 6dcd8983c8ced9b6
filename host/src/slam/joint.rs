//! The EKF's three steps on a joint Gaussian held as a mean and a row-major covariance in which
//! three consecutive entries are the moving pose: EKF-SLAM runs them on its whole state, the thin junction
//! tree filter on the cluster that holds the pose. One copy, so the two agree to the bit where
//! the tree is a single cluster.

use bel_kernels::slam_model::{Sym2, inverse_range_bearing, sandwich2, wrap};
use rayon::prelude::*;

use crate::runtime::{Result, invalid};

/// Above this state dimension the O(n^2) covariance update is split over rows with rayon; below
/// it rows are too short for the fork-join to pay.
pub const PARALLEL_DIM: usize = 256;

/// Moves the pose, the three entries from `at`, to `pose` with motion Jacobians `f` (pose) and
/// `g` (controls) and control variances `q`: only the pose block and the pose's cross block
/// change, P_pp = F P_pp F^T + G Q G^T and P_pm = F P_pm. Returns whether the pose variances are
/// still valid. (`at` is 0 with one robot; with several, each has its own three entries.)
pub fn predict(
    x: &mut [f64],
    p: &mut [f64],
    at: usize,
    pose: [f64; 3],
    f: &[[f64; 3]; 3],
    g: &[[f64; 2]; 3],
    q: [f64; 2],
) -> bool {
    let n = x.len();
    let rows = [at, at + 1, at + 2];
    let mut fp = [[0.0; 3]; 3];
    for (i, row) in fp.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| f[i][k] * p[rows[k] * n + rows[j]]).sum();
        }
    }
    let mut pp = [[0.0; 3]; 3];
    for (i, row) in pp.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v =
                (0..3).map(|k| fp[i][k] * f[j][k]).sum::<f64>() + (0..2).map(|k| g[i][k] * q[k] * g[j][k]).sum::<f64>();
        }
    }
    for (i, row) in pp.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            p[rows[i] * n + rows[j]] = 0.5 * (v + pp[j][i]);
        }
    }
    for k in (0..n).filter(|k| !rows.contains(k)) {
        let col = rows.map(|r| p[r * n + k]);
        for (&r, fr) in rows.iter().zip(f) {
            let v = fr[0] * col[0] + fr[1] * col[1] + fr[2] * col[2];
            p[r * n + k] = v;
            p[k * n + r] = v;
        }
    }
    x[at..at + 3].copy_from_slice(&pose);
    rows.iter().all(|&i| {
        let v = p[i * n + i];
        v.is_finite() && v >= 0.0
    })
}

/// The Kalman update with an observation whose H touches the entries `cols` (the observing
/// pose's three, then the landmark's two). P -= K S K^T is written as P_ij -= a_i^T S^-1 a_j with a_i the
/// i-th row of P H^T, a form that is bitwise symmetric in i and j, so P stays exactly symmetric
/// without a separate symmetrisation pass. `what` names the update in the error a pose variance
/// that would turn negative gives; that check comes first, so a failed update changes nothing.
pub fn update(
    x: &mut [f64],
    p: &mut [f64],
    cols: &[usize],
    h: &[[f64; 5]; 2],
    nu: [f64; 2],
    s_inv: Sym2<f64>,
    what: impl Fn() -> String,
) -> Result<()> {
    let n = x.len();
    // P H^T as two n-vectors; P is symmetric, so its columns are read as contiguous rows.
    let mut a = [vec![0.0; n], vec![0.0; n]];
    for (ak, hk) in a.iter_mut().zip(h) {
        for (&col, &w) in cols.iter().zip(hk) {
            for (v, &pv) in ak.iter_mut().zip(&p[col * n..(col + 1) * n]) {
                *v += w * pv;
            }
        }
    }
    let [a0, a1] = &a;
    let [sxx, sxy, syy] = s_inv;
    let reduction =
        |i: usize, j: usize| sxx * (a0[i] * a0[j]) + sxy * (a0[i] * a1[j] + a1[i] * a0[j]) + syy * (a1[i] * a1[j]);
    for (k, &i) in cols[..3].iter().enumerate() {
        let old = p[i * n + i];
        let new = old - reduction(i, i);
        if !(new.is_finite() && new >= -1e-9 * old) {
            return Err(invalid(format!(
                "{} would make pose variance {k} {new:e} (was {old:e}): the covariance has lost positive \
                 definiteness",
                what()
            )));
        }
    }
    let [nr, nb] = nu;
    for (i, xi) in x.iter_mut().enumerate() {
        *xi += (sxx * a0[i] + sxy * a1[i]) * nr + (sxy * a0[i] + syy * a1[i]) * nb;
    }
    x[cols[2]] = wrap(x[cols[2]]);
    let apply = |(i, row): (usize, &mut [f64])| {
        for (j, pij) in row.iter_mut().enumerate() {
            *pij -= reduction(i, j);
        }
    };
    if n > PARALLEL_DIM {
        p.par_chunks_mut(n).enumerate().for_each(apply);
    } else {
        p.chunks_mut(n).enumerate().for_each(apply);
    }
    Ok(())
}

/// Appends the landmark seen at `z` from the pose in the three entries from `at`, with
/// measurement std `r`, and returns its mean: the standard augmented covariance, correlated with
/// everything the pose is correlated with, through Gx.
pub fn augment(x: &mut Vec<f64>, p: &mut Vec<f64>, at: usize, z: [f64; 2], r: [f64; 2]) -> [f64; 2] {
    let (m, gz) = inverse_range_bearing([x[at], x[at + 1], x[at + 2]], z);
    // theta and the bearing enter m only through theta + bearing, so d m / d theta is the
    // bearing column of d m / d z.
    let gx = [[1.0, 0.0, gz[0][1]], [0.0, 1.0, gz[1][1]]];
    let n = x.len();
    let mut cross = [vec![0.0; n], vec![0.0; n]];
    for (cr, gr) in cross.iter_mut().zip(&gx) {
        for (c, &w) in gr.iter().enumerate() {
            for (v, &pv) in cr.iter_mut().zip(&p[(at + c) * n..(at + c + 1) * n]) {
                *v += w * pv;
            }
        }
    }
    let [sr, sb] = r;
    let rz = sandwich2(gz, [sr * sr, 0.0, sb * sb], [0.0; 3]);
    let gpg = |r: usize, s: usize| (0..3).map(|c| cross[r][at + c] * gx[s][c]).sum::<f64>();
    let ll = [gpg(0, 0) + rz[0], gpg(0, 1) + rz[1], gpg(1, 1) + rz[2]];
    let n2 = n + 2;
    let mut grown = vec![0.0; n2 * n2];
    for i in 0..n {
        grown[i * n2..i * n2 + n].copy_from_slice(&p[i * n..(i + 1) * n]);
        grown[i * n2 + n] = cross[0][i];
        grown[i * n2 + n + 1] = cross[1][i];
    }
    grown[n * n2..n * n2 + n].copy_from_slice(&cross[0]);
    grown[(n + 1) * n2..(n + 1) * n2 + n].copy_from_slice(&cross[1]);
    grown[n * n2 + n] = ll[0];
    grown[n * n2 + n + 1] = ll[1];
    grown[(n + 1) * n2 + n] = ll[1];
    grown[(n + 1) * n2 + n + 1] = ll[2];
    *p = grown;
    x.extend_from_slice(&m);
    m
}

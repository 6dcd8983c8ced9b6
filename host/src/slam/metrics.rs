//! Accuracy figures: RMS position error against GPS after a best-fit rigid alignment (the SLAM
//! frame is arbitrary), against ground truth, and pose NEES for consistency.

use bel_geometry::{Rigid2, align_rigid_2d};
use glam::DVec2;

use crate::runtime::{Result, invalid};

/// GPS outlier rule: a fix is kept when it lies within `GPS_MAX_SPEED * dt + GPS_SLACK_M` of the
/// last kept fix (the Victoria Park vehicle never exceeds 6.7 m/s; the receiver's failures are
/// jumps of tens of metres).
pub const GPS_MAX_SPEED: f64 = 8.0;
pub const GPS_SLACK_M: f64 = 3.0;

/// The fixes the outlier rule keeps, in time order.
pub fn gps_inliers(gps: &[(f64, DVec2)]) -> Vec<(f64, DVec2)> {
    let mut kept: Vec<(f64, DVec2)> = Vec::with_capacity(gps.len());
    for &(t, p) in gps {
        if !p.is_finite() {
            continue;
        }
        match kept.last() {
            Some(&(t0, p0)) if p.distance(p0) > GPS_MAX_SPEED * (t - t0).abs() + GPS_SLACK_M => {}
            _ => kept.push((t, p)),
        }
    }
    kept
}

/// Position on a time-sorted trajectory at time t, linearly interpolated; `None` outside it.
pub fn position_at(traj: &[(f64, [f64; 3])], t: f64) -> Option<DVec2> {
    let i = traj.partition_point(|(ti, _)| *ti < t);
    let at = |k: usize| DVec2::new(traj[k].1[0], traj[k].1[1]);
    if i < traj.len() && traj[i].0 == t {
        return Some(at(i));
    }
    if i == 0 || i >= traj.len() {
        return None;
    }
    let (t0, t1) = (traj[i - 1].0, traj[i].0);
    Some(at(i - 1).lerp(at(i), (t - t0) / (t1 - t0)))
}

/// How a trajectory fits the GPS.
#[derive(Clone, Debug)]
pub struct GpsFit {
    pub rms_m: f64,
    /// Fixes compared, and fixes dropped by the outlier rule.
    pub used: usize,
    pub rejected: usize,
    /// Map frame to GPS frame.
    pub transform: Rigid2,
}

pub fn fit_gps(traj: &[(f64, [f64; 3])], gps: &[(f64, DVec2)]) -> Result<GpsFit> {
    let kept = gps_inliers(gps);
    let (est, fix): (Vec<DVec2>, Vec<DVec2>) =
        kept.iter().filter_map(|&(t, g)| position_at(traj, t).map(|e| (e, g))).unzip();
    let a = align_rigid_2d(&est, &fix).map_err(|e| invalid(format!("GPS comparison: {e}")))?;
    Ok(GpsFit { rms_m: a.rms, used: est.len(), rejected: gps.len() - kept.len(), transform: a.transform })
}

/// The relative pivot below which [`pose_nees`] calls a covariance singular.
pub const SINGULAR_PIVOT: f64 = 1e-10;

/// RMS position error against ground-truth poses at the same times (same frame, no alignment).
pub fn rms_truth(traj: &[(f64, [f64; 3])], truth: &[(f64, [f64; 3])]) -> Option<f64> {
    rms(&squared_errors(traj, truth))
}

/// [`rms_truth`] over several robots' scans, `robots[k]` the robot of scan k of both the
/// trajectory and the truth (one entry per scan each): each robot's path is compared with its
/// own truth, and the squared errors of all of them pooled.
pub fn rms_truth_of_robots(traj: &[(f64, [f64; 3])], truth: &[(f64, [f64; 3])], robots: &[usize]) -> Option<f64> {
    let count = robots.iter().max().map_or(1, |r| r + 1);
    if count == 1 {
        return rms_truth(traj, truth);
    }
    let of = |r: usize, v: &[(f64, [f64; 3])]| -> Vec<(f64, [f64; 3])> {
        v.iter().zip(robots).filter(|(_, q)| **q == r).map(|(x, _)| *x).collect()
    };
    let errs: Vec<f64> = (0..count).flat_map(|r| squared_errors(&of(r, traj), &of(r, truth))).collect();
    rms(&errs)
}

fn squared_errors(traj: &[(f64, [f64; 3])], truth: &[(f64, [f64; 3])]) -> Vec<f64> {
    truth
        .iter()
        .filter_map(|&(t, p)| position_at(traj, t).map(|e| e.distance_squared(DVec2::new(p[0], p[1]))))
        .collect()
}

fn rms(squares: &[f64]) -> Option<f64> {
    (!squares.is_empty()).then(|| (squares.iter().sum::<f64>() / squares.len() as f64).sqrt())
}

/// Normalised estimation error squared e^T P^-1 e of a pose (3 dof; its mean is 3 for a
/// consistent filter). `None` when P is not positive definite, numerically included: a pivot
/// below [`SINGULAR_PIVOT`] of P's largest variance (right after a start known exactly, one
/// odometry step's noise has rank 2, and rounding decides whether the third pivot is 0 or
/// 1e-20, which turned one scan's NEES into 10^16).
pub fn pose_nees(est: [f64; 3], cov: [[f64; 3]; 3], truth: [f64; 3]) -> Option<f64> {
    let e = [est[0] - truth[0], est[1] - truth[1], bel_geometry::angle::wrap(est[2] - truth[2])];
    let largest = cov[0][0].max(cov[1][1]).max(cov[2][2]);
    // Cholesky of the 3x3 covariance, then |L^-1 e|^2.
    let mut l = [[0.0f64; 3]; 3];
    for j in 0..3 {
        let s = cov[j][j] - (0..j).map(|k| l[j][k] * l[j][k]).sum::<f64>();
        if s.is_nan() || s <= SINGULAR_PIVOT * largest {
            return None;
        }
        l[j][j] = s.sqrt();
        for i in j + 1..3 {
            l[i][j] = (cov[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>()) / l[j][j];
        }
    }
    let mut y = [0.0; 3];
    for i in 0..3 {
        y[i] = (e[i] - (0..i).map(|k| l[i][k] * y[k]).sum::<f64>()) / l[i][i];
    }
    Some(y.iter().map(|v| v * v).sum())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outlier_rule_drops_jumps_but_keeps_driving() {
        let mut gps: Vec<(f64, DVec2)> = (0..50).map(|i| (i as f64 * 0.2, DVec2::new(i as f64, 0.0))).collect();
        gps[20].1.y = 40.0;
        let kept = gps_inliers(&gps);
        assert_eq!(kept.len(), 49);
        assert!(kept.iter().all(|(_, p)| p.y == 0.0));
    }

    #[test]
    fn a_rotated_copy_of_the_gps_fits_with_zero_error() {
        let traj: Vec<(f64, [f64; 3])> =
            (0..100).map(|i| (i as f64, [i as f64, (i as f64 / 10.0).sin() * 5.0, 0.0])).collect();
        let r = Rigid2 { theta: 0.7, t: DVec2::new(3.0, -2.0) };
        let gps: Vec<(f64, DVec2)> = (0..50)
            .map(|i| (2.0 * i as f64 + 0.5, r.apply(position_at(&traj, 2.0 * i as f64 + 0.5).unwrap())))
            .collect();
        let fit = fit_gps(&traj, &gps[..49]).unwrap();
        assert!(fit.rms_m < 1e-9, "{}", fit.rms_m);
        assert!((fit.transform.theta - 0.7).abs() < 1e-9);
        assert_eq!(fit.used, 49);
    }

    #[test]
    fn nees_of_a_unit_error_under_unit_covariance_is_its_squared_length() {
        let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!((pose_nees([1.0, 2.0, 0.0], id, [0.0, 0.0, 0.0]).unwrap() - 5.0).abs() < 1e-12);
        let p = [[4.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.01]];
        assert!((pose_nees([2.0, 0.0, 0.1], p, [0.0; 3]).unwrap() - 2.0).abs() < 1e-9);
        assert!(pose_nees([0.0; 3], [[0.0; 3]; 3], [0.0; 3]).is_none());
        // Rank 2 up to rounding: the third pivot is 1e-20 of the variances, no information.
        // (P = A A^T, A = [[1, 0], [0, 1], [0.5, 0.2]].)
        let nearly = [[1.0, 0.0, 0.5], [0.0, 1.0, 0.2], [0.5, 0.2, 0.29 + 1e-20]];
        let nees = pose_nees([0.0, 0.0, 0.01], nearly, [0.0; 3]);
        assert!(nees.is_none(), "{nees:?}");
    }
}

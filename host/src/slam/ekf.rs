//! EKF-SLAM with maximum-likelihood data association: the baseline FastSLAM's accuracy is
//! compared against.
//!
//! One Gaussian over the pose and every landmark, in f64 and on the CPU: it is the textbook
//! reference, so it uses the same model functions as the particle filters (`slam_model`) and
//! nothing cleverer than sparse Jacobians. Odometry is O(n) and each observation update O(n^2) in
//! the state dimension n, which is what makes FastSLAM worth having on large maps.

use bel_kernels::slam_model::{
    Sym2, innovation, inverse_range_bearing, inverse2, motion_step, range_bearing, sandwich2, wrap,
};
use rayon::prelude::*;

use super::data::Observation;
use super::filter::{Existence, LandmarkEstimate, Setup, SlamFilter};
use crate::runtime::{Result, invalid};

/// Above this state dimension the O(n^2) covariance update is split over rows with rayon; below
/// it rows are too short for the fork-join to pay.
const PARALLEL_DIM: usize = 256;

/// Data association and map management of [`Ekf`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EkfConfig {
    /// Chi-square gate (2 dof) for accepting the maximum-likelihood association (default 9.21, 99%).
    pub gate_chi2: f64,
    /// An observation whose best Mahalanobis distance exceeds this starts a new landmark (default
    /// 25); between the gate and this it is ambiguous and discarded, so that a poorly matched
    /// re-observation neither corrupts the map nor duplicates a landmark.
    pub new_landmark_chi2: f64,
    /// Euclidean pre-gate radius (m) around the observation's projected point for candidate
    /// landmarks. It only bounds the work: the Mahalanobis tests decide, so it should be wide
    /// enough to cover the pose drift accumulated before a loop closes.
    pub candidate_radius: f64,
    pub existence: Existence,
}

impl Default for EkfConfig {
    fn default() -> Self {
        EkfConfig { gate_chi2: 9.21, new_landmark_chi2: 25.0, candidate_radius: 10.0, existence: Existence::default() }
    }
}

/// One observation tested against one landmark.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    landmark: usize,
    /// Innovation, bearing wrapped.
    nu: [f64; 2],
    /// The two rows of H restricted to the only state entries it touches: the pose, then the
    /// landmark's two (see [`Ekf::columns`]).
    h: [[f64; 5]; 2],
    s_inv: Sym2<f64>,
    d2: f64,
    /// Log-likelihood up to a constant, which ranks candidates.
    score: f64,
}

/// EKF-SLAM over the pose (x, y, theta) followed by two entries per landmark, with a dense
/// row-major covariance.
#[derive(Clone, Debug)]
pub struct Ekf {
    setup: Setup,
    cfg: EkfConfig,
    x: Vec<f64>,
    /// n x n, row-major, kept exactly symmetric (see [`Ekf::update`]).
    p: Vec<f64>,
    /// Existence count per landmark.
    counts: Vec<i32>,
    trajectory: Vec<(f64, [f64; 3])>,
}

impl Ekf {
    /// Starts at `setup.start_pose`, which defines the map frame, hence with zero covariance.
    pub fn new(setup: Setup, cfg: EkfConfig) -> Ekf {
        Ekf { setup, cfg, x: setup.start_pose.to_vec(), p: vec![0.0; 9], counts: Vec::new(), trajectory: Vec::new() }
    }

    pub fn landmark_count(&self) -> usize {
        self.counts.len()
    }

    fn dim(&self) -> usize {
        self.x.len()
    }

    fn pose3(&self) -> [f64; 3] {
        [self.x[0], self.x[1], self.x[2]]
    }

    fn landmark(&self, j: usize) -> [f64; 2] {
        [self.x[3 + 2 * j], self.x[4 + 2 * j]]
    }

    /// The state entries an observation of landmark `j` depends on.
    fn columns(j: usize) -> [usize; 5] {
        [0, 1, 2, 3 + 2 * j, 4 + 2 * j]
    }

    fn pose_variances_ok(&self) -> bool {
        let n = self.dim();
        (0..3).all(|i| {
            let v = self.p[i * n + i];
            v.is_finite() && v >= 0.0
        })
    }

    /// The association test of `z` with landmark `j`; `None` when the landmark sits on the sensor
    /// or S is not positive definite, so such a landmark is never chosen.
    fn candidate(&self, pose: [f64; 3], j: usize, z: [f64; 2]) -> Option<Candidate> {
        let (zh, hx, hm) = range_bearing(pose, self.landmark(j))?;
        let nu = innovation(z, zh);
        let h =
            [[hx[0][0], hx[0][1], hx[0][2], hm[0][0], hm[0][1]], [hx[1][0], hx[1][1], hx[1][2], hm[1][0], hm[1][1]]];
        // S = H P H^T + R needs only the 5 x 5 block of P on these columns.
        let n = self.dim();
        let cols = Self::columns(j);
        let mut hp = [[0.0; 5]; 2];
        for (hpk, hk) in hp.iter_mut().zip(&h) {
            for (b, &cb) in cols.iter().enumerate() {
                hpk[b] = cols.iter().zip(hk).map(|(&ca, &w)| w * self.p[ca * n + cb]).sum();
            }
        }
        let dot = |a: &[f64; 5], b: &[f64; 5]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let [sr, sb] = self.setup.measurement_noise;
        let s = [dot(&hp[0], &h[0]) + sr * sr, dot(&hp[0], &h[1]), dot(&hp[1], &h[1]) + sb * sb];
        let (s_inv, log_det) = inverse2(s)?;
        let d2 = nu[0] * (s_inv[0] * nu[0] + s_inv[1] * nu[1]) + nu[1] * (s_inv[1] * nu[0] + s_inv[2] * nu[1]);
        if !(d2.is_finite() && log_det.is_finite()) {
            return None;
        }
        Some(Candidate { landmark: j, nu, h, s_inv, d2, score: -0.5 * (d2 + log_det) })
    }

    /// The Kalman update for an accepted association. P -= K S K^T is written as
    /// P_ij -= a_i^T S^-1 a_j with a_i the i-th row of P H^T, a form that is bitwise symmetric in
    /// i and j, so P stays exactly symmetric without a separate symmetrisation pass.
    fn update(&mut self, c: &Candidate) -> Result<()> {
        let n = self.dim();
        // P H^T as two n-vectors; P is symmetric, so its columns are read as contiguous rows.
        let mut a = [vec![0.0; n], vec![0.0; n]];
        for (ak, hk) in a.iter_mut().zip(&c.h) {
            for (&col, &w) in Self::columns(c.landmark).iter().zip(hk) {
                for (v, &pv) in ak.iter_mut().zip(&self.p[col * n..(col + 1) * n]) {
                    *v += w * pv;
                }
            }
        }
        let [a0, a1] = &a;
        let [sxx, sxy, syy] = c.s_inv;
        let reduction =
            |i: usize, j: usize| sxx * (a0[i] * a0[j]) + sxy * (a0[i] * a1[j] + a1[i] * a0[j]) + syy * (a1[i] * a1[j]);
        // Checked before anything changes, so a failed update leaves the filter as it was.
        for i in 0..3 {
            let old = self.p[i * n + i];
            let new = old - reduction(i, i);
            if !(new.is_finite() && new >= -1e-9 * old) {
                return Err(invalid(format!(
                    "EKF update with landmark {} would make pose variance {i} {new:e} (was {old:e}): the \
                     covariance has lost positive definiteness",
                    c.landmark
                )));
            }
        }
        let [nr, nb] = c.nu;
        for (i, xi) in self.x.iter_mut().enumerate() {
            *xi += (sxx * a0[i] + sxy * a1[i]) * nr + (sxy * a0[i] + syy * a1[i]) * nb;
        }
        self.x[2] = wrap(self.x[2]);
        let apply = |(i, row): (usize, &mut [f64])| {
            for (j, pij) in row.iter_mut().enumerate() {
                *pij -= reduction(i, j);
            }
        };
        if n > PARALLEL_DIM {
            self.p.par_chunks_mut(n).enumerate().for_each(apply);
        } else {
            self.p.chunks_mut(n).enumerate().for_each(apply);
        }
        Ok(())
    }

    /// Adds the landmark seen at `z` with the standard augmented covariance: it is correlated
    /// with everything the pose is correlated with, through Gx.
    fn augment(&mut self, z: [f64; 2]) {
        let (m, gz) = inverse_range_bearing(self.pose3(), z);
        // theta and the bearing enter m only through theta + bearing, so d m / d theta is the
        // bearing column of d m / d z.
        let gx = [[1.0, 0.0, gz[0][1]], [0.0, 1.0, gz[1][1]]];
        let n = self.dim();
        let mut cross = [vec![0.0; n], vec![0.0; n]];
        for (cr, gr) in cross.iter_mut().zip(&gx) {
            for (c, &w) in gr.iter().enumerate() {
                for (v, &pv) in cr.iter_mut().zip(&self.p[c * n..(c + 1) * n]) {
                    *v += w * pv;
                }
            }
        }
        let [sr, sb] = self.setup.measurement_noise;
        let rz = sandwich2(gz, [sr * sr, 0.0, sb * sb], [0.0; 3]);
        let gpg = |r: usize, s: usize| (0..3).map(|c| cross[r][c] * gx[s][c]).sum::<f64>();
        let ll = [gpg(0, 0) + rz[0], gpg(0, 1) + rz[1], gpg(1, 1) + rz[2]];
        let n2 = n + 2;
        let mut p = vec![0.0; n2 * n2];
        for i in 0..n {
            p[i * n2..i * n2 + n].copy_from_slice(&self.p[i * n..(i + 1) * n]);
            p[i * n2 + n] = cross[0][i];
            p[i * n2 + n + 1] = cross[1][i];
        }
        p[n * n2..n * n2 + n].copy_from_slice(&cross[0]);
        p[(n + 1) * n2..(n + 1) * n2 + n].copy_from_slice(&cross[1]);
        p[n * n2 + n] = ll[0];
        p[n * n2 + n + 1] = ll[1];
        p[(n + 1) * n2 + n] = ll[1];
        p[(n + 1) * n2 + n + 1] = ll[2];
        self.p = p;
        self.x.extend_from_slice(&m);
        self.counts.push(self.cfg.existence.initial);
    }

    /// Drops the landmarks whose existence count fell below zero: marginalising a Gaussian is
    /// deleting its rows and columns.
    fn remove_lost(&mut self) {
        let n = self.dim();
        let keep: Vec<usize> = (0..3)
            .chain(self.counts.iter().enumerate().filter(|(_, c)| **c >= 0).flat_map(|(j, _)| [3 + 2 * j, 4 + 2 * j]))
            .collect();
        self.x = keep.iter().map(|&i| self.x[i]).collect();
        self.p = keep.iter().flat_map(|&i| keep.iter().map(move |&j| i * n + j)).map(|k| self.p[k]).collect();
        self.counts.retain(|c| *c >= 0);
    }
}

impl SlamFilter for Ekf {
    /// Only the pose moves, so only the pose block and the pose-landmark cross block change:
    /// P_pp = F P_pp F^T + G Q G^T, P_pm = F P_pm.
    fn odometry(&mut self, u: [f64; 2], dt: f64) -> Result<()> {
        if !(u.iter().all(|v| v.is_finite()) && dt.is_finite() && dt >= 0.0) {
            return Err(invalid(format!("EKF odometry: control {u:?} over dt {dt} is not finite")));
        }
        let (pose, f, g) = motion_step(&self.setup.motion, self.pose3(), u, dt);
        if !pose.iter().all(|v| v.is_finite()) {
            return Err(invalid(format!("EKF odometry: control {u:?} over dt {dt} gives pose {pose:?}")));
        }
        let n = self.dim();
        let q = self.setup.control_noise.map(|s| s * s);
        let mut fp = [[0.0; 3]; 3];
        for (i, row) in fp.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| f[i][k] * self.p[k * n + j]).sum();
            }
        }
        let mut pp = [[0.0; 3]; 3];
        for (i, row) in pp.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| fp[i][k] * f[j][k]).sum::<f64>()
                    + (0..2).map(|k| g[i][k] * q[k] * g[j][k]).sum::<f64>();
            }
        }
        for (i, row) in pp.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                self.p[i * n + j] = 0.5 * (v + pp[j][i]);
            }
        }
        for k in 3..n {
            let col = [self.p[k], self.p[n + k], self.p[2 * n + k]];
            for (r, fr) in f.iter().enumerate() {
                let v = fr[0] * col[0] + fr[1] * col[1] + fr[2] * col[2];
                self.p[r * n + k] = v;
                self.p[k * n + r] = v;
            }
        }
        self.x[..3].copy_from_slice(&pose);
        if !self.pose_variances_ok() {
            return Err(invalid(format!("EKF odometry: control {u:?} over dt {dt} made the pose covariance invalid")));
        }
        Ok(())
    }

    /// Sequential updates, one observation at a time against the map as updated so far, then
    /// existence counting against the pose after all of them.
    fn scan(&mut self, t: f64, obs: &[Observation]) -> Result<()> {
        if let Some(o) = obs.iter().find(|o| !(o.range.is_finite() && o.bearing.is_finite() && o.range >= 0.0)) {
            return Err(invalid(format!(
                "EKF scan at t = {t}: a detection at range {} and bearing {} is not a reading",
                o.range, o.bearing
            )));
        }
        let mut seen = vec![false; self.landmark_count()];
        for o in obs {
            let z = [o.range, o.bearing];
            let pose = self.pose3();
            let (at, _) = inverse_range_bearing(pose, z);
            let r2 = self.cfg.candidate_radius * self.cfg.candidate_radius;
            let mut best: Option<Candidate> = None;
            // The smallest d^2 of any candidate, not the chosen one's: an observation is new only
            // if no landmark explains it.
            let mut min_d2 = f64::INFINITY;
            for j in 0..self.landmark_count() {
                let m = self.landmark(j);
                if (m[0] - at[0]).powi(2) + (m[1] - at[1]).powi(2) > r2 {
                    continue;
                }
                if let Some(c) = self.candidate(pose, j, z) {
                    min_d2 = min_d2.min(c.d2);
                    if best.is_none_or(|b| c.score > b.score) {
                        best = Some(c);
                    }
                }
            }
            match best {
                Some(c) if c.d2 < self.cfg.gate_chi2 => {
                    self.update(&c)?;
                    seen[c.landmark] = true;
                    self.counts[c.landmark] = self.cfg.existence.hit(self.counts[c.landmark]);
                }
                _ if min_d2 > self.cfg.new_landmark_chi2 => {
                    self.augment(z);
                    seen.push(true);
                }
                _ => {}
            }
        }
        let pose = self.pose3();
        for (j, seen) in seen.iter().enumerate() {
            if *seen {
                continue;
            }
            if let Some((z, _, _)) = range_bearing(pose, self.landmark(j)) {
                self.counts[j] = self.cfg.existence.unseen(&self.setup, z[0], z[1], self.counts[j]);
            }
        }
        if self.counts.iter().any(|c| *c < 0) {
            self.remove_lost();
        }
        self.trajectory.push((t, pose));
        Ok(())
    }

    fn pose(&self) -> ([f64; 3], [[f64; 3]; 3]) {
        let n = self.dim();
        let mut cov = [[0.0; 3]; 3];
        for (i, row) in cov.iter_mut().enumerate() {
            row.copy_from_slice(&self.p[i * n..i * n + 3]);
        }
        (self.pose3(), cov)
    }

    fn trajectory(&self) -> Vec<(f64, [f64; 3])> {
        self.trajectory.clone()
    }

    fn landmarks(&self) -> Vec<LandmarkEstimate> {
        let n = self.dim();
        (0..self.landmark_count())
            .map(|j| {
                let i = 3 + 2 * j;
                LandmarkEstimate {
                    xy: self.landmark(j),
                    cov: [self.p[i * n + i], self.p[i * n + i + 1], self.p[(i + 1) * n + i + 1]],
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::{FRAC_PI_2, PI, TAU};

    use bel_kernels::slam_model::Motion;

    use super::super::victoria;
    use super::*;

    const DT: f64 = 0.1;
    const SCAN_EVERY: usize = 5;
    const CIRCLE: f64 = 10.0;
    /// True controls (v, omega): counter-clockwise round the circle of radius CIRCLE.
    const U: [f64; 2] = [1.0, 0.1];
    /// Noise actually added to the reported odometry and to the observations.
    const ODO_NOISE: [f64; 2] = [0.02, 0.005];
    const OBS_NOISE: [f64; 2] = [0.02, 0.002];
    /// A lap is 628 steps; the rest re-observes the first landmarks, closing the loop.
    const STEPS: usize = 700;

    fn circle_setup() -> Setup {
        Setup {
            motion: Motion::Velocity,
            control_noise: [0.05, 0.01],
            measurement_noise: [0.05, 0.005],
            max_range: 12.0,
            field_of_view: PI,
            start_pose: [CIRCLE, 0.0, FRAC_PI_2],
        }
    }

    /// Ten landmarks alternating 3.5 m inside and outside the track, at least 7 m apart.
    fn circle_world() -> Vec<[f64; 2]> {
        (0..10)
            .map(|k| {
                let a = TAU * k as f64 / 10.0 + 0.3;
                let r = if k % 2 == 0 { CIRCLE - 3.5 } else { CIRCLE + 3.5 };
                [r * a.cos(), r * a.sin()]
            })
            .collect()
    }

    fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
    }

    /// Drives the circle with `extra` observations added at the given scan, calling `check`
    /// after every scan with the scan index and the true pose.
    fn drive(extra: Option<(usize, Observation)>, mut check: impl FnMut(usize, &Ekf, [f64; 3])) -> (Ekf, [f64; 3]) {
        let setup = circle_setup();
        let world = circle_world();
        let mut rng = bel_kernels::philox::Sequence::new(7);
        let mut ekf = Ekf::new(setup, EkfConfig::default());
        let mut truth = setup.start_pose;
        for step in 0..=STEPS {
            if step > 0 {
                let u = [U[0] + ODO_NOISE[0] * rng.normal(), U[1] + ODO_NOISE[1] * rng.normal()];
                ekf.odometry(u, DT).unwrap();
                truth = motion_step(&Motion::Velocity, truth, U, DT).0;
            }
            if step % SCAN_EVERY == 0 {
                let scan = step / SCAN_EVERY;
                let mut obs: Vec<Observation> = world
                    .iter()
                    .filter_map(|&m| range_bearing(truth, m))
                    .filter(|(z, _, _)| z[0] < setup.max_range && z[1].abs() < 0.5 * setup.field_of_view)
                    .map(|(z, _, _)| Observation {
                        range: z[0] + OBS_NOISE[0] * rng.normal(),
                        bearing: z[1] + OBS_NOISE[1] * rng.normal(),
                    })
                    .collect();
                if let Some((at, o)) = extra
                    && at == scan
                {
                    obs.push(o);
                }
                ekf.scan(step as f64 * DT, &obs).unwrap();
                check(scan, &ekf, truth);
            }
        }
        (ekf, truth)
    }

    #[test]
    fn a_lap_of_the_circle_maps_every_landmark_once() {
        let (ekf, truth) = drive(None, |_, _, _| {});
        let (pose, _) = ekf.pose();
        assert!(dist([pose[0], pose[1]], [truth[0], truth[1]]) < 0.5, "pose {pose:?}, truth {truth:?}");
        assert!(wrap(pose[2] - truth[2]).abs() < 0.05, "heading {} vs {}", pose[2], truth[2]);
        assert_eq!(ekf.landmark_count(), 10);
        let est = ekf.landmarks();
        for m in circle_world() {
            let near: Vec<f64> = est.iter().map(|e| dist(e.xy, m)).filter(|d| *d < 0.5).collect();
            assert_eq!(near.len(), 1, "landmark {m:?}: estimates within 0.5 m at {near:?}");
        }
        assert_eq!(ekf.trajectory().len(), STEPS / SCAN_EVERY + 1);
        assert!(est.iter().all(|e| e.cov[0] > 0.0 && e.cov[2] > 0.0 && e.cov[0] * e.cov[2] > e.cov[1] * e.cov[1]));
    }

    #[test]
    fn covariance_stays_symmetric_and_the_pose_block_positive_definite() {
        drive(None, |scan, ekf, _| {
            let n = ekf.dim();
            for i in 0..n {
                assert!(ekf.p[i * n + i] >= 0.0, "scan {scan}: P[{i}][{i}] = {}", ekf.p[i * n + i]);
                for j in 0..i {
                    let (a, b) = (ekf.p[i * n + j], ekf.p[j * n + i]);
                    assert!(a.is_finite() && (a - b).abs() <= 1e-9, "scan {scan}: P[{i}][{j}] {a} vs {b}");
                }
            }
            // Cholesky of the pose block with a tiny jitter.
            let (_, cov) = ekf.pose();
            let c = cov.as_flattened();
            let mut l = [0.0; 9];
            for i in 0..3 {
                for j in 0..=i {
                    let jitter = if i == j { 1e-12 } else { 0.0 };
                    let s = c[i * 3 + j] + jitter - (0..j).map(|k| l[i * 3 + k] * l[j * 3 + k]).sum::<f64>();
                    if i == j {
                        assert!(s > 0.0, "scan {scan}: pose block {cov:?} not positive definite");
                        l[i * 3 + i] = s.sqrt();
                    } else {
                        l[i * 3 + j] = s / l[j * 3 + j];
                    }
                }
            }
        });
    }

    #[test]
    fn clutter_seen_once_is_removed_while_in_view() {
        const AT: usize = 40;
        let clutter = Observation { range: 6.0, bearing: 0.3 };
        let mut point = [0.0; 2];
        let (ekf, _) = drive(Some((AT, clutter)), |scan, ekf, truth| {
            if scan < AT {
                return;
            }
            if scan == AT {
                point = inverse_range_bearing(truth, [clutter.range, clutter.bearing]).0;
                assert!(circle_world().iter().all(|m| dist(*m, point) > 3.0), "clutter {point:?} lies near a landmark");
            }
            let near = ekf.landmarks().iter().filter(|e| dist(e.xy, point) < 0.3).count();
            // Initial count 1, then one miss per scan in view: gone after the second.
            let expected = usize::from(scan < AT + 2);
            assert_eq!(near, expected, "scan {scan}: landmarks at the clutter");
            if scan <= AT + 2 {
                let (pose, _) = ekf.pose();
                let z = range_bearing(pose, point).unwrap().0;
                assert!(ekf.cfg.existence.in_view(&ekf.setup, z[0], z[1]), "scan {scan}: clutter left the view");
            }
        });
        assert_eq!(ekf.landmark_count(), 10);
    }

    fn still_setup() -> Setup {
        Setup {
            motion: Motion::Velocity,
            control_noise: [0.1, 0.02],
            measurement_noise: [0.1, 0.01],
            max_range: 30.0,
            field_of_view: PI,
            start_pose: [0.0; 3],
        }
    }

    #[test]
    fn only_unexplained_observations_start_landmarks() {
        let mut ekf = Ekf::new(still_setup(), EkfConfig::default());
        let a = Observation { range: 5.0, bearing: 0.2 };
        let b = Observation { range: 8.0, bearing: -0.5 };
        ekf.scan(0.0, &[a]).unwrap();
        assert_eq!(ekf.landmark_count(), 1);
        // b is 5.3 m from a: inside the candidate radius, but far in Mahalanobis terms.
        ekf.scan(0.1, &[Observation { range: 5.05, bearing: 0.201 }, b]).unwrap();
        assert_eq!(ekf.landmark_count(), 2);
        ekf.scan(0.2, &[b, a]).unwrap();
        assert_eq!(ekf.landmark_count(), 2);
        assert_eq!(ekf.counts, vec![3, 2]);

        // Between the gate and the new-landmark threshold: neither an update nor a landmark.
        let pose = ekf.pose3();
        let mut ambiguous = a;
        while ekf.candidate(pose, 0, [ambiguous.range, ambiguous.bearing]).unwrap().d2 < 15.0 {
            ambiguous.range += 0.002;
        }
        assert!(ekf.candidate(pose, 0, [ambiguous.range, ambiguous.bearing]).unwrap().d2 < 20.0);
        let x = ekf.x.clone();
        ekf.scan(0.3, &[ambiguous]).unwrap();
        assert_eq!((ekf.landmark_count(), &ekf.x), (2, &x));
        assert_eq!(ekf.counts, vec![2, 1], "both were in view and unmatched");
    }

    #[test]
    fn invalid_input_is_an_error_not_a_nan() {
        let mut ekf = Ekf::new(still_setup(), EkfConfig::default());
        ekf.scan(0.0, &[Observation { range: 5.0, bearing: 0.2 }]).unwrap();
        assert!(ekf.odometry([f64::NAN, 0.0], 0.1).is_err());
        assert!(ekf.odometry([1.0, 0.0], f64::INFINITY).is_err());
        assert!(ekf.scan(0.1, &[Observation { range: f64::NAN, bearing: 0.0 }]).is_err());
        assert!(ekf.x.iter().chain(&ekf.p).all(|v| v.is_finite()));
        assert_eq!(ekf.landmark_count(), 1);
    }

    /// Dense n x n product.
    fn matmul(a: &[f64], b: &[f64], n: usize) -> Vec<f64> {
        let mut c = vec![0.0; n * n];
        for i in 0..n {
            for k in 0..n {
                let aik = a[i * n + k];
                if aik != 0.0 {
                    for j in 0..n {
                        c[i * n + j] += aik * b[k * n + j];
                    }
                }
            }
        }
        c
    }

    fn transpose(a: &[f64], n: usize) -> Vec<f64> {
        (0..n * n).map(|k| a[(k % n) * n + k / n]).collect()
    }

    fn assert_close(got: &[f64], want: &[f64], what: &str) {
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!((g - w).abs() <= 1e-9 * (1.0 + w.abs()), "{what}[{i}]: {g} vs {w}");
        }
    }

    /// The sparse O(n) prediction and O(n^2) update against the dense textbook equations, on the
    /// Victoria Park vehicle and a map large enough (n > PARALLEL_DIM) for the rayon path.
    #[test]
    fn sparse_steps_match_the_dense_equations() {
        let setup = Setup {
            motion: Motion::Ackermann(victoria::VEHICLE),
            control_noise: victoria::CONTROL_NOISE,
            measurement_noise: victoria::MEASUREMENT_NOISE,
            max_range: victoria::MAX_RANGE,
            field_of_view: PI,
            start_pose: [1.0, -2.0, 0.4],
        };
        let mut ekf = Ekf::new(setup, EkfConfig::default());
        // Spaced so that every point is well outside the others' new-landmark threshold.
        let grid: Vec<Observation> = (0..12)
            .flat_map(|i| {
                (0..11).map(move |k| Observation { range: 5.0 + 6.0 * i as f64, bearing: -1.5 + 0.3 * k as f64 })
            })
            .collect();
        // Seen twice, so confirmed: the ones the drive below takes out of view stay mapped.
        ekf.scan(0.0, &grid).unwrap();
        ekf.scan(0.0, &grid).unwrap();
        assert_eq!(ekf.landmark_count(), 132);
        let n = ekf.dim();
        assert!(n > PARALLEL_DIM);
        for _ in 0..40 {
            ekf.odometry([3.0, 0.05], 0.025).unwrap();
        }
        // Re-observe some landmarks as predicted, correlating the whole state.
        let pose = ekf.pose3();
        let again: Vec<Observation> = [3, 40, 77, 101]
            .iter()
            .map(|&j| {
                let z = range_bearing(pose, ekf.landmark(j)).unwrap().0;
                Observation { range: z[0] + 0.1, bearing: z[1] - 0.01 }
            })
            .collect();
        ekf.scan(1.0, &again).unwrap();
        assert_eq!(ekf.landmark_count(), 132);
        assert_eq!(ekf.counts.iter().filter(|c| **c == 3).count(), 4, "each re-observation is an association");

        // Prediction: P = F P F^T + G Q G^T with F = diag(F_pose, I), G = [G_pose; 0].
        let (x0, p0) = (ekf.x.clone(), ekf.p.clone());
        let u = [2.5, -0.1];
        let (pose, f, g) = motion_step(&setup.motion, ekf.pose3(), u, 0.025);
        ekf.odometry(u, 0.025).unwrap();
        let mut ff = vec![0.0; n * n];
        for i in 0..n {
            ff[i * n + i] = 1.0;
        }
        for (i, fi) in f.iter().enumerate() {
            ff[i * n..i * n + 3].copy_from_slice(fi);
        }
        let mut want = matmul(&matmul(&ff, &p0, n), &transpose(&ff, n), n);
        let q = setup.control_noise.map(|s| s * s);
        for (i, gi) in g.iter().enumerate() {
            for (j, gj) in g.iter().enumerate() {
                want[i * n + j] += gi[0] * q[0] * gj[0] + gi[1] * q[1] * gj[1];
            }
        }
        assert_close(&ekf.p, &want, "predicted P");
        assert_eq!(&ekf.x[..3], &pose);
        assert_eq!(&ekf.x[3..], &x0[3..]);

        // Update: K = P H^T S^-1, x += K nu, P -= K S K^T with the full 2 x n H.
        let (x0, p0) = (ekf.x.clone(), ekf.p.clone());
        let j = 57;
        let pose = ekf.pose3();
        let (zh, _, _) = range_bearing(pose, ekf.landmark(j)).unwrap();
        let c = ekf.candidate(pose, j, [zh[0] + 0.3, zh[1] + 0.02]).unwrap();
        ekf.update(&c).unwrap();
        let mut h = vec![[0.0; 2]; n];
        for (b, &col) in Ekf::columns(j).iter().enumerate() {
            h[col] = [c.h[0][b], c.h[1][b]];
        }
        let pht: Vec<[f64; 2]> =
            (0..n).map(|i| [0, 1].map(|k| (0..n).map(|l| p0[i * n + l] * h[l][k]).sum::<f64>())).collect();
        let r = setup.measurement_noise.map(|s| s * s);
        let s: Vec<[f64; 2]> = (0..2)
            .map(|a| [0, 1].map(|b| (0..n).map(|l| h[l][a] * pht[l][b]).sum::<f64>() + if a == b { r[a] } else { 0.0 }))
            .collect();
        let det = s[0][0] * s[1][1] - s[0][1] * s[1][0];
        let s_inv = [[s[1][1] / det, -s[0][1] / det], [-s[1][0] / det, s[0][0] / det]];
        assert_close(&[c.s_inv[0], c.s_inv[1], c.s_inv[2]], &[s_inv[0][0], s_inv[0][1], s_inv[1][1]], "S^-1");
        let k: Vec<[f64; 2]> = pht.iter().map(|a| [0, 1].map(|m| a[0] * s_inv[0][m] + a[1] * s_inv[1][m])).collect();
        let mut want_x: Vec<f64> = (0..n).map(|i| x0[i] + k[i][0] * c.nu[0] + k[i][1] * c.nu[1]).collect();
        want_x[2] = wrap(want_x[2]);
        assert_close(&ekf.x, &want_x, "updated x");
        let want_p: Vec<f64> = (0..n * n)
            .map(|ij| {
                let (i, j) = (ij / n, ij % n);
                let ks = [0, 1].map(|b| k[i][0] * s[0][b] + k[i][1] * s[1][b]);
                p0[ij] - ks[0] * k[j][0] - ks[1] * k[j][1]
            })
            .collect();
        assert_close(&ekf.p, &want_p, "updated P");
    }

    /// Removal keeps the other landmarks' joint Gaussian exactly (marginalisation).
    #[test]
    fn removal_marginalises() {
        let mut ekf = Ekf::new(still_setup(), EkfConfig::default());
        ekf.scan(0.0, &[5.0, 8.0, 11.0].map(|r| Observation { range: r, bearing: r / 20.0 - 0.4 })).unwrap();
        for _ in 0..5 {
            ekf.odometry([1.0, 0.1], 0.1).unwrap();
        }
        let (x, p) = (ekf.x.clone(), ekf.p.clone());
        ekf.counts[1] = -1;
        ekf.remove_lost();
        let keep = [0, 1, 2, 3, 4, 7, 8];
        assert_eq!(ekf.x, keep.map(|i| x[i]).to_vec());
        assert_eq!(ekf.p, keep.iter().flat_map(|&i| keep.map(|j| p[i * 9 + j])).collect::<Vec<_>>());
        assert_eq!(ekf.counts, vec![1, 1]);
    }
}

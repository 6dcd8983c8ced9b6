//! Gaussian SLAM: the data association and map management that EKF-SLAM and the thin junction
//! tree filter share, over a [`GaussianMap`] that holds the belief.
//!
//! Both filters hold one Gaussian over the pose and the landmarks; they differ only in how it is
//! stored: one dense covariance ([`super::ekf::Dense`], O(n^2) per update) or a junction tree of
//! cluster marginals kept thin ([`super::tjtf::ThinTree`], bounded cost per update). Keeping the
//! decisions (gates, new landmarks, existence counting) in one place is what lets a test show
//! that the tree with an unbounded width is the EKF, decision for decision.

use bel_kernels::slam_model::{Sym2, innovation, inverse_range_bearing, inverse2, motion_step, range_bearing};

use super::data::Observation;
use super::filter::{Existence, LandmarkEstimate, Setup, SlamFilter};
use crate::runtime::{Result, invalid};

/// The belief of a Gaussian SLAM filter: the poses (x, y, theta) of one or more robots and
/// landmarks indexed 0..n in the order they were added (removals keep the order of the rest).
/// "The pose" below is the selected robot's ([`GaussianMap::select`]; robot 0 at first).
pub trait GaussianMap {
    /// Adds a robot at `start`, known exactly and uncorrelated with the rest; returns its index.
    fn add_robot(&mut self, start: [f64; 3]) -> Result<usize>;
    /// Makes `robot` (an index [`GaussianMap::add_robot`] returned, or 0) the selected robot.
    fn select(&mut self, robot: usize);
    /// The current pose mean.
    fn pose(&mut self) -> [f64; 3];
    fn landmark_count(&self) -> usize;
    /// Landmark `j`'s mean as last computed: exact for a dense covariance, possibly behind the
    /// latest updates for a junction tree whose messages have not reached it. It only decides
    /// which landmarks are worth an exact look (see [`HINT_MARGIN`]).
    fn landmark_hint(&self, j: usize) -> [f64; 2];
    /// The current mean of landmark `j` and the 5x5 covariance of (pose, landmark j).
    fn block(&mut self, j: usize) -> ([f64; 2], [[f64; 5]; 5]);
    /// The current mean of landmark `j`, as [`GaussianMap::block`] gives it, without the
    /// covariance.
    fn landmark(&mut self, j: usize) -> [f64; 2];
    /// Moves the pose to `pose` with motion Jacobians `f` (pose) and `g` (controls) and control
    /// variances `q`. Returns false when the pose covariance is no longer valid.
    fn predict(&mut self, pose: [f64; 3], f: &[[f64; 3]; 3], g: &[[f64; 2]; 3], q: [f64; 2]) -> bool;
    /// The Kalman update with the observation of landmark `j`: H restricted to (pose, landmark
    /// j), the innovation and S^-1.
    fn update(&mut self, j: usize, h: &[[f64; 5]; 2], nu: [f64; 2], s_inv: Sym2<f64>) -> Result<()>;
    /// Adds the landmark seen at `z` from the current pose, with measurement std `r`.
    fn augment(&mut self, z: [f64; 2], r: [f64; 2]);
    /// Keeps the landmarks with `keep[j]` (marginalises the others out).
    fn retain(&mut self, keep: &[bool]);
    /// Called after every scan's updates (the junction tree thins itself here).
    fn end_scan(&mut self) -> Result<()>;
    /// The pose's mean and covariance, exact after [`GaussianMap::end_scan`].
    fn pose_marginal(&self) -> ([f64; 3], [[f64; 3]; 3]);
    fn landmarks(&self) -> Vec<LandmarkEstimate>;
    /// See [`SlamFilter::diagnostics`].
    fn diagnostics(&self) -> Vec<(&'static str, f64)> {
        Vec::new()
    }
}

/// Landmarks whose hinted mean lies this much (m) beyond a test's radius are skipped without
/// an exact look. Generous against the corrections a loop closure makes between two visits of
/// a landmark; for the dense covariance hints are exact, so it changes nothing there.
pub const HINT_MARGIN: f64 = 5.0;

/// Data association and map management of Gaussian SLAM.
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
pub(super) struct Candidate {
    pub landmark: usize,
    /// Innovation, bearing wrapped.
    pub nu: [f64; 2],
    /// The two rows of H restricted to the pose, then the landmark's two entries.
    pub h: [[f64; 5]; 2],
    pub s_inv: Sym2<f64>,
    pub d2: f64,
    /// Log-likelihood up to a constant, which ranks candidates.
    pub score: f64,
}

/// A Gaussian SLAM filter over the map representation `M`.
#[derive(Clone, Debug)]
pub struct GaussianSlam<M> {
    pub(super) setup: Setup,
    pub(super) cfg: EkfConfig,
    pub(super) map: M,
    /// Existence count per landmark.
    pub(super) counts: Vec<i32>,
    /// The robot that mapped each landmark.
    founders: Vec<usize>,
    trajectory: Vec<(f64, [f64; 3])>,
    robots: usize,
    active: usize,
}

impl<M: GaussianMap> GaussianSlam<M> {
    pub(super) fn with_map(setup: Setup, cfg: EkfConfig, map: M) -> Self {
        GaussianSlam {
            setup,
            cfg,
            map,
            counts: Vec::new(),
            founders: Vec::new(),
            trajectory: Vec::new(),
            robots: 1,
            active: 0,
        }
    }

    pub fn landmark_count(&self) -> usize {
        self.counts.len()
    }

    /// The association test of `z` with landmark `j` from `pose`; `None` when the landmark sits
    /// on the sensor or S is not positive definite, so such a landmark is never chosen.
    pub(super) fn candidate(&mut self, pose: [f64; 3], j: usize, z: [f64; 2]) -> Option<Candidate> {
        let (m, p) = self.map.block(j);
        let (zh, hx, hm) = range_bearing(pose, m)?;
        let nu = innovation(z, zh);
        let h =
            [[hx[0][0], hx[0][1], hx[0][2], hm[0][0], hm[0][1]], [hx[1][0], hx[1][1], hx[1][2], hm[1][0], hm[1][1]]];
        // S = H P H^T + R needs only the 5 x 5 block of P on (pose, landmark j).
        let mut hp = [[0.0; 5]; 2];
        for (hpk, hk) in hp.iter_mut().zip(&h) {
            for (b, v) in hpk.iter_mut().enumerate() {
                *v = (0..5).zip(hk).map(|(a, &w)| w * p[a][b]).sum();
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
}

fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

impl<M: GaussianMap> SlamFilter for GaussianSlam<M> {
    /// Robots share the landmarks; each pose gets its own entries (the EKF) or variable (the
    /// thin tree), and correlations between robots arise only through the landmarks both see.
    fn add_robot(&mut self, start: [f64; 3]) -> Result<usize> {
        if !start.iter().all(|v| v.is_finite()) {
            return Err(invalid(format!("a robot's start pose {start:?} is not finite")));
        }
        let r = self.map.add_robot(start)?;
        self.robots += 1;
        Ok(r)
    }

    fn select_robot(&mut self, robot: usize) -> Result<()> {
        if robot >= self.robots {
            return Err(invalid(format!("robot {robot}: the filter has {} robots", self.robots)));
        }
        self.map.select(robot);
        self.active = robot;
        Ok(())
    }

    /// Only the pose moves, so only the pose block and the pose-landmark cross block change:
    /// P_pp = F P_pp F^T + G Q G^T, P_pm = F P_pm.
    fn odometry(&mut self, u: [f64; 2], dt: f64) -> Result<()> {
        if !(u.iter().all(|v| v.is_finite()) && dt.is_finite() && dt >= 0.0) {
            return Err(invalid(format!("EKF odometry: control {u:?} over dt {dt} is not finite")));
        }
        let (pose, f, g) = motion_step(&self.setup.motion, self.map.pose(), u, dt);
        if !pose.iter().all(|v| v.is_finite()) {
            return Err(invalid(format!("EKF odometry: control {u:?} over dt {dt} gives pose {pose:?}")));
        }
        if !self.map.predict(pose, &f, &g, self.setup.control_noise.map(|s| s * s)) {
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
        let r2 = self.cfg.candidate_radius * self.cfg.candidate_radius;
        let hint2 = (self.cfg.candidate_radius + HINT_MARGIN).powi(2);
        for o in obs {
            let z = [o.range, o.bearing];
            let pose = self.map.pose();
            let (at, _) = inverse_range_bearing(pose, z);
            let mut best: Option<Candidate> = None;
            // The smallest d^2 of any candidate, not the chosen one's: an observation is new only
            // if no landmark explains it.
            let mut min_d2 = f64::INFINITY;
            for j in 0..self.landmark_count() {
                if dist2(self.map.landmark_hint(j), at) > hint2 {
                    continue;
                }
                let Some(c) = self.candidate(pose, j, z) else { continue };
                if dist2(self.map.landmark_hint(j), at) > r2 {
                    continue;
                }
                min_d2 = min_d2.min(c.d2);
                if best.is_none_or(|b| c.score > b.score) {
                    best = Some(c);
                }
            }
            match best {
                Some(c) if c.d2 < self.cfg.gate_chi2 => {
                    self.map.update(c.landmark, &c.h, c.nu, c.s_inv)?;
                    seen[c.landmark] = true;
                    self.counts[c.landmark] = self.cfg.existence.hit(self.counts[c.landmark]);
                }
                _ if min_d2 > self.cfg.new_landmark_chi2 => {
                    self.map.augment(z, self.setup.measurement_noise);
                    self.counts.push(self.cfg.existence.initial);
                    self.founders.push(self.active);
                    seen.push(true);
                }
                _ => {}
            }
        }
        let pose = self.map.pose();
        let view = self.cfg.existence.visible_range.min(self.setup.max_range) + HINT_MARGIN;
        for (j, seen) in seen.iter().enumerate() {
            if *seen {
                continue;
            }
            let hint = self.map.landmark_hint(j);
            // Far beyond the view, a landmark's exact place cannot bring it into view.
            let m = if dist2(hint, [pose[0], pose[1]]) > view * view { hint } else { self.map.landmark(j) };
            if let Some((z, _, _)) = range_bearing(pose, m) {
                // Out of view, a provisional landmark is dropped by the robot that mapped it
                // only: to another robot, far away, it is simply not in sight.
                if self.founders[j] == self.active || self.cfg.existence.in_view(&self.setup, z[0], z[1]) {
                    self.counts[j] = self.cfg.existence.unseen(&self.setup, z[0], z[1], self.counts[j]);
                }
            }
        }
        if self.counts.iter().any(|c| *c < 0) {
            let keep: Vec<bool> = self.counts.iter().map(|c| *c >= 0).collect();
            self.map.retain(&keep);
            let mut k = keep.iter();
            self.founders.retain(|_| *k.next().expect("one flag per landmark"));
            self.counts.retain(|c| *c >= 0);
        }
        self.map.end_scan()?;
        self.trajectory.push((t, pose));
        Ok(())
    }

    fn pose(&self) -> ([f64; 3], [[f64; 3]; 3]) {
        self.map.pose_marginal()
    }

    fn trajectory(&self) -> Vec<(f64, [f64; 3])> {
        self.trajectory.clone()
    }

    fn landmarks(&self) -> Vec<LandmarkEstimate> {
        self.map.landmarks()
    }

    fn diagnostics(&self) -> Vec<(&'static str, f64)> {
        self.map.diagnostics()
    }
}

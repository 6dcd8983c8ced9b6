//! EKF-SLAM with maximum-likelihood data association: the baseline FastSLAM's accuracy is
//! compared against.
//!
//! One Gaussian over the pose and every landmark, in f64 and on the CPU: it is the textbook
//! reference, so it uses the same model functions as the particle filters (`slam_model`) and
//! nothing cleverer than sparse Jacobians. Odometry is O(n) and each observation update O(n^2) in
//! the state dimension n, which is what makes FastSLAM and the thin junction tree filter worth
//! having on large maps. The decisions live in [`super::gaussian`]; this module is the dense
//! covariance they run on.

use bel_kernels::slam_model::Sym2;

use super::filter::{LandmarkEstimate, Setup};
pub use super::gaussian::EkfConfig;
use super::gaussian::{GaussianMap, GaussianSlam};
use super::joint;
use crate::runtime::Result;

/// EKF-SLAM: Gaussian SLAM on one dense covariance.
pub type Ekf = GaussianSlam<Dense>;

impl Ekf {
    /// Starts at `setup.start_pose`, which defines the map frame, hence with zero covariance.
    pub fn new(setup: Setup, cfg: EkfConfig) -> Ekf {
        GaussianSlam::with_map(setup, cfg, Dense::new(setup.start_pose))
    }

    /// The mean and the row-major covariance of (the robots' poses, landmarks in order).
    pub fn joint(&self) -> (Vec<f64>, Vec<f64>) {
        (self.map.x.clone(), self.map.p.clone())
    }
}

/// The poses (x, y, theta) of the robots, then two entries per landmark, with a dense
/// row-major covariance.
#[derive(Clone, Debug)]
pub struct Dense {
    pub(super) x: Vec<f64>,
    /// n x n, row-major, kept exactly symmetric (see [`Dense::update`]).
    pub(super) p: Vec<f64>,
    /// Robots, whose poses are the first `3 * robots` entries.
    robots: usize,
    /// The robot whose pose moves and observes.
    active: usize,
}

impl Dense {
    /// The pose `pose`, known exactly, and no landmarks.
    pub fn new(pose: [f64; 3]) -> Dense {
        Dense { x: pose.to_vec(), p: vec![0.0; 9], robots: 1, active: 0 }
    }

    pub(super) fn dim(&self) -> usize {
        self.x.len()
    }

    /// The first entry of the active robot's pose.
    fn at(&self) -> usize {
        3 * self.active
    }

    fn pose3(&self) -> [f64; 3] {
        let a = self.at();
        [self.x[a], self.x[a + 1], self.x[a + 2]]
    }

    fn landmark(&self, j: usize) -> [f64; 2] {
        let i = 3 * self.robots + 2 * j;
        [self.x[i], self.x[i + 1]]
    }

    /// The state entries an observation of landmark `j` by the active robot depends on.
    fn columns(&self, j: usize) -> [usize; 5] {
        let (a, i) = (self.at(), 3 * self.robots + 2 * j);
        [a, a + 1, a + 2, i, i + 1]
    }

    /// Keeps the state rows `rows` in that order (marginalising the others out, or reordering).
    fn keep_rows(&mut self, rows: &[usize]) {
        let n = self.dim();
        self.x = rows.iter().map(|&i| self.x[i]).collect();
        self.p = rows.iter().flat_map(|&i| rows.iter().map(move |&j| i * n + j)).map(|k| self.p[k]).collect();
    }
}

impl GaussianMap for Dense {
    fn pose(&mut self) -> [f64; 3] {
        self.pose3()
    }

    fn landmark_count(&self) -> usize {
        (self.dim() - 3 * self.robots) / 2
    }

    fn landmark_hint(&self, j: usize) -> [f64; 2] {
        self.landmark(j)
    }

    fn block(&mut self, j: usize) -> ([f64; 2], [[f64; 5]; 5]) {
        let n = self.dim();
        let cols = self.columns(j);
        let mut b = [[0.0; 5]; 5];
        for (row, &ca) in b.iter_mut().zip(&cols) {
            for (v, &cb) in row.iter_mut().zip(&cols) {
                *v = self.p[ca * n + cb];
            }
        }
        (self.landmark(j), b)
    }

    fn landmark(&mut self, j: usize) -> [f64; 2] {
        Dense::landmark(self, j)
    }

    /// The new robot's pose goes after the others' and before the landmarks, uncorrelated with
    /// everything (known exactly).
    fn add_robot(&mut self, start: [f64; 3]) -> Result<usize> {
        let (n, r) = (self.dim(), 3 * self.robots);
        let mut x = self.x[..r].to_vec();
        x.extend_from_slice(&start);
        x.extend_from_slice(&self.x[r..]);
        let n2 = n + 3;
        let to = |i: usize| if i < r { i } else { i + 3 };
        let mut p = vec![0.0; n2 * n2];
        for i in 0..n {
            for j in 0..n {
                p[to(i) * n2 + to(j)] = self.p[i * n + j];
            }
        }
        (self.x, self.p) = (x, p);
        self.robots += 1;
        Ok(self.robots - 1)
    }

    fn select(&mut self, robot: usize) {
        self.active = robot;
    }

    fn predict(&mut self, pose: [f64; 3], f: &[[f64; 3]; 3], g: &[[f64; 2]; 3], q: [f64; 2]) -> bool {
        let at = self.at();
        joint::predict(&mut self.x, &mut self.p, at, pose, f, g, q)
    }

    fn update(&mut self, landmark: usize, h: &[[f64; 5]; 2], nu: [f64; 2], s_inv: Sym2<f64>) -> Result<()> {
        let cols = self.columns(landmark);
        joint::update(&mut self.x, &mut self.p, &cols, h, nu, s_inv, || format!("EKF update with landmark {landmark}"))
    }

    fn augment(&mut self, z: [f64; 2], r: [f64; 2]) {
        let at = self.at();
        joint::augment(&mut self.x, &mut self.p, at, z, r);
    }

    /// Marginalising a Gaussian is deleting its rows and columns.
    fn retain(&mut self, keep: &[bool]) {
        let r = 3 * self.robots;
        let rows: Vec<usize> = (0..r)
            .chain(keep.iter().enumerate().filter(|(_, k)| **k).flat_map(|(j, _)| [r + 2 * j, r + 2 * j + 1]))
            .collect();
        self.keep_rows(&rows);
    }

    fn end_scan(&mut self) -> Result<()> {
        Ok(())
    }

    fn pose_marginal(&self) -> ([f64; 3], [[f64; 3]; 3]) {
        let (n, a) = (self.dim(), self.at());
        let mut cov = [[0.0; 3]; 3];
        for (i, row) in cov.iter_mut().enumerate() {
            row.copy_from_slice(&self.p[(a + i) * n + a..(a + i) * n + a + 3]);
        }
        (self.pose3(), cov)
    }

    fn landmarks(&self) -> Vec<LandmarkEstimate> {
        let n = self.dim();
        (0..self.landmark_count())
            .map(|j| {
                let i = 3 * self.robots + 2 * j;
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

    use bel_kernels::slam_model::{Motion, inverse_range_bearing, motion_step, range_bearing, wrap};

    use super::super::data::Observation;
    use super::super::filter::SlamFilter;
    use super::super::joint::PARALLEL_DIM;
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
            likelihood_power: 1.0,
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
            let (n, p) = (ekf.map.dim(), &ekf.map.p);
            for i in 0..n {
                assert!(p[i * n + i] >= 0.0, "scan {scan}: P[{i}][{i}] = {}", p[i * n + i]);
                for j in 0..i {
                    let (a, b) = (p[i * n + j], p[j * n + i]);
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
            likelihood_power: 1.0,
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
        let pose = ekf.map.pose3();
        let mut ambiguous = a;
        while ekf.candidate(pose, 0, [ambiguous.range, ambiguous.bearing]).unwrap().d2 < 15.0 {
            ambiguous.range += 0.002;
        }
        assert!(ekf.candidate(pose, 0, [ambiguous.range, ambiguous.bearing]).unwrap().d2 < 20.0);
        let x = ekf.map.x.clone();
        ekf.scan(0.3, &[ambiguous]).unwrap();
        assert_eq!((ekf.landmark_count(), &ekf.map.x), (2, &x));
        assert_eq!(ekf.counts, vec![2, 1], "both were in view and unmatched");
    }

    #[test]
    fn invalid_input_is_an_error_not_a_nan() {
        let mut ekf = Ekf::new(still_setup(), EkfConfig::default());
        ekf.scan(0.0, &[Observation { range: 5.0, bearing: 0.2 }]).unwrap();
        assert!(ekf.odometry([f64::NAN, 0.0], 0.1).is_err());
        assert!(ekf.odometry([1.0, 0.0], f64::INFINITY).is_err());
        assert!(ekf.scan(0.1, &[Observation { range: f64::NAN, bearing: 0.0 }]).is_err());
        assert!(ekf.map.x.iter().chain(&ekf.map.p).all(|v| v.is_finite()));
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
            likelihood_power: 1.0,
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
        let n = ekf.map.dim();
        assert!(n > PARALLEL_DIM);
        for _ in 0..40 {
            ekf.odometry([3.0, 0.05], 0.025).unwrap();
        }
        // Re-observe some landmarks as predicted, correlating the whole state.
        let pose = ekf.map.pose3();
        let again: Vec<Observation> = [3, 40, 77, 101]
            .iter()
            .map(|&j| {
                let z = range_bearing(pose, ekf.map.landmark(j)).unwrap().0;
                Observation { range: z[0] + 0.1, bearing: z[1] - 0.01 }
            })
            .collect();
        ekf.scan(1.0, &again).unwrap();
        assert_eq!(ekf.landmark_count(), 132);
        assert_eq!(ekf.counts.iter().filter(|c| **c == 3).count(), 4, "each re-observation is an association");

        // Prediction: P = F P F^T + G Q G^T with F = diag(F_pose, I), G = [G_pose; 0].
        let (x0, p0) = (ekf.map.x.clone(), ekf.map.p.clone());
        let u = [2.5, -0.1];
        let (pose, f, g) = motion_step(&setup.motion, ekf.map.pose3(), u, 0.025);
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
        assert_close(&ekf.map.p, &want, "predicted P");
        assert_eq!(&ekf.map.x[..3], &pose);
        assert_eq!(&ekf.map.x[3..], &x0[3..]);

        // Update: K = P H^T S^-1, x += K nu, P -= K S K^T with the full 2 x n H.
        let (x0, p0) = (ekf.map.x.clone(), ekf.map.p.clone());
        let j = 57;
        let pose = ekf.map.pose3();
        let (zh, _, _) = range_bearing(pose, ekf.map.landmark(j)).unwrap();
        let c = ekf.candidate(pose, j, [zh[0] + 0.3, zh[1] + 0.02]).unwrap();
        ekf.map.update(c.landmark, &c.h, c.nu, c.s_inv).unwrap();
        let mut h = vec![[0.0; 2]; n];
        for (b, &col) in ekf.map.columns(j).iter().enumerate() {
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
        assert_close(&ekf.map.x, &want_x, "updated x");
        let want_p: Vec<f64> = (0..n * n)
            .map(|ij| {
                let (i, j) = (ij / n, ij % n);
                let ks = [0, 1].map(|b| k[i][0] * s[0][b] + k[i][1] * s[1][b]);
                p0[ij] - ks[0] * k[j][0] - ks[1] * k[j][1]
            })
            .collect();
        assert_close(&ekf.map.p, &want_p, "updated P");
    }

    /// Removal keeps the other landmarks' joint Gaussian exactly (marginalisation).
    #[test]
    fn removal_marginalises() {
        let mut ekf = Ekf::new(still_setup(), EkfConfig::default());
        ekf.scan(0.0, &[5.0, 8.0, 11.0].map(|r| Observation { range: r, bearing: r / 20.0 - 0.4 })).unwrap();
        for _ in 0..5 {
            ekf.odometry([1.0, 0.1], 0.1).unwrap();
        }
        let (x, p) = (ekf.map.x.clone(), ekf.map.p.clone());
        ekf.map.retain(&[true, false, true]);
        let keep = [0, 1, 2, 3, 4, 7, 8];
        assert_eq!(ekf.map.x, keep.map(|i| x[i]).to_vec());
        assert_eq!(ekf.map.p, keep.iter().flat_map(|&i| keep.map(|j| p[i * 9 + j])).collect::<Vec<_>>());
    }
}

//! Running a filter over a data set: the library form of `bel slam`.

use std::str::FromStr;
use std::time::Instant;

use glam::DVec2;

use super::data::{Dataset, Event};
use super::ekf::{Ekf, EkfConfig};
use super::fastslam::{FastSlam, FastSlamConfig, Version};
use super::filter::{LandmarkEstimate, SlamFilter};
use super::metrics::{GpsFit, fit_gps, pose_nees, rms_truth_of_robots};
use super::tjtf::Tjtf;
use crate::runtime::{BelError, Engine, Result, invalid};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Algorithm {
    Ekf,
    FastSlam1,
    FastSlam2,
    /// The thin junction tree filter with clusters of at most `width` variables.
    Tjtf {
        width: usize,
    },
}

/// The thin junction tree filter's width when `--algo tjtf` names none.
pub const DEFAULT_TJTF_WIDTH: usize = 8;

impl Algorithm {
    pub fn name(self) -> &'static str {
        match self {
            Algorithm::Ekf => "ekf",
            Algorithm::FastSlam1 => "fastslam1",
            Algorithm::FastSlam2 => "fastslam2",
            Algorithm::Tjtf { .. } => "tjtf",
        }
    }

    /// The FastSLAM version this algorithm runs (EKF-SLAM's settings carry 2.0's, unused).
    pub fn version(self) -> Version {
        if self == Algorithm::FastSlam1 { Version::One } else { Version::Two }
    }
}

impl FromStr for Algorithm {
    type Err = BelError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "ekf" => Ok(Algorithm::Ekf),
            "fastslam1" => Ok(Algorithm::FastSlam1),
            "fastslam2" => Ok(Algorithm::FastSlam2),
            "tjtf" => Ok(Algorithm::Tjtf { width: DEFAULT_TJTF_WIDTH }),
            _ => match s.strip_prefix("tjtf:width=").map(str::parse::<usize>) {
                Some(Ok(width)) if width >= 3 => Ok(Algorithm::Tjtf { width }),
                Some(_) => Err(BelError::InvalidInput(format!(
                    "{s:?}: the thin junction tree filter's width is a whole number of variables, at least 3"
                ))),
                None => Err(BelError::InvalidInput(format!(
                    "unknown SLAM algorithm {s:?}: expected ekf, fastslam1, fastslam2, tjtf or tjtf:width=W"
                ))),
            },
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub struct RunConfig {
    pub algorithm: Algorithm,
    /// FastSLAM settings (`version` is set from `algorithm`).
    pub fastslam: FastSlamConfig,
    pub ekf: EkfConfig,
}

impl RunConfig {
    /// `algorithm` with its defaults ([`FastSlamConfig::for_version`], [`EkfConfig::default`]),
    /// `particles` FastSLAM particles and the filter seed `seed`.
    pub fn new(algorithm: Algorithm, particles: usize, seed: u64) -> RunConfig {
        let fastslam = FastSlamConfig { particles, seed, ..FastSlamConfig::for_version(algorithm.version()) };
        RunConfig { algorithm, fastslam, ekf: EkfConfig::default() }
    }
}

/// What a run produced and how well it did.
#[derive(Clone, Debug)]
pub struct RunResult {
    pub algorithm: Algorithm,
    pub particles: usize,
    pub trajectory: Vec<(f64, [f64; 3])>,
    pub landmarks: Vec<LandmarkEstimate>,
    pub gps: Vec<(f64, DVec2)>,
    pub gps_fit: Option<GpsFit>,
    pub rms_truth_m: Option<f64>,
    /// Mean pose NEES over the scans (simulated data only).
    pub mean_nees: Option<f64>,
    /// Per scan with ground truth: its time, the filter's position error (m) against the truth
    /// and its pose NEES (`None` where the filter's covariance is not positive definite), so
    /// when a filter turns inconsistent can be read off, not only whether it did.
    pub consistency: Vec<(f64, f64, Option<f64>)>,
    pub scans: usize,
    pub seconds: f64,
    /// [`SlamFilter::diagnostics`] at the end of the run.
    pub diagnostics: Vec<(&'static str, f64)>,
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (n, sum) = values.fold((0usize, 0.0), |(n, s), v| (n + 1, s + v));
    (n > 0).then(|| sum / n as f64)
}

/// Adds the data set's robots after the first to `filter`, at their known starts: what a
/// filter needs before it replays a multi-robot stream (nothing with one robot).
pub fn add_robots(filter: &mut (impl SlamFilter + ?Sized), ds: &Dataset) -> Result<()> {
    for &start in &ds.robots {
        filter.add_robot(start)?;
    }
    Ok(())
}

/// Replays one record into `filter`: odometry, a scan, or which robot the next ones are
/// (GPS fixes score a run; filters do not see them). Returns whether the record was a scan.
pub fn apply(filter: &mut (impl SlamFilter + ?Sized), e: &Event) -> Result<bool> {
    match e {
        Event::Odometry { u, dt, .. } => filter.odometry(*u, *dt)?,
        Event::Scan { t, obs } => {
            filter.scan(*t, obs)?;
            return Ok(true);
        }
        Event::Robot { robot, .. } => filter.select_robot(*robot)?,
        Event::Gps { .. } => {}
    }
    Ok(false)
}

/// Runs the configured filter over `ds`, calling `progress(scans_done, scans_total)`.
pub fn run(
    engine: &Engine,
    ds: &Dataset,
    cfg: &RunConfig,
    mut progress: impl FnMut(usize, usize),
) -> Result<RunResult> {
    ds.validate()?;
    let setup = ds.setup;
    let mut filter: Box<dyn SlamFilter> = match cfg.algorithm {
        Algorithm::Ekf => Box::new(Ekf::new(setup, cfg.ekf)),
        Algorithm::Tjtf { width } => Box::new(Tjtf::new(setup, cfg.ekf, width)?),
        Algorithm::FastSlam1 | Algorithm::FastSlam2 => {
            let version = cfg.algorithm.version();
            Box::new(FastSlam::new(engine.clone(), setup, FastSlamConfig { version, ..cfg.fastslam })?)
        }
    };
    add_robots(filter.as_mut(), ds)?;
    let total = ds.scans();
    let truth = ds.truth.as_ref();
    let mut gps = Vec::new();
    let mut consistency = Vec::new();
    let mut scans = 0;
    let start = Instant::now();
    for e in &ds.events {
        if let Event::Gps { t, xy } = e {
            gps.push((*t, *xy));
        }
        if apply(filter.as_mut(), e)? {
            let t = e.time();
            let (est, cov) = filter.pose();
            // Never a silent NaN: a filter that has diverged stops with the scan it broke at.
            if est.iter().chain(cov.iter().flatten()).any(|v| !v.is_finite()) {
                return Err(invalid(format!(
                    "{}: {} diverged at scan {} (t = {t}): its pose estimate is no longer finite",
                    ds.name,
                    cfg.algorithm.name(),
                    scans + 1
                )));
            }
            if let Some(tp) = truth.and_then(|tr| tr.poses.get(scans)) {
                let error = DVec2::new(est[0] - tp.1[0], est[1] - tp.1[1]).length();
                consistency.push((t, error, pose_nees(est, cov, tp.1)));
            }
            scans += 1;
            progress(scans, total);
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let trajectory = filter.trajectory();
    Ok(RunResult {
        algorithm: cfg.algorithm,
        particles: if matches!(cfg.algorithm, Algorithm::Ekf | Algorithm::Tjtf { .. }) {
            1
        } else {
            cfg.fastslam.particles
        },
        gps_fit: fit_gps(&trajectory, &gps).ok(),
        rms_truth_m: truth.and_then(|tr| rms_truth_of_robots(&trajectory, &tr.poses, &ds.scan_robots())),
        mean_nees: mean(consistency.iter().filter_map(|c| c.2)),
        consistency,
        landmarks: filter.landmarks(),
        diagnostics: filter.diagnostics(),
        trajectory,
        gps,
        scans,
        seconds,
    })
}

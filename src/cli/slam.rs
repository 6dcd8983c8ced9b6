//! `bel slam`: a SLAM filter over Victoria Park, a simulated world or a directory of CSVs, with
//! the trajectory, map, metrics and a picture written to `--out`.

use std::path::{Path, PathBuf};

use clap::Args;
use indicatif::ProgressStyle;

use bel::Engine;
use bel::slam::data::{Dataset, Event};
use bel::slam::run::{Algorithm, RunConfig, RunResult, run};
use bel_kernels::slam_model::Motion;

use super::engine::EngineArgs;

use super::plot::{LandmarkDraw, MapPicture, write_map};
use super::{CliError, CliResult, io_error};

#[derive(Args, Debug)]
pub struct SlamArgs {
    /// victoria-park (bundled), sim:<seed> (simulated world), world:<difficulty>:<seed> (a world
    /// of `bel bench slam --worlds`: world k of N is difficulty k/(N-1), seed 1 + k) or a
    /// directory holding the Victoria Park CSV layout.
    #[arg(long, default_value = "victoria-park")]
    pub dataset: String,
    /// fastslam2, fastslam1, ekf, or tjtf (the thin junction tree filter; tjtf:width=W sets its
    /// clusters' size in variables, default 8).
    #[arg(long, visible_alias = "method", default_value = "fastslam2")]
    pub algo: String,
    /// FastSLAM particles (at least 1).
    #[arg(long, default_value_t = 1, value_parser = super::positive)]
    pub particles: usize,
    #[command(flatten)]
    pub engine: EngineArgs,
    /// Seed of the filter's random draws (FastSLAM's sampling and resampling).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stop after this many scans.
    #[arg(long)]
    pub scans: Option<usize>,
    /// Victoria Park laser forward offset a (m): 3.78 (literature) or 0.95 (the data's info.txt).
    #[arg(long)]
    pub laser_a: Option<f64>,
    /// Std of the two controls per odometry step (overrides the data set's).
    #[arg(long, value_delimiter = ',', num_args = 1..)]
    pub control_noise: Option<Vec<f64>>,
    /// Std of range (m) and bearing (rad) (overrides the data set's).
    #[arg(long, value_delimiter = ',', num_args = 1..)]
    pub measurement_noise: Option<Vec<f64>>,
    /// FastSLAM: log-likelihood below which an observation starts a new landmark.
    #[arg(long)]
    pub new_landmark_loglik: Option<f64>,
    /// FastSLAM: log-weight factor of an observation that starts a new landmark.
    #[arg(long)]
    pub new_landmark_weight: Option<f64>,
    /// FastSLAM: factor on the measurement noise std (default 1.2 for fastslam1, 1 for fastslam2).
    #[arg(long)]
    pub measurement_inflation: Option<f64>,
    /// FastSLAM: the power in (0, 1] on each scan's likelihood in the particle weights
    /// (default: for fastslam2 the data set's, 0.1 on Victoria Park, whose detection errors
    /// persist from scan to scan, and 1 on simulated worlds; 1 for fastslam1).
    #[arg(long)]
    pub likelihood_power: Option<f64>,
    /// FastSLAM: candidate gate radius (m).
    #[arg(long)]
    pub gate_radius: Option<f64>,
    /// FastSLAM: resample when the effective sample size falls below this fraction of the
    /// particles (default 0.3 for fastslam1, 0.5 for fastslam2).
    #[arg(long)]
    pub resample_below: Option<f64>,
    /// Also write the measurements the filter saw: odometry.csv, detections.csv (with each
    /// detection's true source on simulated data), truth.csv and setup.json (with every
    /// robot's start), each row with its robot, for peers such as benches/peers/gtsam_slam.py.
    #[arg(long)]
    pub measurements: bool,
    /// Folder for trajectory.csv (and as trajectory.tum and trajectory.g2o, with the map's
    /// landmarks), landmarks.csv, metrics.json and the map picture (consistency.csv on
    /// simulated data).
    #[arg(long, default_value = "out/slam")]
    pub out: PathBuf,
}

/// The data set's events and truth as CSV files in `dir` (see [`SlamArgs::measurements`]).
fn write_measurements(ds: &Dataset, dir: &Path) -> CliResult<()> {
    // Each row names the robot it belongs to (0 with one robot): the odometry steps and scans
    // of several robots are interleaved in time.
    let (mut odo, mut det) = (String::from("t,u1,u2,dt,robot\n"), String::from("scan,t,range,bearing,source,robot\n"));
    let (mut scan, mut robot) = (0, 0);
    for e in &ds.events {
        match e {
            Event::Odometry { t, u, dt } => odo.push_str(&format!("{t},{},{},{dt},{robot}\n", u[0], u[1])),
            Event::Scan { t, obs } => {
                let sources = ds.truth.as_ref().and_then(|tr| tr.sources.get(scan));
                for (k, o) in obs.iter().enumerate() {
                    let src =
                        sources.and_then(|s| s.get(k).copied().flatten()).map_or(String::new(), |j| j.to_string());
                    det.push_str(&format!("{scan},{t},{},{},{src},{robot}\n", o.range, o.bearing));
                }
                scan += 1;
            }
            Event::Robot { robot: r, .. } => robot = *r,
            Event::Gps { .. } => {}
        }
    }
    let mut files = vec![("odometry.csv", odo), ("detections.csv", det)];
    if let Some(tr) = &ds.truth {
        let mut truth = String::from("scan,t,x,y,theta,robot\n");
        for (k, ((t, p), r)) in tr.poses.iter().zip(ds.scan_robots()).enumerate() {
            truth.push_str(&format!("{k},{t},{},{},{},{r}\n", p[0], p[1], p[2]));
        }
        files.push(("truth.csv", truth));
    }
    let setup = serde_json::json!({
        "dataset": ds.name,
        "motion": match ds.setup.motion { Motion::Velocity => "velocity", Motion::Ackermann(_) => "ackermann" },
        "control_noise": ds.setup.control_noise,
        "measurement_noise": ds.setup.measurement_noise,
        "start_pose": ds.setup.start_pose,
        "robot_starts": std::iter::once(ds.setup.start_pose).chain(ds.robots.iter().copied()).collect::<Vec<_>>(),
        "max_range": ds.setup.max_range,
        "field_of_view": ds.setup.field_of_view,
        "likelihood_power": ds.setup.likelihood_power,
    });
    files.push(("setup.json", serde_json::to_string_pretty(&setup).expect("json")));
    for (name, text) in files {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(io_error(&p))?;
    }
    Ok(())
}

pub fn dataset(spec: &str, laser_a: Option<f64>) -> CliResult<Dataset> {
    Ok(bel::slam::source::open(spec, laser_a, &super::paths::data("victoria-park"))?)
}

fn pair(v: &[f64], flag: &str) -> CliResult<[f64; 2]> {
    match v {
        [a, b] if a.is_finite() && b.is_finite() && *a > 0.0 && *b > 0.0 => Ok([*a, *b]),
        _ => Err(CliError::Usage(format!("{flag} takes two positive numbers, e.g. 0.5,0.03"))),
    }
}

pub fn run_args(a: &SlamArgs) -> CliResult<(RunResult, Engine, Dataset)> {
    let algorithm: Algorithm =
        a.algo.parse().map_err(|e: bel::BelError| CliError::Usage(format!("--algo: {}", e.detail())))?;
    let engine = a.engine.engine()?;
    let mut ds = dataset(&a.dataset, a.laser_a)?;
    if let Some(n) = a.scans {
        ds = ds.first_scans(n);
    }
    if let Some(v) = &a.control_noise {
        ds.setup.control_noise = pair(v, "--control-noise")?;
    }
    if let Some(v) = &a.measurement_noise {
        ds.setup.measurement_noise = pair(v, "--measurement-noise")?;
    }
    let mut cfg = RunConfig::new(algorithm, a.particles, a.seed);
    let fastslam = &mut cfg.fastslam;
    if let Some(v) = a.measurement_inflation {
        fastslam.measurement_inflation = v;
    }
    if let Some(v) = a.new_landmark_loglik {
        fastslam.new_landmark_loglik = v;
    }
    if let Some(v) = a.new_landmark_weight {
        fastslam.new_landmark_weight = v;
    }
    if let Some(v) = a.gate_radius {
        fastslam.gate_radius = v;
    }
    if let Some(v) = a.resample_below {
        fastslam.resample_below = v;
    }
    if let Some(p) = a.likelihood_power {
        if !(p > 0.0 && p <= 1.0) {
            return Err(CliError::Usage(format!("--likelihood-power takes a number in (0, 1], got {p}")));
        }
        fastslam.likelihood_power = Some(p);
    }
    let bar = crate::cli::progress(ds.scans() as u64)
        .with_style(ProgressStyle::with_template("{bar:40} {pos}/{len} scans {elapsed} {msg}").expect("template"));
    bar.set_message(format!("{} on {}", algorithm.name(), engine.describe()));
    let result = run(&engine, &ds, &cfg, |done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    Ok((result, engine, ds))
}

pub fn run_cli(a: SlamArgs) -> CliResult<()> {
    super::writable_dir(&a.out)?;
    let (r, engine, ds) = run_args(&a)?;
    let mut traj = String::from("time,x,y,heading\n");
    for (t, p) in &r.trajectory {
        traj.push_str(&format!("{t:.3},{:.4},{:.4},{:.5}\n", p[0], p[1], p[2]));
    }
    let tp = a.out.join("trajectory.csv");
    std::fs::write(&tp, traj).map_err(io_error(&tp))?;
    for (name, text) in [
        ("trajectory.tum", bel::slam::export::tum(&r.trajectory)),
        ("trajectory.g2o", bel::slam::export::g2o(&r.trajectory, &r.landmarks)),
    ] {
        let p = a.out.join(name);
        std::fs::write(&p, text).map_err(io_error(&p))?;
    }
    let mut lms = String::from("x,y,cov_xx,cov_xy,cov_yy\n");
    for l in &r.landmarks {
        lms.push_str(&format!("{:.4},{:.4},{:.6},{:.6},{:.6}\n", l.xy[0], l.xy[1], l.cov[0], l.cov[1], l.cov[2]));
    }
    let lp = a.out.join("landmarks.csv");
    std::fs::write(&lp, lms).map_err(io_error(&lp))?;
    if !r.consistency.is_empty() {
        let mut csv = String::from("time,position_error_m,nees\n");
        for (t, e, n) in &r.consistency {
            csv.push_str(&format!("{t:.3},{e:.4},{}\n", n.map_or(String::new(), |n| format!("{n:.4}"))));
        }
        let cp = a.out.join("consistency.csv");
        std::fs::write(&cp, csv).map_err(io_error(&cp))?;
    }
    let metrics = metrics_json(&r, &engine, &ds, a.laser_a);
    let mp = a.out.join("metrics.json");
    std::fs::write(&mp, serde_json::to_string_pretty(&metrics).expect("json")).map_err(io_error(&mp))?;
    picture(&r, &ds, &a.out)?;
    if a.measurements {
        write_measurements(&ds, &a.out)?;
    }
    let error = match (r.rms_truth_m, &r.gps_fit) {
        (Some(t), _) => format!("RMS vs truth {t:.2} m"),
        (None, Some(f)) => format!("RMS vs GPS {:.2} m", f.rms_m),
        (None, None) => "no GPS or truth".into(),
    };
    say!(
        "{} {}: {} scans in {:.2} s, {error}, {} landmarks; wrote trajectory.csv (.tum, .g2o), landmarks.csv, metrics.json, map.svg and map.png{} in {}",
        ds.name,
        r.algorithm.name(),
        r.scans,
        r.seconds,
        r.landmarks.len(),
        if r.consistency.is_empty() { "" } else { ", consistency.csv" },
        a.out.display()
    );
    Ok(())
}

pub fn metrics_json(r: &RunResult, engine: &Engine, ds: &Dataset, laser_a: Option<f64>) -> serde_json::Value {
    let mut m = serde_json::json!({
        "dataset": ds.name,
        "algo": r.algorithm.name(),
        "particles": r.particles,
        "backend": engine.describe(),
        "scans": r.scans,
        "rms_gps_m": r.gps_fit.as_ref().map(|f| f.rms_m),
        "gps_fixes_used": r.gps_fit.as_ref().map(|f| f.used),
        "gps_fixes_rejected": r.gps_fit.as_ref().map(|f| f.rejected),
        "gps_outlier_rule": format!(
            "a fix is dropped when farther than {} m/s * dt + {} m from the last kept fix",
            bel::slam::metrics::GPS_MAX_SPEED, bel::slam::metrics::GPS_SLACK_M),
        "rms_truth_m": r.rms_truth_m,
        "mean_nees": r.mean_nees,
        "landmarks": r.landmarks.len(),
        "seconds": r.seconds,
        "steps_per_second": r.scans as f64 / r.seconds.max(1e-9),
        "laser_a_m": laser_a,
    });
    for (key, value) in &r.diagnostics {
        m[*key] = serde_json::json!(value);
    }
    m
}

fn picture(r: &RunResult, ds: &Dataset, out: &Path) -> CliResult<()> {
    // One line per robot: a multi-robot trajectory interleaves the robots' scans.
    let robots = ds.scan_robots();
    let per_robot = |poses: &[(f64, [f64; 3])]| -> Vec<Vec<[f64; 2]>> {
        let mut paths = vec![Vec::new(); ds.robot_count()];
        for ((_, p), &k) in poses.iter().zip(&robots) {
            paths[k].push([p[0], p[1]]);
        }
        paths
    };
    let paths = per_robot(&r.trajectory);
    // GPS drawn in the map frame: the inverse of the fitted map-to-GPS transform.
    let gps: Vec<[f64; 2]> = match &r.gps_fit {
        Some(f) => bel::slam::metrics::gps_inliers(&r.gps)
            .iter()
            .map(|(_, g)| {
                let p = f.transform.inverse().apply(*g);
                [p.x, p.y]
            })
            .collect(),
        None => Vec::new(),
    };
    let landmarks: Vec<LandmarkDraw> = r.landmarks.iter().map(|l| LandmarkDraw { xy: l.xy, cov: l.cov }).collect();
    let truth_paths = ds.truth.as_ref().map(|t| per_robot(&t.poses)).unwrap_or_default();
    let true_landmarks: Vec<[f64; 2]> =
        ds.truth.as_ref().map(|t| t.landmarks.iter().map(|l| [l.x, l.y]).collect()).unwrap_or_default();
    let particles = match (r.algorithm, r.particles) {
        (Algorithm::Ekf, _) => String::new(),
        (Algorithm::Tjtf { width }, _) => format!(" (width {width})"),
        (_, 1) => " (1 particle)".into(),
        (_, n) => format!(" ({n} particles)"),
    };
    let error = match (r.rms_truth_m, &r.gps_fit) {
        (Some(t), _) => format!("RMS vs truth {t:.2} m"),
        (None, Some(f)) => format!("RMS vs GPS {:.2} m", f.rms_m),
        (None, None) => "no GPS or truth to measure against".into(),
    };
    let title = format!("{} {}{particles}: {error}", ds.name, r.algorithm.name());
    let pic = MapPicture {
        title: &title,
        paths: &paths,
        gps: &gps,
        truth_paths: &truth_paths,
        landmarks: &landmarks,
        true_landmarks: &true_landmarks,
    };
    write_map(&out.join("map.svg"), &out.join("map.png"), &pic)
}

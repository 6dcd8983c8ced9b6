//! `bel bench slam --worlds N`: accuracy, not throughput. EKF-SLAM, the thin junction tree
//! filter at each width and FastSLAM 1.0 and 2.0 at each particle count on N seeded simulated worlds of graded difficulty
//! ([`bel::slam::worlds`]): RMS position error against the truth (and its ratio to EKF's),
//! mean pose NEES, the landmark-count error against the landmarks the simulator's sensor saw in
//! at least two scans (what existence counting confirms), and seconds, as JSON, CSV and a picture.

use std::path::Path;

use indicatif::ProgressStyle;
use serde::Serialize;

use bel::Engine;
use bel::slam::run::{Algorithm, RunConfig, run};
use bel::slam::sim::simulate;
use bel::slam::worlds::graded;

use super::super::chart::{Panel, write_chart};
use super::super::{CliError, CliResult};
use super::{machine, write_outputs};

/// Detections that make a landmark count as one the filter should have mapped.
const SEEN_IN_SCANS: usize = 2;

/// What the accuracy bench runs; the flags of `bel bench slam` that it reads.
pub struct WorldsBench<'a> {
    pub worlds: usize,
    pub world_seed: u64,
    pub particles: &'a [usize],
    /// Widths of the thin junction tree filter run beside the EKF.
    pub widths: &'a [usize],
    pub repeats: usize,
    /// FastSLAM 2.0's likelihood power, where not the data set's (1 on these worlds).
    pub likelihood_power: Option<f64>,
    pub engine: Engine,
    pub out: &'a Path,
}

#[derive(Serialize)]
struct Row {
    world: String,
    difficulty: f64,
    true_landmarks: usize,
    landmarks_in_world: usize,
    scans: usize,
    algo: &'static str,
    /// The thin junction tree filter's width.
    width: Option<usize>,
    particles: usize,
    filter_seed: u64,
    backend: String,
    rms_truth_m: Option<f64>,
    rms_ratio_to_ekf: Option<f64>,
    mean_nees: Option<f64>,
    /// The median over the scans: a few scans' huge NEES after a lost loop closure set the
    /// mean, the median says how the filter did most of the time.
    median_nees: Option<f64>,
    /// FastSLAM's power on each scan's likelihood in its weights.
    likelihood_power: Option<f64>,
    landmarks: usize,
    landmark_count_error: f64,
    seconds: f64,
}

pub fn run_worlds(b: WorldsBench) -> CliResult<()> {
    if b.worlds == 0 || b.repeats == 0 || b.particles.is_empty() || b.particles.contains(&0) {
        return Err(CliError::Usage("--worlds, --repeats and every --particles count must be at least 1".into()));
    }
    let worlds = graded(b.worlds, b.world_seed);
    let per_world = 1 + b.widths.len() + 2 * b.particles.len() * b.repeats;
    let bar = crate::cli::progress((worlds.len() * per_world) as u64)
        .with_style(ProgressStyle::with_template("{bar:40} {pos}/{len} {elapsed} {msg}").expect("template"));
    let mut rows = Vec::new();
    for w in &worlds {
        let ds = simulate(&w.sim)?;
        let truth = ds.truth.as_ref().expect("simulated data carry their truth");
        let true_landmarks = truth.landmarks_detected(SEEN_IN_SCANS);
        let mut cases = vec![(Algorithm::Ekf, 1, 0)];
        cases.extend(b.widths.iter().map(|&width| (Algorithm::Tjtf { width }, 1, 0)));
        for algorithm in [Algorithm::FastSlam1, Algorithm::FastSlam2] {
            for &m in b.particles {
                cases.extend((1..=b.repeats as u64).map(|s| (algorithm, m, s)));
            }
        }
        let mut ekf_rms = None;
        for (algorithm, m, seed) in cases {
            bar.set_message(format!("{}: {} x {m} (seed {seed})", w.name, algorithm.name()));
            let mut cfg = RunConfig::new(algorithm, m, seed);
            if algorithm == Algorithm::FastSlam2 {
                cfg.fastslam.likelihood_power = b.likelihood_power;
            }
            let fastslam = matches!(algorithm, Algorithm::FastSlam1 | Algorithm::FastSlam2);
            let r = run(&b.engine, &ds, &cfg, |_, _| {})?;
            let mut nees: Vec<f64> = r.consistency.iter().filter_map(|c| c.2).collect();
            nees.sort_by(f64::total_cmp);
            if algorithm == Algorithm::Ekf {
                ekf_rms = r.rms_truth_m;
            }
            rows.push(Row {
                world: w.name.clone(),
                difficulty: w.difficulty,
                true_landmarks,
                landmarks_in_world: truth.landmarks.len(),
                scans: r.scans,
                algo: algorithm.name(),
                width: match algorithm {
                    Algorithm::Tjtf { width } => Some(width),
                    _ => None,
                },
                particles: r.particles,
                filter_seed: seed,
                backend: b.engine.describe(),
                rms_truth_m: r.rms_truth_m,
                rms_ratio_to_ekf: r.rms_truth_m.zip(ekf_rms).map(|(a, e)| a / e),
                mean_nees: r.mean_nees,
                median_nees: (!nees.is_empty()).then(|| nees[nees.len() / 2]),
                likelihood_power: fastslam.then(|| cfg.fastslam.power(&ds.setup)),
                landmarks: r.landmarks.len(),
                landmark_count_error: (r.landmarks.len() as f64 - true_landmarks as f64) / true_landmarks.max(1) as f64,
                seconds: r.seconds,
            });
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    say!(
        "{:<12} {:<10} {:>6} {:>9} {:>8} {:>10} {:>10} {:>12} {:>8}",
        "world",
        "algo",
        "M or W",
        "RMS m",
        "x EKF",
        "NEES",
        "med NEES",
        "landmarks",
        "s"
    );
    for r in &rows {
        say!(
            "{:<12} {:<10} {:>6} {:>9.3} {:>8.2} {:>10.1} {:>10.1} {:>5}/{:<6} {:>8.2}",
            r.world,
            r.algo,
            r.width.unwrap_or(r.particles),
            r.rms_truth_m.unwrap_or(f64::NAN),
            r.rms_ratio_to_ekf.unwrap_or(f64::NAN),
            r.mean_nees.unwrap_or(f64::NAN),
            r.median_nees.unwrap_or(f64::NAN),
            r.landmarks,
            r.true_landmarks,
            r.seconds
        );
    }
    picture(&rows, b.out)?;
    let doc = serde_json::json!({
        "bench": "slam-worlds",
        "note": "RMS against the simulator's true poses; NEES of the filter's pose estimate (3 dof: 3 when consistent); landmark_count_error relative to the true landmarks the sensor saw in at least 2 scans; worlds from bel::slam::worlds::graded",
        "machine": machine(),
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "worlds": worlds.iter().map(|w| serde_json::json!({
            "name": w.name, "difficulty": w.difficulty, "seed": w.sim.seed, "landmarks": w.sim.landmarks,
            "area_m": w.sim.area, "scans": w.sim.scans, "control_noise": w.sim.control_noise,
            "clutter_rate": w.sim.clutter_rate,
        })).collect::<Vec<_>>(),
        "results": rows,
    });
    write_outputs(b.out, "bench_slam_worlds", &doc, &rows)
}

/// Mean over the repeats of `value` per (world, particles) for one algorithm: one curve per
/// world against the particle count.
fn curves(rows: &[Row], algo: &str, value: impl Fn(&Row) -> Option<f64>) -> Vec<(String, Vec<(f64, f64)>)> {
    let mut worlds: Vec<&str> = rows.iter().map(|r| r.world.as_str()).collect();
    worlds.dedup();
    worlds
        .into_iter()
        .map(|w| {
            let mut counts: Vec<usize> =
                rows.iter().filter(|r| r.world == w && r.algo == algo).map(|r| r.particles).collect();
            counts.dedup();
            let points = counts
                .into_iter()
                .filter_map(|m| {
                    let v: Vec<f64> = rows
                        .iter()
                        .filter(|r| r.world == w && r.algo == algo && r.particles == m)
                        .filter_map(&value)
                        .collect();
                    (!v.is_empty()).then(|| (m as f64, v.iter().sum::<f64>() / v.len() as f64))
                })
                .collect();
            (w.to_string(), points)
        })
        .collect()
}

fn picture(rows: &[Row], out: &Path) -> CliResult<()> {
    let panel = |algo: &str, y_desc: &str, log_y: bool, value: &dyn Fn(&Row) -> Option<f64>| Panel {
        caption: String::new(),
        x_desc: format!("{algo} particles"),
        y_desc: y_desc.into(),
        log_x: true,
        log_y,
        legend_low: false,
        curves: curves(rows, algo, value),
    };
    let panels = [
        panel("fastslam1", "RMS against the truth / EKF's", false, &|r| r.rms_ratio_to_ekf),
        panel("fastslam2", "RMS against the truth / EKF's", false, &|r| r.rms_ratio_to_ekf),
        panel("fastslam2", "mean pose NEES (3 when consistent)", true, &|r| r.mean_nees),
    ];
    write_chart(
        &out.join("bench_slam_worlds.svg"),
        &out.join("bench_slam_worlds.png"),
        "FastSLAM on graded simulated worlds (mean over filter seeds)",
        &panels,
    )
}

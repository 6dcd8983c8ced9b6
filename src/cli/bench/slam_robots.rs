//! `bel bench slam --robots R,...`: multi-robot mapping (the seed's "multi-robot mapping
//! simulation"): R robots with known relative starts drive the default simulated field from
//! evenly spaced points of its circuit, each for the default run's scans, and build one map on
//! EKF-SLAM and the thin junction tree filter. What adding robots costs (seconds per scan over
//! the run's last tenth, total seconds) and what it buys (RMS against the truth, NEES, landmarks
//! against those the robots saw twice or more).

use std::path::Path;

use indicatif::ProgressStyle;
use serde::Serialize;

use bel::slam::ekf::{Ekf, EkfConfig};
use bel::slam::filter::SlamFilter;
use bel::slam::sim::{MAX_ROBOTS, SimConfig, simulate};
use bel::slam::tjtf::Tjtf;

use super::super::chart::Panel;
use super::super::{CliError, CliResult};
use super::slam_growth::{curves_by_algo, drive, write_bench};

/// The flags of `bel bench slam` the multi-robot bench reads.
pub struct RobotsBench<'a> {
    pub robots: &'a [usize],
    pub seed: u64,
    pub widths: &'a [usize],
    pub out: &'a Path,
}

#[derive(Serialize)]
struct Row {
    robots: usize,
    algo: String,
    width: Option<usize>,
    scans: usize,
    landmarks: usize,
    landmarks_seen_twice: usize,
    seconds_per_scan: f64,
    seconds: f64,
    rms_truth_m: Option<f64>,
    mean_nees: Option<f64>,
}

pub fn run_robots(b: RobotsBench) -> CliResult<()> {
    if b.robots.is_empty() || b.robots.iter().any(|r| !(1..=MAX_ROBOTS).contains(r)) || b.widths.iter().any(|&w| w < 3)
    {
        return Err(CliError::Usage(format!(
            "--robots takes counts from 1 to {MAX_ROBOTS} and --tjtf-widths widths of at least 3"
        )));
    }
    let bar = crate::cli::progress((b.robots.len() * (1 + b.widths.len())) as u64)
        .with_style(ProgressStyle::with_template("{bar:40} {pos}/{len} {elapsed} {msg}").expect("template"));
    let mut rows = Vec::new();
    for &robots in b.robots {
        let ds = simulate(&SimConfig { seed: b.seed, robots, ..SimConfig::default() })?;
        let seen = ds.truth.as_ref().map_or(0, |t| t.landmarks_detected(2));
        let mut filters: Vec<(String, Option<usize>, Box<dyn SlamFilter>)> =
            vec![("ekf".into(), None, Box::new(Ekf::new(ds.setup, EkfConfig::default())))];
        for &w in b.widths {
            filters.push((format!("tjtf:width={w}"), Some(w), Box::new(Tjtf::new(ds.setup, EkfConfig::default(), w)?)));
        }
        for (algo, width, mut filter) in filters {
            bar.set_message(format!("{robots} robots: {algo}"));
            let o = drive(filter.as_mut(), &ds)?;
            rows.push(Row {
                robots,
                algo,
                width,
                scans: ds.scans(),
                landmarks: o.landmarks,
                landmarks_seen_twice: seen,
                seconds_per_scan: o.seconds_per_scan,
                seconds: o.seconds,
                rms_truth_m: o.rms,
                mean_nees: o.nees,
            });
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    say!(
        "{:>6} {:<14} {:>6} {:>13} {:>12} {:>9} {:>8} {:>8}",
        "robots",
        "algo",
        "scans",
        "mapped/seen",
        "s/scan",
        "total s",
        "RMS m",
        "NEES"
    );
    for r in &rows {
        say!(
            "{:>6} {:<14} {:>6} {:>13} {:>12.6} {:>9.2} {:>8.3} {:>8.2}",
            r.robots,
            r.algo,
            r.scans,
            format!("{}/{}", r.landmarks, r.landmarks_seen_twice),
            r.seconds_per_scan,
            r.seconds,
            r.rms_truth_m.unwrap_or(f64::NAN),
            r.mean_nees.unwrap_or(f64::NAN)
        );
    }
    let curves = |value: &dyn Fn(&Row) -> Option<f64>| curves_by_algo(&rows, |r| &r.algo, |r| r.robots as f64, value);
    let panel = |y_desc: &str, log_y, curves| Panel {
        caption: String::new(),
        x_desc: "robots".into(),
        y_desc: y_desc.into(),
        log_x: false,
        log_y,
        legend_low: false,
        curves,
    };
    let panels = [
        panel("seconds per scan (the run's last tenth)", true, curves(&|r| Some(r.seconds_per_scan))),
        panel("RMS against the truth (m)", true, curves(&|r| r.rms_truth_m)),
    ];
    let title = "Robots mapping one simulated field together (known relative starts)";
    let note = "the default simulated field (150 landmarks, 200 m x 200 m); each robot makes 1,500 scans from its own start, spaced evenly round the circuit; rms_truth_m pools every robot's error against its own true path; landmarks_seen_twice counts the landmarks any robot detected in two scans or more";
    write_bench(b.out, "bench_slam_robots", title, &panels, note, &rows)
}

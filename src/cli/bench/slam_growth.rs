//! `bel bench slam --growth N,...`: what an update costs as the map grows, EKF-SLAM (O(n^2)
//! per observation in the state size n) against the thin junction tree filter (O(width^3)), and
//! what the thinning costs in accuracy: on simulated worlds of N landmarks (the default density,
//! so the run and the mapped band grow as sqrt(N)), the seconds per scan over the run's last
//! tenth against the landmarks mapped by then, RMS against the truth, mean pose NEES, and the KL
//! divergence of the thin filter's Gaussian from the EKF's where both mapped the same landmarks.

use std::path::Path;
use std::time::Instant;

use indicatif::ProgressStyle;
use serde::Serialize;

use bel::slam::data::Dataset;
use bel::slam::ekf::{Ekf, EkfConfig};
use bel::slam::filter::SlamFilter;
use bel::slam::metrics::{pose_nees, rms_truth_of_robots};
use bel::slam::run::{add_robots, apply};
use bel::slam::sim::{SimConfig, simulate};
use bel::slam::tjtf::{Tjtf, linalg::kl_divergence};

use super::super::chart::{Panel, write_chart};
use super::super::{CliError, CliResult};
use super::{machine, write_outputs};

/// The flags of `bel bench slam` the growth bench reads.
pub struct GrowthBench<'a> {
    pub sizes: &'a [usize],
    /// Landmarks per square metre as a multiple of the default field's.
    pub density: f64,
    /// Worlds above this many landmarks run the thin filter only.
    pub ekf_max: usize,
    pub widths: &'a [usize],
    pub out: &'a Path,
}

#[derive(Serialize)]
struct Row {
    world_landmarks: usize,
    density: f64,
    scans: usize,
    algo: String,
    width: Option<usize>,
    landmarks: usize,
    seconds_per_scan: f64,
    seconds: f64,
    rms_truth_m: Option<f64>,
    mean_nees: Option<f64>,
    kl_from_ekf: Option<f64>,
}

/// What [`drive`] measured of one run.
pub(super) struct Outcome {
    pub seconds: f64,
    /// The mean over the run's last tenth of scans.
    pub seconds_per_scan: f64,
    pub rms: Option<f64>,
    pub nees: Option<f64>,
    pub landmarks: usize,
}

/// Runs `filter` over `ds` (its robots added first), timing every scan.
pub(super) fn drive(filter: &mut dyn SlamFilter, ds: &Dataset) -> CliResult<Outcome> {
    let truth = ds.truth.as_ref().ok_or_else(|| CliError::Failed("a simulated world carries its truth".into()))?;
    let mut per_scan = Vec::new();
    let mut nees = Vec::new();
    let start = Instant::now();
    add_robots(filter, ds)?;
    for e in &ds.events {
        let t0 = Instant::now();
        if apply(filter, e)? {
            per_scan.push(t0.elapsed().as_secs_f64());
            let (est, cov) = filter.pose();
            if let Some(v) = truth.poses.get(per_scan.len() - 1).and_then(|tp| pose_nees(est, cov, tp.1)) {
                nees.push(v);
            }
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let tail = &per_scan[per_scan.len() - (per_scan.len() / 10).max(1)..];
    Ok(Outcome {
        seconds,
        seconds_per_scan: tail.iter().sum::<f64>() / tail.len() as f64,
        rms: rms_truth_of_robots(&filter.trajectory(), &truth.poses, &ds.scan_robots()),
        nees: (!nees.is_empty()).then(|| nees.iter().sum::<f64>() / nees.len() as f64),
        landmarks: filter.landmarks().len(),
    })
}

pub fn run_growth(b: GrowthBench) -> CliResult<()> {
    if b.sizes.is_empty()
        || b.sizes.contains(&0)
        || b.widths.iter().any(|&w| w < 3)
        || !b.density.is_finite()
        || b.density <= 0.0
    {
        return Err(CliError::Usage(
            "--growth sizes must be at least 1, --tjtf-widths at least 3 and --density above 0".into(),
        ));
    }
    let bar = crate::cli::progress((b.sizes.len() * (1 + b.widths.len())) as u64)
        .with_style(ProgressStyle::with_template("{bar:40} {pos}/{len} {elapsed} {msg}").expect("template"));
    let mut rows = Vec::new();
    for &n in b.sizes {
        let ds = simulate(&SimConfig { seed: 1, ..SimConfig::with_landmarks_at(n, b.density) })?;
        let row = |algo: String, width, o: &Outcome, kl| Row {
            world_landmarks: n,
            density: b.density,
            scans: ds.scans(),
            algo,
            width,
            landmarks: o.landmarks,
            seconds_per_scan: o.seconds_per_scan,
            seconds: o.seconds,
            rms_truth_m: o.rms,
            mean_nees: o.nees,
            kl_from_ekf: kl,
        };
        let mut exact = None;
        if n <= b.ekf_max {
            bar.set_message(format!("{n} landmarks: ekf"));
            let mut ekf = Ekf::new(ds.setup, EkfConfig::default());
            let o = drive(&mut ekf, &ds)?;
            rows.push(row("ekf".into(), None, &o, None));
            exact = Some(ekf.joint());
        }
        bar.inc(1);
        for &w in b.widths {
            bar.set_message(format!("{n} landmarks: tjtf width {w}"));
            let mut thin = Tjtf::new(ds.setup, EkfConfig::default(), w)?;
            let o = drive(&mut thin, &ds)?;
            // Only where both filters mapped the same landmarks are the two Gaussians comparable.
            let kl = exact.as_ref().filter(|e| e.0.len() == 3 + 2 * o.landmarks).map(|e| {
                let t = thin.joint();
                kl_divergence((&e.0, &e.1), (&t.0, &t.1), 2)
            });
            rows.push(row(format!("tjtf:width={w}"), Some(w), &o, kl));
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    say!(
        "{:>8} {:<14} {:>9} {:>12} {:>9} {:>8} {:>10} {:>10}",
        "world",
        "algo",
        "mapped",
        "s/scan",
        "total s",
        "RMS m",
        "NEES",
        "KL"
    );
    for r in &rows {
        say!(
            "{:>8} {:<14} {:>9} {:>12.6} {:>9.2} {:>8.3} {:>10.2} {:>10.3}",
            r.world_landmarks,
            r.algo,
            r.landmarks,
            r.seconds_per_scan,
            r.seconds,
            r.rms_truth_m.unwrap_or(f64::NAN),
            r.mean_nees.unwrap_or(f64::NAN),
            r.kl_from_ekf.unwrap_or(f64::NAN)
        );
    }
    let curves =
        |value: &dyn Fn(&Row) -> Option<f64>| curves_by_algo(&rows, |r| &r.algo, |r| r.landmarks as f64, value);
    let panels = [
        Panel {
            caption: String::new(),
            x_desc: "landmarks mapped".into(),
            y_desc: "seconds per scan (the run's last tenth)".into(),
            log_x: true,
            log_y: true,
            legend_low: false,
            curves: curves(&|r| Some(r.seconds_per_scan)),
        },
        Panel {
            caption: String::new(),
            x_desc: "landmarks mapped".into(),
            y_desc: "RMS against the truth (m)".into(),
            log_x: true,
            log_y: false,
            legend_low: false,
            curves: curves(&|r| r.rms_truth_m),
        },
    ];
    let title = "EKF-SLAM and the thin junction tree filter as the map grows (simulated worlds)";
    let note = "simulated worlds of `density` times the default landmarks per square metre (SimConfig::with_landmarks_at, seed 1); seconds_per_scan is the mean over the run's last tenth, when the map is largest; kl_from_ekf is KL(EKF || thin) of the final joint Gaussians where both mapped the same landmarks";
    write_bench(b.out, "bench_slam_growth", title, &panels, note, &rows)
}

/// One curve per algorithm (sorted by name) through `(x(row), value(row))` of its rows, rows
/// without a value skipped.
pub(super) fn curves_by_algo<R>(
    rows: &[R],
    algo: impl Fn(&R) -> &String,
    x: impl Fn(&R) -> f64,
    value: &dyn Fn(&R) -> Option<f64>,
) -> Vec<(String, Vec<(f64, f64)>)> {
    let mut algos: Vec<&String> = rows.iter().map(&algo).collect();
    algos.sort_unstable();
    algos.dedup();
    algos
        .into_iter()
        .map(|a| {
            let pts = rows.iter().filter(|r| algo(r) == a).filter_map(|r| value(r).map(|v| (x(r), v)));
            (a.clone(), pts.collect())
        })
        .collect()
}

/// Writes `name`.{svg,png} (the panels under `title`) and `name`.{json,csv} (the rows, with the
/// machine, the command and `note`) in `out`.
pub(super) fn write_bench<R: Serialize>(
    out: &Path,
    name: &str,
    title: &str,
    panels: &[Panel],
    note: &str,
    rows: &[R],
) -> CliResult<()> {
    write_chart(&out.join(format!("{name}.svg")), &out.join(format!("{name}.png")), title, panels)?;
    let doc = serde_json::json!({
        "bench": name.trim_start_matches("bench_").replace('_', "-"),
        "note": note,
        "machine": machine(),
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "results": rows,
    });
    write_outputs(out, name, &doc, rows)
}

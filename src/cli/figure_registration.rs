//! `bel figure registration`: the Princeton-benchmark curve (share of correspondences within a
//! geodesic error, in units of sqrt(area)) for correlated correspondence, bel's non-rigid CPD
//! and (with `--peer`) pycpd on the same inputs, on the bundled finger and cactus pose pairs,
//! whole and with a part cut away. The tasks come from `bel::registration::benchmark`: the
//! scan's vertices shuffled, the scan rotated and moved at random, the truth kept aside.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use glam::Vec3;
use indicatif::ProgressStyle;
use rayon::prelude::*;
use serde::Serialize;

use bel::Engine;
use bel::geometry::cpd::{self, NonRigidParams, RigidParams};
use bel::geometry::read_mesh;
use bel::geometry::sampling::{Metric, farthest_point_sampling};
use bel::registration::{CorrelatedParams, Task, make_task, register, score_many};

use super::bench::{machine, python_peer, write_outputs};
use super::chart::{Panel, write_chart};
use super::{CliError, CliResult, io_error};

#[derive(Args, Debug)]
pub struct RegistrationFigureArgs {
    /// Seeds of the shuffle and the rigid motion, per pair.
    #[arg(long, value_delimiter = ',', default_values_t = [11u64, 12, 13, 14])]
    seeds: Vec<u64>,
    /// Model points CPD moves (farthest-point samples; every vertex follows its nearest one).
    #[arg(long, default_value_t = 1000)]
    cpd_points: usize,
    /// Share of the way from the centroid to the farthest vertex kept in the partial scans.
    #[arg(long, default_value_t = 0.5)]
    keep: f32,
    /// Also run pycpd (`benches/peers/pycpd_register.py`, `pip install pycpd`) on the same inputs.
    #[arg(long)]
    peer: bool,
    /// Folder for the figure's files.
    #[arg(long, default_value = "out/registration")]
    pub(super) out: PathBuf,
}

#[derive(Serialize)]
struct Row {
    pair: String,
    scan: String,
    seed: u64,
    method: String,
    seconds: f64,
    within_005: f64,
    within_010: f64,
    mean_error: f64,
    /// Kept model vertices declared missing, and cut-away ones matched anyway.
    false_missing: usize,
    false_present: usize,
    /// Mean distance of the cut-away vertices' filled-in positions from the truth.
    fill_error: Option<f64>,
}

const PAIRS: [(&str, &str, &str); 2] =
    [("finger", "finger/finger0.ply", "finger/finger1.ply"), ("cactus", "cactus/cactus0.ply", "cactus/cactus6.ply")];

const METHODS: [&str; 3] = ["correlated correspondence", "non-rigid CPD", "pycpd"];

/// What a CPD run hands to the dense step: the rigid transform applied to every model vertex
/// and to the samples, and the samples after the warp.
struct CpdFit {
    rigid_model: Vec<[f64; 3]>,
    rigid_moving: Vec<[f64; 3]>,
    warped: Vec<[f64; 3]>,
}

fn d2(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>()
}

/// Every model vertex moves by the rigid transform plus its nearest sample's warp and takes the
/// scan vertex nearest to where it lands (CPD has no notion of missing surface).
fn cpd_landing(model: &[[f64; 3]], picked: &[u32], target: &[[f64; 3]], fit: &CpdFit) -> (Vec<Option<u32>>, Vec<Vec3>) {
    model
        .par_iter()
        .zip(&fit.rigid_model)
        .map(|(p, moved)| {
            let near = (0..picked.len())
                .min_by(|&a, &b| d2(p, &model[picked[a] as usize]).total_cmp(&d2(p, &model[picked[b] as usize])))
                .unwrap_or(0);
            let landed: [f64; 3] = std::array::from_fn(|k| moved[k] + fit.warped[near][k] - fit.rigid_moving[near][k]);
            let hit = (0..target.len()).min_by(|&a, &b| d2(&landed, &target[a]).total_cmp(&d2(&landed, &target[b])));
            (hit.map(|h| h as u32), Vec3::new(landed[0] as f32, landed[1] as f32, landed[2] as f32))
        })
        .unzip()
}

fn nonrigid_params() -> NonRigidParams {
    NonRigidParams { tolerance: 1e-5, max_iterations: 150, ..NonRigidParams::default() }
}

/// bel's CPD: rigid first (pycpd's defaults), then non-rigid on the moved samples.
fn bel_cpd(moving: &[[f64; 3]], model: &[[f64; 3]], target: &[[f64; 3]]) -> CliResult<CpdFit> {
    let geo = |e: bel::geometry::GeometryError| CliError::Failed(e.to_string());
    let rigid = cpd::rigid(moving, target, &RigidParams::default()).map_err(geo)?;
    let warped = cpd::nonrigid(&rigid.points, target, &nonrigid_params()).map_err(geo)?;
    Ok(CpdFit {
        rigid_model: model.iter().map(|&p| rigid.apply(p)).collect(),
        rigid_moving: rigid.points,
        warped: warped.points,
    })
}

/// pycpd on the same inputs, through `benches/peers/pycpd_register.py`; returns its fit and its
/// own timing (the Python start-up and JSON not counted).
fn pycpd(
    dir: &Path,
    name: &str,
    moving: &[[f64; 3]],
    model: &[[f64; 3]],
    target: &[[f64; 3]],
) -> CliResult<(CpdFit, f64)> {
    let p = nonrigid_params();
    let input = serde_json::json!({
        "moving": moving, "model": model, "target": target,
        "beta": p.beta, "lambda": p.lambda, "tolerance": p.tolerance, "max_iterations": p.max_iterations,
    });
    std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    let path = dir.join(format!("{name}.json"));
    std::fs::write(&path, input.to_string()).map_err(io_error(&path))?;
    let v = python_peer("pycpd_register.py", &[path.display().to_string()], "pycpd")?;
    let points = |key: &str| -> CliResult<Vec<[f64; 3]>> {
        serde_json::from_value(v[key].clone()).map_err(|e| CliError::Failed(format!("pycpd peer output {key}: {e}")))
    };
    let fit = CpdFit {
        rigid_model: points("rigid_model")?,
        rigid_moving: points("rigid_moving")?,
        warped: points("warped")?,
    };
    Ok((fit, v["seconds"].as_f64().unwrap_or(f64::NAN)))
}

pub fn run(a: RegistrationFigureArgs) -> CliResult<()> {
    let geo = |e: bel::geometry::GeometryError| CliError::Failed(e.to_string());
    let root = super::paths::data("registration/meshes");
    let thresholds: Vec<f64> = (0..=50).map(|i| f64::from(i) * 0.005).collect();
    let methods = if a.peer { &METHODS[..] } else { &METHODS[..2] };
    let mut rows = Vec::new();
    let mut panels = Vec::new();
    // One tick per registration task (a pair, whole or partial, one seed).
    let bar = crate::cli::progress((PAIRS.len() * 2 * a.seeds.len()) as u64)
        .with_style(ProgressStyle::with_template("{bar:30} {pos}/{len} tasks {elapsed} {msg}").expect("template"));
    for (pair, model_path, scan_path) in PAIRS {
        let model = read_mesh(root.join(model_path)).map_err(geo)?;
        let full = read_mesh(root.join(scan_path)).map_err(geo)?;
        let area = full.total_area();
        let all = cpd::mesh_points(&model);
        let picked = farthest_point_sampling(&model, a.cpd_points.min(model.vertices.len()), 0, Metric::Euclidean)
            .map_err(geo)?
            .vertices;
        let moving: Vec<[f64; 3]> = picked.iter().map(|&v| all[v as usize]).collect();
        for (variant, keep) in [("whole", 1.0), ("partial", a.keep)] {
            let mut curves: Vec<(String, Vec<f64>)> =
                methods.iter().map(|m| (m.to_string(), vec![0.0; thresholds.len()])).collect();
            for &seed in &a.seeds {
                bar.set_message(format!("{pair} {variant} seed {seed}"));
                let task: Task = make_task(&full, keep, seed)?;
                let target = cpd::mesh_points(&task.scan);
                let mut results: Vec<(Vec<Option<u32>>, Vec<Vec3>, f64)> = Vec::new();
                let t = Instant::now();
                let cc = register(
                    &Engine::cpu(),
                    &model,
                    &task.scan,
                    &CorrelatedParams { seed, ..CorrelatedParams::default() },
                )?;
                results.push((cc.correspondence, cc.deformed.vertices, t.elapsed().as_secs_f64()));
                // Timed alone, as pycpd's fit is: the landing on the scan comes after the clock.
                let t = Instant::now();
                let fit = bel_cpd(&moving, &all, &target)?;
                let seconds = t.elapsed().as_secs_f64();
                let (m, p) = cpd_landing(&all, &picked, &target, &fit);
                results.push((m, p, seconds));
                if a.peer {
                    let name = format!("{pair}_{variant}_{seed}");
                    let (fit, seconds) = pycpd(&a.out.join("pycpd"), &name, &moving, &all, &target)?;
                    let (m, p) = cpd_landing(&all, &picked, &target, &fit);
                    results.push((m, p, seconds));
                }
                let runs: Vec<(&[Option<u32>], &[Vec3])> =
                    results.iter().map(|(m, p, _)| (m.as_slice(), p.as_slice())).collect();
                let scores = score_many(&task, area, &runs)?;
                for (k, ((_, _, seconds), sc)) in results.into_iter().zip(scores).enumerate() {
                    for (c, &r) in curves[k].1.iter_mut().zip(&thresholds) {
                        *c += sc.share(r) / a.seeds.len() as f64;
                    }
                    let row = Row {
                        pair: pair.into(),
                        scan: variant.into(),
                        seed,
                        method: methods[k].into(),
                        seconds,
                        within_005: sc.share(0.05),
                        within_010: sc.share(0.1),
                        mean_error: sc.mean_error(),
                        false_missing: sc.false_missing,
                        false_present: sc.false_present,
                        fill_error: sc.fill_error,
                    };
                    bar.suspend(|| {
                        say!(
                            "{pair} {variant} seed {seed} {:<26} {:.3} within 0.05, {:.3} within 0.1, mean {:.4}, \
                         missing {}/{} wrong, fill-in error {}, {seconds:.2} s",
                            row.method,
                            row.within_005,
                            row.within_010,
                            row.mean_error,
                            row.false_missing,
                            row.false_present,
                            row.fill_error.map_or("-".into(), |e| format!("{e:.4}")),
                        )
                    });
                    rows.push(row);
                }
                bar.inc(1);
            }
            // A curve equal to a later one is drawn under it: say so in its label.
            for i in 0..curves.len() {
                if let Some(j) = (i + 1..curves.len()).find(|&j| curves[j].1 == curves[i].1) {
                    curves[i].0 = format!("{} (the same as {}, under it)", curves[i].0, curves[j].0);
                }
            }
            panels.push(Panel {
                caption: format!("{pair}, {variant} scan"),
                x_desc: "geodesic error / sqrt(area)".into(),
                y_desc: "share of correspondences within the error".into(),
                log_x: false,
                log_y: false,
                legend_low: true,
                curves: curves.into_iter().map(|(l, v)| (l, thresholds.iter().copied().zip(v).collect())).collect(),
            });
        }
    }
    bar.finish_and_clear();
    let title =
        "Unsupervised registration, scans shuffled, moved and (partial) cut: finger0 -> finger1, cactus0 -> cactus6";
    write_chart(&a.out.join("registration.svg"), &a.out.join("registration.png"), title, &panels)?;
    let doc = serde_json::json!({
        "figure": "Princeton-benchmark curves of correlated correspondence, CPD and pycpd",
        "machine": machine(),
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "results": rows,
    });
    write_outputs(&a.out, "registration", &doc, &rows)
}

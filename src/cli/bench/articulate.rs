//! `bel bench articulate`: articulated models against the number of parts on the cactus (4
//! poses), the finger (3 poses) and seeded generated objects: the reconstruction RMS of the
//! posed meshes from the rest pose and the parts, and the seconds; the generator's label
//! accuracy and joint errors over its seeds; with `--peer`, Dem Bones on the same meshes and
//! part counts (`benches/peers/dem_bones.py`, `pip install py-dem-bones`), rigid (one influence
//! per vertex, bel's model) and with four influences (linear blend skinning).

use std::path::PathBuf;

use clap::Args;
use serde::Serialize;

use bel::geometry::{TriMesh, ply};
use bel_host::articulate::generator::{GeneratorParams, generate};
use bel_host::articulate::score::score;
use bel_host::articulate::{ArticulateParams, articulate};

use super::{CliError, CliResult, machine, median_timed, python_peer, write_outputs};
use crate::cli::engine::EngineArgs;
use crate::cli::{chart, paths};

#[derive(Args, Debug)]
pub struct ArticulateBenchArgs {
    /// Part counts of the RMS curves.
    #[arg(long, value_delimiter = ',', default_values_t = [1usize, 2, 3, 4, 5, 6, 7, 8])]
    parts: Vec<usize>,
    /// Generated objects in the RMS curves (seeds 0..N).
    #[arg(long, default_value_t = 3)]
    curve_seeds: u64,
    /// Generated objects scored against their truth (seeds 0..N), with the true part count
    /// and with the count the score picks.
    #[arg(long, default_value_t = 20)]
    truth_seeds: u64,
    /// Timed repetitions per fit (the median is kept).
    #[arg(long, default_value_t = 3)]
    reps: usize,
    /// Also run Dem Bones on the same meshes and part counts.
    #[arg(long)]
    peer: bool,
    #[command(flatten)]
    engine: EngineArgs,
    /// Folder for bench_articulate.json, bench_articulate.csv of the curves and the chart bench_articulate.svg/.png.
    #[arg(long, default_value = "results")]
    pub(super) out: PathBuf,
}

#[derive(Serialize)]
struct CurveRow {
    dataset: String,
    method: String,
    parts: usize,
    vertices: usize,
    meshes: usize,
    /// RMS over every posed mesh's vertices.
    rms: f64,
    /// `rms` over the rest pose's bounding-box diagonal.
    rms_relative: f64,
    seconds: f64,
}

#[derive(Serialize)]
struct TruthRow {
    seed: u64,
    bones: usize,
    tree: bool,
    vertices: usize,
    accuracy: f64,
    worst_joint_error: f64,
    mean_joint_error: f64,
    chosen_parts: usize,
    chosen_accuracy: f64,
    seconds: f64,
}

fn size(m: &TriMesh) -> f64 {
    let (lo, hi) = m
        .vertices
        .iter()
        .fold((glam::Vec3::INFINITY, glam::Vec3::NEG_INFINITY), |(lo, hi), v| (lo.min(*v), hi.max(*v)));
    f64::from((hi - lo).length())
}

/// Every posed mesh's RMS pooled: `sqrt(mean_i rms_i^2)` over meshes 1..
fn pooled(rms: &[f64]) -> f64 {
    (rms[1..].iter().map(|r| r * r).sum::<f64>() / (rms.len() - 1).max(1) as f64).sqrt()
}

pub fn run(a: ArticulateBenchArgs) -> CliResult<()> {
    let engine = a.engine.engine()?;
    let dir = paths::data("registration/meshes");
    let read = |rel: &str| ply::read(dir.join(rel)).map_err(|e| CliError::Failed(format!("{rel}: {e}")));
    let mut datasets: Vec<(String, Vec<TriMesh>, Vec<PathBuf>)> = Vec::new();
    for (name, files) in [
        ("cactus", &["cactus/cactus0.ply", "cactus/cactus6.ply", "cactus/cactus12.ply", "cactus/cactus18.ply"][..]),
        ("finger", &["finger/finger0.ply", "finger/finger1.ply", "finger/finger_var.ply"][..]),
    ] {
        let meshes = files.iter().map(|f| read(f)).collect::<CliResult<Vec<_>>>()?;
        datasets.push((name.into(), meshes, files.iter().map(|f| dir.join(f)).collect()));
    }
    let scratch = std::env::temp_dir().join(format!("bel-bench-articulate-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).map_err(super::io_error(&scratch))?;
    for seed in 0..a.curve_seeds {
        let obj = generate(seed, &GeneratorParams::default())?;
        let mut files = Vec::new();
        for (i, m) in obj.meshes.iter().enumerate() {
            let p = scratch.join(format!("sim{seed}_{i}.ply"));
            ply::write(&p, m, ply::Encoding::Ascii).map_err(|e| CliError::Failed(e.to_string()))?;
            files.push(p);
        }
        datasets.push((format!("sim:{seed} ({} bones)", obj.bones), obj.meshes, files));
    }
    let mut rows = Vec::new();
    for (name, meshes, _) in &datasets {
        for &k in &a.parts {
            let params = ArticulateParams { parts: Some(k), ..ArticulateParams::default() };
            let (model, seconds) = median_timed(a.reps, false, || articulate(&engine, meshes, &params))?;
            let rms = pooled(&model.rms);
            say!("{name:<20} bel {k} parts: RMS {rms:.5} in {seconds:.3} s");
            rows.push(CurveRow {
                dataset: name.clone(),
                method: "bel (rigid parts, graph cuts)".into(),
                parts: k,
                vertices: meshes[0].vertices.len(),
                meshes: meshes.len(),
                rms,
                rms_relative: rms / size(&meshes[0]),
                seconds,
            });
        }
    }
    let mut peer_version = serde_json::Value::Null;
    if a.peer {
        let cases = serde_json::json!({
            "parts": a.parts,
            "influences": [1, 4],
            "iterations": 30,
            "datasets": datasets.iter().map(|(name, _, files)| serde_json::json!({"name": name, "meshes": files})).collect::<Vec<_>>(),
        });
        let cp = scratch.join("cases.json");
        std::fs::write(&cp, cases.to_string()).map_err(super::io_error(&cp))?;
        let doc = python_peer("dem_bones.py", &[cp.display().to_string()], "py-dem-bones")?;
        peer_version = doc["version"].clone();
        for r in doc["rows"].as_array().into_iter().flatten() {
            let name = r["dataset"].as_str().unwrap_or_default().to_string();
            let Some((_, meshes, _)) = datasets.iter().find(|d| d.0 == name) else { continue };
            let rms = r["rms"].as_f64().unwrap_or(f64::NAN);
            let influences = r["influences"].as_u64().unwrap_or(0);
            rows.push(CurveRow {
                dataset: name,
                method: format!("Dem Bones ({influences} influence{})", if influences == 1 { "" } else { "s" }),
                parts: r["parts"].as_u64().unwrap_or(0) as usize,
                vertices: meshes[0].vertices.len(),
                meshes: meshes.len(),
                rms,
                rms_relative: rms / size(&meshes[0]),
                seconds: r["seconds"].as_f64().unwrap_or(f64::NAN),
            });
        }
    }
    std::fs::remove_dir_all(&scratch).ok();
    let mut truth = Vec::new();
    for seed in 0..a.truth_seeds {
        let obj = generate(seed, &GeneratorParams::default())?;
        let params = ArticulateParams { parts: Some(obj.bones), ..ArticulateParams::default() };
        let t = std::time::Instant::now();
        let model = articulate(&engine, &obj.meshes, &params)?;
        let seconds = t.elapsed().as_secs_f64();
        let s = score(&model, &obj.labels, obj.bones, &obj.joints, obj.size);
        let chosen = articulate(&engine, &obj.meshes, &ArticulateParams::default())?;
        let cs = score(&chosen, &obj.labels, obj.bones, &obj.joints, obj.size);
        let errors: Vec<f64> = s.joint_errors.iter().map(|e| e.unwrap_or(f64::INFINITY)).collect();
        let row = TruthRow {
            seed,
            bones: obj.bones,
            tree: obj.tree,
            vertices: obj.labels.len(),
            accuracy: s.accuracy,
            worst_joint_error: s.worst_joint(),
            mean_joint_error: errors.iter().sum::<f64>() / errors.len().max(1) as f64,
            chosen_parts: chosen.parts(),
            chosen_accuracy: cs.accuracy,
            seconds,
        };
        say!(
            "sim:{seed:<3} {} bones: accuracy {:.4}, worst joint {:.4} of the size; score chose {} parts ({:.4})",
            row.bones,
            row.accuracy,
            row.worst_joint_error,
            row.chosen_parts,
            row.chosen_accuracy
        );
        truth.push(row);
    }
    let summary = (!truth.is_empty()).then(|| {
        let n = truth.len() as f64;
        serde_json::json!({
            "objects": truth.len(),
            "min_accuracy": truth.iter().map(|r| r.accuracy).fold(1.0, f64::min),
            "mean_accuracy": truth.iter().map(|r| r.accuracy).sum::<f64>() / n,
            "worst_joint_error": truth.iter().map(|r| r.worst_joint_error).fold(0.0, f64::max),
            "mean_joint_error": truth.iter().map(|r| r.mean_joint_error).sum::<f64>() / n,
            "part_count_right": truth.iter().filter(|r| r.chosen_parts == r.bones).count(),
        })
    });
    // The chart: the cactus, the finger and the first generated object (the rest are in the CSV).
    let panels: Vec<chart::Panel> = datasets
        .iter()
        .take(3)
        .map(|(name, _, _)| {
            let mut methods: Vec<String> = Vec::new();
            for r in rows.iter().filter(|r| &r.dataset == name) {
                if !methods.contains(&r.method) {
                    methods.push(r.method.clone());
                }
            }
            chart::Panel {
                caption: String::new(),
                x_desc: format!("{name}: parts"),
                y_desc: "reconstruction RMS / object size".into(),
                log_x: false,
                log_y: true,
                legend_low: false,
                curves: methods
                    .iter()
                    .map(|m| {
                        let pts = rows
                            .iter()
                            .filter(|r| &r.dataset == name && &r.method == m)
                            .map(|r| (r.parts as f64, r.rms_relative))
                            .collect();
                        (m.clone(), pts)
                    })
                    .collect(),
            }
        })
        .collect();
    chart::write_chart(
        &a.out.join("bench_articulate.svg"),
        &a.out.join("bench_articulate.png"),
        "Articulated models: reconstruction RMS of the posed meshes against the number of parts",
        &panels,
    )?;
    let doc = serde_json::json!({
        "bench": "articulate",
        "note": "bel: hard EM over rigid parts (graph-cut labels, Kabsch motions), reconstruction RMS of every posed mesh \
                 from the rest pose under its vertices' part motions, seconds per fit (median); Dem Bones: \
                 py-dem-bones solve_skinning, 30 iterations, with 1 influence per vertex (rigid, bel's model) and 4 \
                 (linear blend skinning), RMS of the LBS reconstruction; truth: generated objects with the true part \
                 count (accuracy under the best matching, joint errors over the object's size) and with the count \
                 the penalised score picks",
        "machine": machine(),
        "backend": engine.describe(),
        "peer_version": peer_version,
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "truth_summary": summary,
        "truth": truth,
        "results": rows,
    });
    write_outputs(&a.out, "bench_articulate", &doc, &rows)
}

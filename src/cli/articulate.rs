//! `bel articulate`: an articulated model (rigid parts, their motions, the skeleton) from
//! meshes of one object in several poses, or from a generated object with ground truth,
//! writing the labels, motions, skeleton, a coloured mesh, metrics and a picture.

use std::path::{Path, PathBuf};
use std::time::Instant;

use bel::geometry::{TriMesh, ply, read_mesh};
use bel_host::articulate::generator::{Articulated, GeneratorParams, generate};
use bel_host::articulate::score::score;
use bel_host::articulate::{ArticulateParams, ArticulatedModel, articulate};
use clap::Args;
use glam::{DVec3, Vec3};
use plotters::prelude::*;

use super::engine::EngineArgs;
use super::{CliError, CliResult, io_error};

#[derive(Args, Debug)]
pub struct ArticulateArgs {
    /// Meshes of one object in different poses (PLY, OBJ, OFF or STL), the first the rest pose,
    /// vertex i the same point in every one (STL numbers vertices by first use, so its poses
    /// need the same triangle order); or `sim:SEED` for a generated chain or tree of tubes with
    /// ground truth.
    #[arg(required = true, num_args = 1..)]
    pub meshes: Vec<String>,
    /// Number of parts; without it, chosen by the penalised score over 1..=--max-parts.
    #[arg(long)]
    pub parts: Option<usize>,
    /// Largest part count the score tries.
    #[arg(long, default_value_t = 8)]
    pub max_parts: usize,
    /// The score's penalty per part on the log RMS (0.1: a part must cut the RMS by 9.5%).
    #[arg(long, default_value_t = 0.1)]
    pub part_penalty: f64,
    /// Potts weight of a mesh edge between two parts (units of the data term).
    #[arg(long, default_value_t = 2.0)]
    pub smoothness: f64,
    /// sim: only: noise per coordinate as a fraction of the object's size.
    #[arg(long, default_value_t = 0.005)]
    pub noise: f64,
    /// sim: only: meshes to generate, the rest pose included.
    #[arg(long, default_value_t = 5)]
    pub poses: usize,
    #[command(flatten)]
    pub engine: EngineArgs,
    /// Folder for parts.csv, transforms.json, skeleton.json, parts.ply, metrics.json and parts.png.
    #[arg(long, default_value = "out/articulate")]
    pub out: PathBuf,
}

fn failed(path: &Path) -> impl FnOnce(bel::geometry::GeometryError) -> CliError + '_ {
    move |e| CliError::Failed(format!("{}: {e}", path.display()))
}

/// The meshes, and the generated object when the input is `sim:SEED`.
fn inputs(a: &ArticulateArgs) -> CliResult<(Vec<TriMesh>, Option<Articulated>)> {
    if let [only] = a.meshes.as_slice()
        && let Some(seed) = only.strip_prefix("sim:")
    {
        let seed: u64 =
            seed.parse().map_err(|_| CliError::Failed(format!("{only}: the seed is not a whole number")))?;
        let obj = generate(seed, &GeneratorParams { meshes: a.poses, noise: a.noise, ..GeneratorParams::default() })?;
        return Ok((obj.meshes.clone(), Some(obj)));
    }
    if a.meshes.len() < 2 {
        return Err(CliError::Failed("give at least two meshes (the rest pose first), or sim:SEED".into()));
    }
    let meshes = a
        .meshes
        .iter()
        .map(|p| read_mesh(Path::new(p)).map_err(failed(Path::new(p))))
        .collect::<CliResult<Vec<_>>>()?;
    Ok((meshes, None))
}

pub fn run(a: ArticulateArgs) -> CliResult<()> {
    let engine = a.engine.engine()?;
    super::writable_dir(&a.out)?;
    let (meshes, truth) = inputs(&a)?;
    let params = ArticulateParams {
        parts: a.parts,
        max_parts: a.max_parts,
        part_penalty: a.part_penalty,
        smoothness: a.smoothness,
        ..ArticulateParams::default()
    };
    let t = Instant::now();
    let model = articulate(&engine, &meshes, &params)?;
    let seconds = t.elapsed().as_secs_f64();
    let write = |name: &str, text: String| {
        let p = a.out.join(name);
        std::fs::write(&p, text).map_err(io_error(&p))
    };
    let mut csv = String::from("vertex,part\n");
    for (v, l) in model.labels.iter().enumerate() {
        csv.push_str(&format!("{v},{l}\n"));
    }
    write("parts.csv", csv)?;
    let json = |v: &serde_json::Value| format!("{}\n", serde_json::to_string_pretty(v).unwrap_or_default());
    write(
        "transforms.json",
        json(&serde_json::json!({
            "about": "motions[p][i] carries part p from the rest pose (mesh 0) to mesh i: x -> rotation x + translation, rotation row-major",
            "parts": model.parts(),
            "meshes": meshes.len(),
            "motions": model.motions,
        })),
    )?;
    write("skeleton.json", json(&serde_json::json!({ "joints": model.joints })))?;
    let colours: Vec<[u8; 3]> = model
        .labels
        .iter()
        .map(|&l| {
            let RGBColor(r, g, b) = palette(l);
            [r, g, b]
        })
        .collect();
    let pp = a.out.join("parts.ply");
    ply::write_coloured(&pp, &meshes[0], &colours, ply::Encoding::BinaryLittleEndian).map_err(failed(&pp))?;
    let mut metrics = serde_json::json!({
        "seconds": seconds,
        "vertices": model.labels.len(),
        "meshes": meshes.len(),
        "parts": model.parts(),
        "joints": model.joints.len(),
        "rms": model.rms,
        "iterations": model.iterations,
        "energy": model.energy,
        "selection": model.selection,
        "backend": engine.describe(),
    });
    if let Some(obj) = &truth {
        let s = score(&model, &obj.labels, obj.bones, &obj.joints, obj.size);
        metrics["truth"] = serde_json::json!({
            "parts": obj.bones,
            "tree": obj.tree,
            "size": obj.size,
            "label_accuracy": s.accuracy,
            "joint_errors": s.joint_errors,
            "worst_joint_error": if s.worst_joint().is_finite() { serde_json::json!(s.worst_joint()) } else { serde_json::Value::Null },
        });
        let dir = a.out.join("meshes");
        std::fs::create_dir_all(&dir).map_err(io_error(&dir))?;
        for (i, m) in meshes.iter().enumerate() {
            let p = dir.join(format!("pose{i}.ply"));
            ply::write(&p, m, ply::Encoding::BinaryLittleEndian).map_err(failed(&p))?;
        }
        let mut truth_csv = String::from("vertex,part\n");
        for (v, l) in obj.labels.iter().enumerate() {
            truth_csv.push_str(&format!("{v},{l}\n"));
        }
        write("truth.csv", truth_csv)?;
    }
    write("metrics.json", json(&metrics))?;
    let (svg, w, h) = picture(&meshes, &model)?;
    let png = super::plot::svg_to_png(&svg, w, h)?;
    write("parts.svg", svg)?;
    let png_path = a.out.join("parts.png");
    std::fs::write(&png_path, png).map_err(io_error(&png_path))?;
    say!(
        "{} parts, {} joints, RMS {:.4} (worst mesh) in {seconds:.2} s; wrote parts.csv, transforms.json, skeleton.json, parts.ply, metrics.json and parts.png in {}",
        model.parts(),
        model.joints.len(),
        model.rms.iter().copied().fold(0.0, f64::max),
        a.out.display()
    );
    Ok(())
}

/// A part's colour: the figures' palette, repeating.
fn palette(part: u32) -> RGBColor {
    super::chart::PALETTE[part as usize % super::chart::PALETTE.len()]
}

const PANEL: u32 = 600;
const TITLE: u32 = 40;
const CAPTION: u32 = 40;

fn draw_error(e: impl std::fmt::Display) -> CliError {
    CliError::Failed(format!("drawing the parts picture: {e}"))
}

/// One panel per mesh, all at one scale: its vertices coloured by part, back to front along
/// the view, seen along the rest pose's principal axes carried by the largest part's motion into
/// that mesh (so every panel shows the largest part from the same side); the skeleton
/// on top, black segments from each part's centroid to its joints (faint where a contact is
/// not in the skeleton's tree).
fn picture(meshes: &[TriMesh], model: &ArticulatedModel) -> CliResult<(String, u32, u32)> {
    let rest = &meshes[0].vertices;
    let (centre, [a, b]) = super::register::principal_view(rest);
    let (centre, a, b) = (centre.as_dvec3(), a.as_dvec3(), b.as_dvec3());
    let depth = a.cross(b);
    let k = model.parts();
    let mut centroids = vec![(DVec3::ZERO, 0usize); k];
    for (x, &l) in rest.iter().zip(&model.labels) {
        let c = &mut centroids[l as usize];
        c.0 += x.as_dvec3();
        c.1 += 1;
    }
    let centroids: Vec<DVec3> = centroids.iter().map(|(s, n)| *s / (*n).max(1) as f64).collect();
    // Each panel's view: the rest axes carried by the largest part's motion into that mesh.
    let anchor = (0..k).max_by_key(|&p| model.labels.iter().filter(|&&l| l as usize == p).count()).unwrap_or(0);
    let views: Vec<(DVec3, DVec3, DVec3, DVec3)> = (0..meshes.len())
        .map(|i| {
            let m = &model.motions[anchor][i];
            let r = m.matrix();
            (m.apply(centre), r * a, r * b, r * depth)
        })
        .collect();
    let project = |i: usize, p: DVec3| {
        let (c, ax, bx, _) = views[i];
        ((p - c).dot(ax), (p - c).dot(bx))
    };
    // One range for every panel, equal in x and y, so the meshes compare at one scale.
    let (mut lo, mut hi) = ((f64::INFINITY, f64::INFINITY), (f64::NEG_INFINITY, f64::NEG_INFINITY));
    for (i, m) in meshes.iter().enumerate() {
        for v in &m.vertices {
            let (x, y) = project(i, v.as_dvec3());
            lo = (lo.0.min(x), lo.1.min(y));
            hi = (hi.0.max(x), hi.1.max(y));
        }
    }
    let pad = 0.04 * (hi.0 - lo.0).max(hi.1 - lo.1).max(1e-9);
    let (xr, yr) = ((lo.0 - pad)..(hi.0 + pad), (lo.1 - pad)..(hi.1 + pad));
    let aspect = ((yr.end - yr.start) / (xr.end - xr.start)).clamp(0.3, 1.5);
    let cols = meshes.len().min(3) as u32;
    let rows = (meshes.len() as u32).div_ceil(cols);
    let panel_h = (f64::from(PANEL) * aspect) as u32 + CAPTION;
    let (w, h) = (cols * PANEL, rows * panel_h + TITLE);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_error)?;
        let (title, body) = root.split_vertically(TITLE);
        title
            .titled(
                &format!(
                    "{} parts and {} joints over {} meshes (mesh 0: rest pose)",
                    k,
                    model.joints.len(),
                    meshes.len()
                ),
                ("sans-serif", 24),
            )
            .map_err(draw_error)?;
        let panels = body.split_evenly((rows as usize, cols as usize));
        for (i, (area, mesh)) in panels.iter().zip(meshes).enumerate() {
            let dx = views[i].3;
            let c = views[i].0;
            let mut chart = ChartBuilder::on(area)
                .margin(10)
                .caption(format!("mesh {i} (RMS {:.3})", model.rms[i]), ("sans-serif", 18))
                .build_cartesian_2d(xr.clone(), yr.clone())
                .map_err(draw_error)?;
            let pts: Vec<DVec3> = mesh.vertices.iter().map(|v: &Vec3| v.as_dvec3()).collect();
            let mut order: Vec<usize> = (0..pts.len()).collect();
            order.sort_by(|&u, &v| (pts[u] - c).dot(dx).total_cmp(&(pts[v] - c).dot(dx)));
            chart
                .draw_series(
                    order.iter().map(|&v| Circle::new(project(i, pts[v]), 2, palette(model.labels[v]).filled())),
                )
                .map_err(draw_error)?;
            for j in &model.joints {
                let p = model.motions[j.parts[0] as usize][i].apply(DVec3::from_array(j.point));
                // The tree's joints solid; a contact the tree leaves out faint.
                let style = if j.in_tree { BLACK.stroke_width(3) } else { BLACK.mix(0.3).stroke_width(2) };
                for &part in &j.parts {
                    let q = model.motions[part as usize][i].apply(centroids[part as usize]);
                    chart.draw_series(LineSeries::new([project(i, q), project(i, p)], style)).map_err(draw_error)?;
                }
                chart.draw_series([Circle::new(project(i, p), 6, BLACK.filled())]).map_err(draw_error)?;
            }
        }
        root.present().map_err(draw_error)?;
    }
    Ok((svg, w, h))
}

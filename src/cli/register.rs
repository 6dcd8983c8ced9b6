//! `bel register`: correlated-correspondence registration of a model mesh to a scan mesh,
//! writing the dense correspondences, metrics, the deformed model, the scan completed from the
//! model where it lacks surface, and a picture.

use std::path::{Path, PathBuf};
use std::time::Instant;

use bel::geometry::{TriMesh, read_mesh, write_mesh};
use bel_host::registration::{CorrelatedParams, register};
use clap::Args;
use glam::Vec3;
use plotters::prelude::*;

use super::engine::EngineArgs;
use super::{CliError, CliResult, io_error};

#[derive(Args, Debug)]
pub struct RegisterArgs {
    /// Model mesh (PLY, OBJ, OFF or STL).
    pub model: PathBuf,
    /// Scan mesh (PLY, OBJ, OFF or STL), in any pose and vertex order; a file without faces is
    /// a point cloud, registered through its points' nearest neighbours.
    pub scan: PathBuf,
    /// Model points sampled as MRF nodes.
    #[arg(long, default_value_t = 300)]
    pub samples: usize,
    #[command(flatten)]
    pub engine: EngineArgs,
    /// Folder for the correspondences, the registered mesh and metrics.json.
    #[arg(long, default_value = "out/register")]
    pub out: PathBuf,
}

fn mesh(path: &Path) -> CliResult<TriMesh> {
    read_mesh(path).map_err(|e| CliError::Failed(format!("{}: {e}", path.display())))
}

pub fn run(a: RegisterArgs) -> CliResult<()> {
    let engine = a.engine.engine()?;
    super::writable_dir(&a.out)?;
    let (model, scan) = (mesh(&a.model)?, mesh(&a.scan)?);
    let params = CorrelatedParams { samples: a.samples, ..CorrelatedParams::default() };
    let t = Instant::now();
    let reg = register(&engine, &model, &scan, &params)?;
    let seconds = t.elapsed().as_secs_f64();
    let mut csv = String::from("model_vertex,scan_vertex\n");
    // A model vertex the scan lacks has an empty scan_vertex.
    for (i, s) in reg.correspondence.iter().enumerate() {
        match s {
            Some(s) => csv.push_str(&format!("{i},{s}\n")),
            None => csv.push_str(&format!("{i},\n")),
        }
    }
    let cp = a.out.join("correspondences.csv");
    std::fs::write(&cp, csv).map_err(io_error(&cp))?;
    let metrics = serde_json::json!({
        "seconds": seconds,
        "samples": reg.samples.len(),
        "bp_iterations": reg.bp_iterations,
        "energy": reg.energy,
        "missing_samples": reg.sample_matches.iter().filter(|m| m.is_none()).count(),
        "missing_vertices": reg.correspondence.iter().filter(|m| m.is_none()).count(),
        "backend": engine.describe(),
    });
    let mp = a.out.join("metrics.json");
    let text = serde_json::to_string_pretty(&metrics).map_err(|e| CliError::Failed(format!("metrics: {e}")))?;
    std::fs::write(&mp, &text).map_err(io_error(&mp))?;
    let dp = a.out.join("deformed.ply");
    write_mesh(&dp, &reg.deformed).map_err(|e| CliError::Failed(format!("{}: {e}", dp.display())))?;
    let fp = a.out.join("completed.ply");
    write_mesh(&fp, &reg.completed).map_err(|e| CliError::Failed(format!("{}: {e}", fp.display())))?;
    let pp = a.out.join("correspondence.png");
    let name = |p: &std::path::Path| {
        p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned())
    };
    let png = picture((&name(&a.model), &model), (&name(&a.scan), &scan), &reg.correspondence)?;
    std::fs::write(&pp, png).map_err(io_error(&pp))?;
    say!(
        "wrote correspondences.csv, metrics.json, deformed.ply, completed.ply and correspondence.png in {}",
        a.out.display()
    );
    Ok(())
}

const WIDTH: u32 = 1600;
const HEIGHT: u32 = 800;
const UNMATCHED: RGBColor = RGBColor(200, 200, 200);

/// The two leading principal axes of a point cloud (power iteration on the covariance), each
/// signed so the cloud's third moment along it is positive: a view that does not depend on the
/// pose the points came in.
pub(super) fn principal_view(points: &[Vec3]) -> (Vec3, [Vec3; 2]) {
    let n = points.len().max(1) as f32;
    let c = points.iter().copied().sum::<Vec3>() / n;
    let mut cov = glam::Mat3::ZERO;
    for p in points {
        let d = *p - c;
        cov += glam::Mat3::from_cols(d * d.x, d * d.y, d * d.z);
    }
    let mut axes = [Vec3::X, Vec3::Y];
    for k in 0..2 {
        let mut v = if k == 0 { Vec3::new(1.0, 0.7, 0.3) } else { Vec3::new(-0.3, 1.0, 0.6) };
        for _ in 0..200 {
            if k == 1 {
                v -= axes[0] * v.dot(axes[0]);
            }
            v = (cov * v).normalize_or(Vec3::Y);
        }
        if k == 1 {
            v = (v - axes[0] * v.dot(axes[0])).normalize_or(axes[0].any_orthonormal_vector());
        }
        let skew: f32 = points.iter().map(|p| (*p - c).dot(v).powi(3)).sum();
        axes[k] = if skew < 0.0 { -v } else { v };
    }
    (c, axes)
}

fn project(points: &[Vec3]) -> Vec<(f64, f64)> {
    let (c, [a, b]) = principal_view(points);
    points.iter().map(|p| (f64::from((*p - c).dot(a)), f64::from((*p - c).dot(b)))).collect()
}

/// A smooth colour of position: the model's normalised principal coordinates as RGB.
fn colours(points: &[Vec3]) -> Vec<RGBColor> {
    let (c, [a, b]) = principal_view(points);
    let third = a.cross(b);
    let coords: Vec<[f32; 3]> =
        points.iter().map(|p| [(*p - c).dot(a), (*p - c).dot(b), (*p - c).dot(third)]).collect();
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for q in &coords {
        for i in 0..3 {
            lo[i] = lo[i].min(q[i]);
            hi[i] = hi[i].max(q[i]);
        }
    }
    coords
        .iter()
        .map(|q| {
            let ch = |i: usize| (40.0 + 200.0 * (q[i] - lo[i]) / (hi[i] - lo[i]).max(1e-12)) as u8;
            RGBColor(ch(0), ch(1), ch(2))
        })
        .collect()
}

fn draw_error(e: impl std::fmt::Display) -> CliError {
    CliError::Failed(format!("drawing the correspondence picture: {e}"))
}

/// Model (left) coloured by position and scan (right) coloured through the correspondence,
/// each projected onto its own principal plane and captioned with its file and role; drawn as
/// SVG and rasterised as every figure is ([`super::plot::svg_to_png`]).
fn picture(
    (model_name, model): (&str, &TriMesh),
    (scan_name, scan): (&str, &TriMesh),
    corr: &[Option<u32>],
) -> CliResult<Vec<u8>> {
    let model_colours = colours(&model.vertices);
    let mut scan_colours = vec![UNMATCHED; scan.vertices.len()];
    for (m, s) in corr.iter().enumerate() {
        if let Some(c) = s.and_then(|s| scan_colours.get_mut(s as usize)) {
            *c = model_colours[m];
        }
    }
    let matched = corr.iter().filter(|c| c.is_some()).count();
    let captions = [
        format!("model {model_name}: coloured by position"),
        format!(
            "scan {scan_name}: coloured through the matches ({matched} of {} model vertices; grey: none)",
            corr.len()
        ),
    ];
    let panels = [(project(&model.vertices), model_colours), (project(&scan.vertices), scan_colours)];
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_error)?;
        let root = root.titled("correlated correspondence", ("sans-serif", 30)).map_err(draw_error)?;
        for ((area, (xy, cols)), caption) in root.split_evenly((1, 2)).iter().zip(&panels).zip(&captions) {
            let r = xy.iter().fold(1e-9f64, |m, p| m.max(p.0.abs()).max(p.1.abs())) * 1.05;
            let mut chart = ChartBuilder::on(area)
                .margin(20)
                .caption(caption, ("sans-serif", 20))
                .build_cartesian_2d(-r..r, -r..r)
                .map_err(draw_error)?;
            // Unmatched points first, so matched colours stay on top.
            let mut order: Vec<usize> = (0..xy.len()).collect();
            order.sort_by_key(|&i| cols[i] != UNMATCHED);
            chart.draw_series(order.iter().map(|&i| Circle::new(xy[i], 3, cols[i].filled()))).map_err(draw_error)?;
        }
        root.present().map_err(draw_error)?;
    }
    super::plot::svg_to_png(&svg, WIDTH, HEIGHT)
}

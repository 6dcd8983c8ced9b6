//! `bel figure registration`: the Princeton-benchmark curve (share of correspondences within a
//! geodesic error, in units of sqrt(scan area)) for correlated correspondence and for
//! non-rigid CPD on the bundled finger and cactus pose pairs. The two meshes of a pair share
//! their connectivity, so vertex i of one is vertex i of the other: the scan's vertices are
//! shuffled and the scan rotated and moved at random, so nothing can lean on the order or on a
//! pre-alignment, and the truth is kept aside for scoring.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use glam::{Quat, Vec3};
use rayon::prelude::*;
use serde::Serialize;

use bel::Engine;
use bel::geometry::cpd::{self, NonRigidParams, RigidParams};
use bel::geometry::sampling::{Metric, farthest_point_sampling};
use bel::geometry::{EdgeGraph, TriMesh, read_mesh};
use bel::registration::{CorrelatedParams, register};

use super::bench::{machine, write_outputs};
use super::chart::{Panel, write_chart};
use super::{CliError, CliResult};

#[derive(Args, Debug)]
pub struct RegistrationFigureArgs {
    /// Seeds of the shuffle and the rigid motion, per pair.
    #[arg(long, value_delimiter = ',', default_values_t = [11u64, 12, 13, 14])]
    seeds: Vec<u64>,
    /// Model points CPD moves (farthest-point samples; every vertex follows its nearest one).
    #[arg(long, default_value_t = 1000)]
    cpd_points: usize,
    #[arg(long, default_value = "out/registration")]
    out: PathBuf,
}

#[derive(Serialize)]
struct Row {
    pair: String,
    seed: u64,
    method: String,
    seconds: f64,
    within_005: f64,
    within_010: f64,
    mean_error: f64,
}

const PAIRS: [(&str, &str, &str); 2] =
    [("finger", "finger/finger0.ply", "finger/finger1.ply"), ("cactus", "cactus/cactus0.ply", "cactus/cactus6.ply")];

/// The scan with its vertices in a seeded random order, rotated by a random rotation and moved
/// by about its own size; `truth[i]` is the new index of vertex `i`.
fn shuffle_and_move(mesh: &TriMesh, seed: u64) -> bel::Result<(TriMesh, Vec<u32>)> {
    let n = mesh.vertices.len();
    let u = Engine::cpu().uniforms(seed, 0, 0, n + 7)?;
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        order.swap(i, ((u[i] * (i + 1) as f32) as usize).min(i));
    }
    let mut truth = vec![0u32; n];
    for (new, &old) in order.iter().enumerate() {
        truth[old] = new as u32;
    }
    let r = &u[n..];
    let rot = Quat::from_xyzw(r[0] - 0.5, r[1] - 0.5, r[2] - 0.5, r[3] - 0.5).normalize();
    let (lo, hi) = mesh
        .vertices
        .iter()
        .fold((Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)), |(a, b), v| (a.min(*v), b.max(*v)));
    let shift = (hi - lo).length() * (Vec3::new(r[4], r[5], r[6]) - 0.5);
    let vertices = order.iter().map(|&old| rot * mesh.vertices[old] + shift).collect();
    let faces = mesh.faces.iter().map(|f| f.map(|v| truth[v as usize])).collect();
    Ok((TriMesh { vertices, faces }, truth))
}

/// Geodesic error of every model vertex's match, in units of sqrt(scan area).
fn errors(scan: &TriMesh, graph: &EdgeGraph, truth: &[u32], matched: &[u32]) -> Vec<f64> {
    let unit = scan.total_area().sqrt();
    (0..matched.len())
        .into_par_iter()
        .map(|i| graph.distances(&[truth[i]]).map_or(f64::INFINITY, |d| d[matched[i] as usize] / unit))
        .collect()
}

fn share(errors: &[f64], r: f64) -> f64 {
    errors.iter().filter(|&&e| e <= r).count() as f64 / errors.len().max(1) as f64
}

/// Non-rigid CPD of `samples` model points onto every scan vertex (rigid first); every model
/// vertex then moves as its nearest sample did and takes the scan vertex nearest to where it
/// lands.
fn cpd_correspondence(model: &TriMesh, scan: &TriMesh, samples: usize) -> CliResult<Vec<u32>> {
    let geo = |e: bel::geometry::GeometryError| CliError::Usage(e.to_string());
    let picked =
        farthest_point_sampling(model, samples.min(model.vertices.len()), 0, Metric::Euclidean).map_err(geo)?.vertices;
    let all = cpd::mesh_points(model);
    let moving: Vec<[f64; 3]> = picked.iter().map(|&v| all[v as usize]).collect();
    let target = cpd::mesh_points(scan);
    let rigid = cpd::rigid(&moving, &target, &RigidParams::default()).map_err(geo)?;
    let params = NonRigidParams { tolerance: 1e-5, max_iterations: 150, ..NonRigidParams::default() };
    let warped = cpd::nonrigid(&rigid.points, &target, &params).map_err(geo)?;
    let d2 = |a: &[f64; 3], b: &[f64; 3]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>();
    Ok(all
        .par_iter()
        .map(|p| {
            let near = (0..moving.len()).min_by(|&a, &b| d2(p, &moving[a]).total_cmp(&d2(p, &moving[b]))).unwrap_or(0);
            let moved = rigid.apply(*p);
            let shift: [f64; 3] = std::array::from_fn(|k| warped.points[near][k] - rigid.points[near][k]);
            let landed: [f64; 3] = std::array::from_fn(|k| moved[k] + shift[k]);
            (0..target.len()).min_by(|&a, &b| d2(&landed, &target[a]).total_cmp(&d2(&landed, &target[b]))).unwrap_or(0)
                as u32
        })
        .collect())
}

pub fn run(a: RegistrationFigureArgs) -> CliResult<()> {
    let geo = |e: bel::geometry::GeometryError| CliError::Usage(e.to_string());
    let root = Path::new("data/registration/meshes");
    let thresholds: Vec<f64> = (0..=50).map(|i| f64::from(i) * 0.005).collect();
    let mut rows = Vec::new();
    let mut panels = Vec::new();
    for (pair, model_path, scan_path) in PAIRS {
        let model = read_mesh(root.join(model_path)).map_err(geo)?;
        let full = read_mesh(root.join(scan_path)).map_err(geo)?;
        let mut curves: Vec<(String, Vec<f64>)> =
            vec![("correlated correspondence".into(), vec![0.0; thresholds.len()])];
        curves.push(("non-rigid CPD".into(), vec![0.0; thresholds.len()]));
        for &seed in &a.seeds {
            let (scan, truth) = shuffle_and_move(&full, seed)?;
            let graph = EdgeGraph::new(&scan).map_err(geo)?;
            let t = Instant::now();
            let cc =
                register(&Engine::cpu(), &model, &scan, &CorrelatedParams { seed, ..CorrelatedParams::default() })?;
            let cc_s = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let cpd = cpd_correspondence(&model, &scan, a.cpd_points)?;
            let cpd_s = t.elapsed().as_secs_f64();
            for (k, (method, matched, seconds)) in
                [("correlated correspondence", &cc.correspondence, cc_s), ("non-rigid CPD", &cpd, cpd_s)]
                    .into_iter()
                    .enumerate()
            {
                let e = errors(&scan, &graph, &truth, matched);
                for (c, &r) in curves[k].1.iter_mut().zip(&thresholds) {
                    *c += share(&e, r) / a.seeds.len() as f64;
                }
                let row = Row {
                    pair: pair.into(),
                    seed,
                    method: method.into(),
                    seconds,
                    within_005: share(&e, 0.05),
                    within_010: share(&e, 0.1),
                    mean_error: e.iter().sum::<f64>() / e.len() as f64,
                };
                println!(
                    "{pair} seed {seed} {method:<26} {:.3} within 0.05, {:.3} within 0.1, mean {:.4}, {seconds:.2} s",
                    row.within_005, row.within_010, row.mean_error
                );
                rows.push(row);
            }
        }
        panels.push(Panel {
            x_desc: format!("{pair}: geodesic error / sqrt(area)"),
            y_desc: "share of correspondences within the error".into(),
            log_x: false,
            log_y: false,
            legend_low: true,
            curves: curves.into_iter().map(|(l, v)| (l, thresholds.iter().copied().zip(v).collect())).collect(),
        });
    }
    let title = "Unsupervised registration, scans shuffled and rigidly moved: finger0 -> finger1, cactus0 -> cactus6";
    write_chart(&a.out.join("registration.svg"), &a.out.join("registration.png"), title, &panels)?;
    let doc = serde_json::json!({
        "figure": "Princeton-benchmark curves of correlated correspondence and CPD",
        "machine": machine(),
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "results": rows,
    });
    write_outputs(&a.out.join("registration.json"), &doc, &rows)
}

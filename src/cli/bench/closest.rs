//! `bel bench closest`: closest-point queries per second on the bundled meshes, through the
//! BVH, per backend and query count; with `--peer`, parry3d's `TriMesh::project_point` on the
//! same meshes and queries (`benches/peers/parry_closest`, built on its own, not a dependency
//! of bel).

use std::path::{Path, PathBuf};

use clap::Args;
use glam::Vec3;
use serde::Serialize;

use bel::Engine;
use bel::geometry::{MeshBvh, ply};

use super::{CliError, CliResult, Which, bench_engines, machine, median_timed, write_outputs};

#[derive(Args, Debug)]
pub struct ClosestBenchArgs {
    /// Meshes under data/registration/meshes (or paths).
    #[arg(long, value_delimiter = ',', default_values_t = ["finger/finger0.ply", "cactus/cactus0.ply"].map(String::from))]
    meshes: Vec<String>,
    /// Query counts (uniform in the mesh's box grown by a fifth).
    #[arg(long, value_delimiter = ',', default_values_t = [1_000usize, 100_000, 1_000_000])]
    queries: Vec<usize>,
    /// Backends to measure.
    #[arg(long, value_enum, default_value = "all")]
    backend: Which,
    /// CPU thread counts to measure.
    #[arg(long, value_delimiter = ',', default_values_t = super::default_threads())]
    threads: Vec<usize>,
    /// Timed repetitions per case (the median is kept), after one warm-up.
    #[arg(long, default_value_t = 5)]
    reps: usize,
    /// Also run parry3d on the same meshes and queries (needs cargo; builds the peer once).
    #[arg(long)]
    peer: bool,
    /// Folder for bench_closest.json and bench_closest.csv.
    #[arg(long, default_value = "results")]
    pub(super) out: PathBuf,
}

#[derive(Serialize)]
struct ClosestRow {
    mesh: String,
    faces: usize,
    bvh_depth: usize,
    backend: String,
    queries: usize,
    seconds: f64,
    queries_per_second: f64,
}

fn mesh_path(name: &str) -> PathBuf {
    let p = Path::new(name);
    if p.exists() { p.to_path_buf() } else { crate::cli::paths::data("registration/meshes").join(name) }
}

/// `n` seeded queries in the box grown by a fifth on every side.
fn queries(bvh: &MeshBvh, n: usize) -> bel::Result<Vec<Vec3>> {
    let (lo, hi) = bvh.bounds();
    let (lo, hi) = (lo - (hi - lo) * 0.2, hi + (hi - lo) * 0.2);
    let u = Engine::cpu().uniforms(7, 0, 0, 3 * n)?;
    Ok(u.chunks(3).map(|c| lo + (hi - lo) * Vec3::new(c[0], c[1], c[2])).collect())
}

/// The peer's seconds per case, keyed by (mesh, queries): it reads the mesh as OBJ and the
/// queries as raw little-endian f32 triples that bel writes to a scratch folder.
fn peer_seconds(cases: &[(String, bel::geometry::TriMesh, Vec<Vec3>)], reps: usize) -> CliResult<Vec<f64>> {
    let dir = std::env::temp_dir().join(format!("bel-closest-peer-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(super::io_error(&dir))?;
    let manifest = crate::cli::paths::peer("parry_closest/Cargo.toml");
    let mut out = Vec::new();
    for (i, (_, mesh, qs)) in cases.iter().enumerate() {
        let obj = dir.join(format!("mesh{i}.obj"));
        bel::geometry::obj::write(&obj, mesh).map_err(|e| CliError::Failed(e.to_string()))?;
        let raw = dir.join(format!("queries{i}.f32"));
        let bytes: Vec<u8> = qs.iter().flat_map(|q| q.to_array()).flat_map(f32::to_le_bytes).collect();
        std::fs::write(&raw, bytes).map_err(super::io_error(&raw))?;
        let run = std::process::Command::new("cargo")
            .args(["run", "--release", "--quiet", "--manifest-path"])
            .arg(&manifest)
            .arg("--")
            .arg(&obj)
            .arg(&raw)
            .arg(reps.to_string())
            .output()
            .map_err(|e| CliError::Failed(format!("running the parry3d peer: {e}")))?;
        if !run.status.success() {
            return Err(CliError::Failed(format!("parry3d peer failed: {}", String::from_utf8_lossy(&run.stderr))));
        }
        let text = String::from_utf8_lossy(&run.stdout);
        let seconds = text
            .lines()
            .find_map(|l| l.strip_prefix("seconds "))
            .and_then(|s| s.trim().parse::<f64>().ok())
            .ok_or_else(|| CliError::Failed(format!("parry3d peer printed no time: {text}")))?;
        out.push(seconds);
    }
    std::fs::remove_dir_all(&dir).ok();
    Ok(out)
}

pub fn run(a: ClosestBenchArgs) -> CliResult<()> {
    let (engines, gpu_error) = bench_engines(a.backend, &a.threads)?;
    let mut rows = Vec::new();
    let mut peer_cases = Vec::new();
    for name in &a.meshes {
        let mesh = ply::read(mesh_path(name)).map_err(|e| CliError::Failed(e.to_string()))?;
        let bvh = MeshBvh::build(&mesh).map_err(|e| CliError::Failed(e.to_string()))?;
        for &n in &a.queries {
            let qs = queries(&bvh, n)?;
            for (engine, _) in &engines {
                let (_, seconds) = median_timed(a.reps, true, || engine.closest_points(&bvh, &qs))?;
                let row = ClosestRow {
                    mesh: name.clone(),
                    faces: mesh.faces.len(),
                    bvh_depth: bvh.depth(),
                    backend: engine.describe(),
                    queries: n,
                    seconds,
                    queries_per_second: n as f64 / seconds,
                };
                say!(
                    "{:<22} {:<40} {:>8} queries {:>14.0} queries/s",
                    row.mesh,
                    row.backend,
                    n,
                    row.queries_per_second
                );
                rows.push(row);
            }
            if a.peer {
                peer_cases.push((name.clone(), mesh.clone(), qs));
            }
        }
    }
    if a.peer {
        let times = peer_seconds(&peer_cases, a.reps)?;
        for ((name, mesh, qs), seconds) in peer_cases.iter().zip(times) {
            let row = ClosestRow {
                mesh: name.clone(),
                faces: mesh.faces.len(),
                bvh_depth: 0,
                backend: "parry3d TriMesh::project_point (1 thread)".into(),
                queries: qs.len(),
                seconds,
                queries_per_second: qs.len() as f64 / seconds,
            };
            say!(
                "{:<22} {:<40} {:>8} queries {:>14.0} queries/s",
                row.mesh,
                row.backend,
                row.queries,
                row.queries_per_second
            );
            rows.push(row);
        }
    }
    let doc = serde_json::json!({
        "bench": "closest",
        "note": "closest point on the mesh per query through bel's BVH (depth-first, nearer child first; CPU twin \
                 with rayon, GPU one query per invocation, end to end per call with upload and read-back); parry3d: \
                 TriMesh::project_point with solid = false, one thread, same queries",
        "machine": machine(),
        "gpu_error": gpu_error,
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "results": rows,
    });
    write_outputs(&a.out, "bench_closest", &doc, &rows)
}

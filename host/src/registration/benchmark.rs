//! The evaluation protocol of registration (shared by the tests and `bel figure registration`):
//! the bundled pose pairs share their connectivity, so vertex i of one is vertex i of the other.
//! A task is made from the second mesh by shuffling its vertex order, moving it by a random
//! rotation and translation and, for a partial scan, cutting a part away; the truth is kept aside
//! and every model vertex's match is scored by its geodesic distance on the scan to the true
//! vertex, in units of sqrt(area) (the Princeton benchmark's normalisation).

use bel_geometry::geodesic::EdgeGraph;
use bel_geometry::mesh::TriMesh;
use glam::{Quat, Vec3};
use rayon::prelude::*;

use crate::runtime::{Engine, Result, invalid};

/// A registration task made from a mesh whose vertex i is the model's vertex i.
#[derive(Clone, Debug)]
pub struct Task {
    pub scan: TriMesh,
    /// `truth[i]`: the scan vertex of model vertex `i`, `None` where it was cut away.
    pub truth: Vec<Option<u32>>,
    /// Where the cut-away vertices are in the scan's frame (the truth for filling in), indexed
    /// like the model; the kept vertices' entries equal their scan positions.
    pub moved: Vec<Vec3>,
}

/// The mesh without the part beyond `keep` of the way from its centroid to its farthest vertex
/// (the end of a finger, a cactus arm); `keep >= 1` keeps everything. `index[i]` is the new
/// index of vertex `i`, if kept; faces with a removed corner go.
pub fn cut(mesh: &TriMesh, keep: f32) -> (TriMesh, Vec<Option<u32>>) {
    let n = mesh.vertices.len().max(1) as f32;
    let c = mesh.vertices.iter().copied().sum::<Vec3>() / n;
    let far = mesh.vertices.iter().copied().max_by(|a, b| a.distance(c).total_cmp(&b.distance(c))).unwrap_or(c);
    let d = (far - c).normalize_or_zero();
    let limit = keep * (far - c).length();
    let mut index = vec![None; mesh.vertices.len()];
    let mut vertices = Vec::new();
    for (i, v) in mesh.vertices.iter().enumerate() {
        if keep >= 1.0 || (*v - c).dot(d) <= limit {
            index[i] = Some(vertices.len() as u32);
            vertices.push(*v);
        }
    }
    let faces = mesh
        .faces
        .iter()
        .filter_map(|f| Some([index[f[0] as usize]?, index[f[1] as usize]?, index[f[2] as usize]?]))
        .collect();
    (TriMesh { vertices, faces }, index)
}

/// The task from `mesh`: cut at `keep` (1 for a whole scan), vertices in a seeded random order
/// (Philox stream 0 of `seed`), rotated by a random rotation and moved by about the mesh's size.
pub fn make_task(mesh: &TriMesh, keep: f32, seed: u64) -> Result<Task> {
    let (part, index) = cut(mesh, keep);
    if part.faces.is_empty() {
        return Err(invalid(format!("registration task: keep = {keep} leaves no faces")));
    }
    let n = part.vertices.len();
    let u = Engine::cpu().uniforms(seed, 0, 0, n + 7)?;
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        order.swap(i, ((u[i] * (i + 1) as f32) as usize).min(i));
    }
    let mut new_of = vec![0u32; n];
    for (new, &old) in order.iter().enumerate() {
        new_of[old] = new as u32;
    }
    let r = &u[n..];
    let rot = Quat::from_xyzw(r[0] - 0.5, r[1] - 0.5, r[2] - 0.5, r[3] - 0.5).normalize();
    let (lo, hi) = mesh
        .vertices
        .iter()
        .fold((Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)), |(a, b), v| (a.min(*v), b.max(*v)));
    let shift = (hi - lo).length() * (Vec3::new(r[4], r[5], r[6]) - 0.5);
    let vertices = order.iter().map(|&old| rot * part.vertices[old] + shift).collect();
    let faces = part.faces.iter().map(|f| f.map(|v| new_of[v as usize])).collect();
    let truth = index.iter().map(|i| i.map(|i| new_of[i as usize])).collect();
    let moved = mesh.vertices.iter().map(|&v| rot * v + shift).collect();
    Ok(Task { scan: TriMesh { vertices, faces }, truth, moved })
}

/// How well a registration did on a task.
#[derive(Clone, Debug)]
pub struct Score {
    /// Geodesic error of every kept model vertex's match (missing or off the scan's component:
    /// infinite), in units of sqrt(the uncut mesh's area).
    pub errors: Vec<f64>,
    /// Kept model vertices declared missing.
    pub false_missing: usize,
    /// Cut-away model vertices given a scan vertex anyway.
    pub false_present: usize,
    /// Mean distance of the cut-away vertices' filled-in positions to where they truly are, in
    /// units of sqrt(area); `None` when nothing was cut away.
    pub fill_error: Option<f64>,
}

impl Score {
    /// Share of the kept vertices within `r` sqrt(area) of the truth.
    pub fn share(&self, r: f64) -> f64 {
        self.errors.iter().filter(|&&e| e <= r).count() as f64 / self.errors.len().max(1) as f64
    }

    /// Mean error over the kept vertices matched to something (missing ones left out).
    pub fn mean_error(&self) -> f64 {
        let finite: Vec<f64> = self.errors.iter().copied().filter(|e| e.is_finite()).collect();
        finite.iter().sum::<f64>() / finite.len().max(1) as f64
    }
}

/// Scores `matched` (a scan vertex per model vertex, `None` for missing) and the filled-in
/// positions `placed` (per model vertex) against the task; `area` is the uncut mesh's area.
pub fn score(task: &Task, area: f64, matched: &[Option<u32>], placed: &[Vec3]) -> Result<Score> {
    Ok(score_many(task, area, &[(matched, placed)])?.swap_remove(0))
}

/// [`score`] of several registrations of one task (methods side by side), with one geodesic
/// search per kept vertex for all of them.
pub fn score_many(task: &Task, area: f64, runs: &[(&[Option<u32>], &[Vec3])]) -> Result<Vec<Score>> {
    let n = task.truth.len();
    if runs.iter().any(|(matched, placed)| matched.len() != n || placed.len() != n) {
        return Err(invalid("registration score: one match and one position per model vertex"));
    }
    let graph = EdgeGraph::new(&task.scan).map_err(|e| invalid(format!("registration score: {e}")))?;
    let unit = area.sqrt();
    let kept: Vec<usize> = (0..n).filter(|&i| task.truth[i].is_some()).collect();
    // Per kept vertex, each run's geodesic error.
    let per_vertex: Vec<Vec<f64>> = kept
        .par_iter()
        .map(|&i| {
            let t = task.truth[i].unwrap_or(0);
            let distances = runs.iter().any(|(m, _)| m[i].is_some()).then(|| graph.distances(&[t]).ok()).flatten();
            runs.iter()
                .map(|(matched, _)| match (matched[i], &distances) {
                    (Some(m), Some(d)) => d[m as usize] / unit,
                    _ => f64::INFINITY,
                })
                .collect()
        })
        .collect();
    let cut: Vec<usize> = (0..n).filter(|&i| task.truth[i].is_none()).collect();
    Ok(runs
        .iter()
        .enumerate()
        .map(|(r, (matched, placed))| {
            let errors = per_vertex.iter().map(|e| e[r]).collect();
            let false_missing = kept.iter().filter(|&&i| matched[i].is_none()).count();
            let false_present = cut.iter().filter(|&&i| matched[i].is_some()).count();
            let fill_error = (!cut.is_empty()).then(|| {
                cut.iter().map(|&i| f64::from(placed[i].distance(task.moved[i]))).sum::<f64>() / cut.len() as f64 / unit
            });
            Score { errors, false_missing, false_present, fill_error }
        })
        .collect())
}

//! Articulated object models from registered meshes (the seed's section 2.3, second task:
//! Anguelov, Koller, Pang, Srinivasan and Thrun, "Recovering articulated object models from 3D
//! range data", UAI 2004). Several meshes of one object in different poses, vertex `i` the same
//! point of the surface in every one, go in; out come the surface's decomposition into
//! approximately rigid parts, each part's rigid motion from the first mesh (the rest pose) to
//! every other, and the skeleton: which parts are joined, and where.
//!
//! The fit is hard EM over a Markov network ([`em`]): the part label of every vertex is the
//! minimum of a data term (how far the part's motions carry the vertex from where it is in each
//! instance, the `part_cost` kernel) plus a Potts contiguity term on mesh edges, by graph cuts
//! ([`graph_cut`]: exact for two parts, alpha-expansion for more); then every part's motion in
//! every instance is a Kabsch fit to its vertices. Parts start from local rigid motions of
//! surface patches, clustered by a greedy facility location over the same data term. The number
//! of parts is given, or chosen by a penalised score (log RMS plus a penalty per part). The
//! skeleton ([`skeleton`]) joins parts that share mesh edges, at the point that moves least
//! between the two parts' motions.

mod em;
pub mod generator;
mod graph_cut;
pub mod score;
pub mod skeleton;

use bel_geometry::TriMesh;
use glam::{DMat3, DVec3};
use serde::Serialize;

use crate::runtime::{Engine, Result, invalid};

/// A rigid motion `x -> R x + t`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Motion {
    /// Row-major `R`.
    pub rotation: [[f64; 3]; 3],
    pub translation: [f64; 3],
}

impl Motion {
    pub const IDENTITY: Motion =
        Motion { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation: [0.0; 3] };

    pub fn matrix(&self) -> DMat3 {
        DMat3::from_cols_array_2d(&self.rotation).transpose()
    }

    pub fn apply(&self, x: DVec3) -> DVec3 {
        self.matrix() * x + DVec3::from_array(self.translation)
    }
}

/// What [`articulate`] is asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct ArticulateParams {
    /// The number of parts, or `None` to choose it by the penalised score over
    /// `1..=max_parts`.
    pub parts: Option<usize>,
    pub max_parts: usize,
    /// The score's penalty per part, added to the natural log of the reconstruction RMS: a part
    /// is worth adding when it cuts the RMS by more than `1 - exp(-penalty)` (9.5% at 0.1).
    pub part_penalty: f64,
    /// Potts weight of a mesh edge whose ends take different parts, in units of the data term
    /// (squared residual over twice the noise variance).
    pub smoothness: f64,
    /// EM iterations at most (it stops earlier when the labels stop changing).
    pub iterations: usize,
    /// Mesh edges two parts must share to be joined in the skeleton.
    pub min_contact: usize,
}

impl Default for ArticulateParams {
    fn default() -> Self {
        ArticulateParams {
            parts: None,
            max_parts: 8,
            part_penalty: 0.1,
            smoothness: 2.0,
            iterations: 40,
            min_contact: 3,
        }
    }
}

/// A joint of the skeleton.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Joint {
    pub parts: [u32; 2],
    /// Where the joint is in the rest pose.
    pub point: [f64; 3],
    /// Mesh edges between the two parts.
    pub contacts: usize,
    /// RMS over instances of the distance between the two parts' images of `point`: how far
    /// apart the joint comes (0 for an ideal ball joint).
    pub movement: f64,
    /// Whether the joint is an edge of the skeleton's tree: the maximum spanning tree of the
    /// contacts by shared edges (where three parts meet, the weakest contact is left out).
    pub in_tree: bool,
}

/// One candidate part count the score looked at.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PartCount {
    pub parts: usize,
    pub rms: f64,
    pub score: f64,
}

/// What [`articulate`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct ArticulatedModel {
    /// The part of every vertex.
    pub labels: Vec<u32>,
    /// `motions[p][i]` carries part `p` from the rest pose to instance `i` (identity at 0).
    pub motions: Vec<Vec<Motion>>,
    pub joints: Vec<Joint>,
    /// Reconstruction RMS of every instance from the rest pose and the parts (0 for the rest).
    pub rms: Vec<f64>,
    /// EM iterations of the chosen fit.
    pub iterations: usize,
    /// The Markov network's energy at the end (data term plus contiguity).
    pub energy: f64,
    /// Every part count tried, with its RMS and score (one entry when the count was given).
    pub selection: Vec<PartCount>,
}

impl ArticulatedModel {
    pub fn parts(&self) -> usize {
        self.motions.len()
    }

    /// Where vertex `v` of the rest pose goes in instance `i` under its part's motion.
    pub fn reconstruct(&self, rest: &[glam::Vec3], i: usize) -> Vec<DVec3> {
        rest.iter().zip(&self.labels).map(|(x, &l)| self.motions[l as usize][i].apply(x.as_dvec3())).collect()
    }
}

/// Fits an articulated model to `meshes`, the first the rest pose; every mesh has the same
/// vertices in the same order, and the first one's edges are the contiguity graph. Errors on
/// fewer than two meshes, meshes of different vertex counts, fewer than 4 vertices, no edges,
/// and parameters out of range.
pub fn articulate(engine: &Engine, meshes: &[TriMesh], params: &ArticulateParams) -> Result<ArticulatedModel> {
    check(meshes, params)?;
    let problem = em::Problem::new(meshes)?;
    let counts: Vec<usize> = match params.parts {
        Some(k) => vec![k],
        None => (1..=params.max_parts.min(problem.vertices() / 4)).collect(),
    };
    let mut best: Option<(f64, em::Fit)> = None;
    let mut selection = Vec::new();
    for &k in &counts {
        // Patches sized for k parts: small enough to stay inside one, large enough to average
        // the noise.
        let candidates = em::Candidates::new(engine, &problem, k)?;
        let fit = em::fit(engine, &problem, &candidates, k, params)?;
        let rms = problem.rms(fit.ssr);
        let score = rms.max(problem.rms_floor()).ln() + params.part_penalty * k as f64;
        selection.push(PartCount { parts: k, rms, score });
        if best.as_ref().is_none_or(|(s, _)| score < *s) {
            best = Some((score, fit));
        }
    }
    let (_, fit) = best.ok_or_else(|| invalid("no part count to try"))?;
    Ok(problem.model(fit, params, selection))
}

fn check(meshes: &[TriMesh], params: &ArticulateParams) -> Result<()> {
    if meshes.len() < 2 {
        return Err(invalid(format!("an articulated model needs at least 2 meshes (got {})", meshes.len())));
    }
    let n = meshes[0].vertices.len();
    if n < 4 {
        return Err(invalid(format!("the rest mesh has {n} vertices; an articulated model needs at least 4")));
    }
    for (i, m) in meshes.iter().enumerate() {
        if m.vertices.len() != n {
            return Err(invalid(format!(
                "mesh {i} has {} vertices and the rest mesh {n}: articulation needs vertex i to be the same point in every mesh (register them first)",
                m.vertices.len()
            )));
        }
        m.check().map_err(|e| invalid(format!("mesh {i}: {e}")))?;
    }
    if meshes[0].faces.is_empty() {
        return Err(invalid("the rest mesh has no faces, so no contiguity between vertices"));
    }
    if let Some(k) = params.parts
        && (k == 0 || k > n / 4)
    {
        return Err(invalid(format!("{k} parts for {n} vertices: give between 1 and {}", n / 4)));
    }
    if params.parts.is_none() && params.max_parts == 0 {
        return Err(invalid("max_parts must be at least 1"));
    }
    if !(params.part_penalty >= 0.0 && params.part_penalty.is_finite()) {
        return Err(invalid(format!("part penalty {} is not a finite non-negative number", params.part_penalty)));
    }
    if !(params.smoothness >= 0.0 && params.smoothness.is_finite()) {
        return Err(invalid(format!("smoothness {} is not a finite non-negative number", params.smoothness)));
    }
    if params.iterations == 0 {
        return Err(invalid("EM needs at least one iteration"));
    }
    Ok(())
}

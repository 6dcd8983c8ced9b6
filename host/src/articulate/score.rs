//! Scoring an articulated model against ground truth: the share of vertices labelled right
//! under the best one-to-one matching of found parts to true parts (Hungarian algorithm on the
//! confusion counts), and each true joint's error as a fraction of the object's size.

use glam::DVec3;
use pathfinding::prelude::{Matrix, kuhn_munkres};

use super::ArticulatedModel;
use super::generator::TrueJoint;

/// How a model scores against the truth.
#[derive(Clone, Debug, PartialEq)]
pub struct Score {
    /// Vertices labelled right under the best matching, as a fraction.
    pub accuracy: f64,
    /// `matching[t]`: the found part matched to true part `t` (`None` if there were fewer).
    pub matching: Vec<Option<u32>>,
    /// Per true joint: the distance to the found joint between the matched parts over `size`,
    /// `None` when those parts are not joined.
    pub joint_errors: Vec<Option<f64>>,
}

impl Score {
    /// The largest joint error, infinite when a joint is missing; 0 with no joints.
    pub fn worst_joint(&self) -> f64 {
        self.joint_errors.iter().map(|e| e.unwrap_or(f64::INFINITY)).fold(0.0, f64::max)
    }
}

/// Scores `model` against true `labels` (parts `0..true_parts`) and `joints`, errors relative
/// to `size`.
pub fn score(model: &ArticulatedModel, labels: &[u32], true_parts: usize, joints: &[TrueJoint], size: f64) -> Score {
    let m = true_parts.max(model.parts()).max(1);
    let mut counts = vec![0i64; m * m];
    for (&t, &f) in labels.iter().zip(&model.labels) {
        counts[t as usize * m + f as usize] += 1;
    }
    let weights = Matrix::from_vec(m, m, counts).expect("a square confusion matrix");
    let (matched, assignment) = kuhn_munkres(&weights);
    let matching: Vec<Option<u32>> =
        (0..true_parts).map(|t| Some(assignment[t] as u32).filter(|&f| (f as usize) < model.parts())).collect();
    let joint_errors = joints
        .iter()
        .map(|j| {
            let (a, b) = (matching[j.parts[0] as usize]?, matching[j.parts[1] as usize]?);
            let found = model.joints.iter().find(|f| f.parts == [a.min(b), a.max(b)])?;
            Some((DVec3::from_array(found.point) - j.point).length() / size)
        })
        .collect();
    Score { accuracy: matched as f64 / labels.len().max(1) as f64, matching, joint_errors }
}

//! Min-sum loopy belief propagation on pairwise MRFs whose costs come from label positions
//! (the inference step of correlated correspondence, and any MRF of that form): the sweeps run
//! as [`crate::Engine::loopy_bp_sweep`] on a validated [`BpProblem`]; here are the beliefs,
//! the decoding and the energy of a labelling, and the undirected edges the problems are built
//! from.

use bel_kernels::loopy_bp::{self, BpEdge, NONE};

pub use crate::ops::BpProblem;
use crate::runtime::{Result, invalid};

impl BpProblem {
    /// Beliefs (unary + incoming messages) of every node and label.
    pub fn beliefs(&self, messages: &[f32]) -> Result<Vec<f32>> {
        self.check_messages(messages)?;
        Ok(loopy_bp::beliefs(&self.input(), messages))
    }

    /// The least-belief label of every node.
    pub fn decode(&self, messages: &[f32]) -> Result<Vec<u32>> {
        Ok(loopy_bp::decode(&self.beliefs(messages)?, self.labels))
    }

    /// The energy (unaries plus pairwise costs, each undirected edge once) of a labelling.
    pub fn energy(&self, labelling: &[u32]) -> Result<f64> {
        if labelling.len() != self.nodes || labelling.iter().any(|&l| l as usize >= self.labels) {
            return Err(invalid("loopy BP: a labelling needs one label in range per node"));
        }
        Ok(loopy_bp::energy(&self.input(), labelling))
    }
}

/// Adds the undirected edge {a, b} as two directed edges pointing at each other.
pub fn push_undirected(edges: &mut Vec<BpEdge>, a: u32, b: u32, dist: f32, weight: f32, tables: Option<[u32; 2]>) {
    let i = edges.len() as u32;
    let [ta, tb] = tables.unwrap_or([NONE, NONE]);
    edges.push(BpEdge { src: a, dst: b, rev: i + 1, table: ta, dist, weight, ..BpEdge::default() });
    edges.push(BpEdge { src: b, dst: a, rev: i, table: tb, dist, weight, ..BpEdge::default() });
}

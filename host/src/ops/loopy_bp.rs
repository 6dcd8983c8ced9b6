//! Min-sum loopy BP sweeps ([`bel_kernels::loopy_bp`]) and the validated problem they take:
//! the kernel's input, checked once at construction so that neither backend can read out of
//! bounds. Beliefs, decoding and energies are in [`crate::pgm::infer::loopy_bp`].

use bel_kernels::LOOPY_BP;
use bel_kernels::loopy_bp::{self, BpEdge, BpInput, BpParams, MAX_LABELS, NONE};

use crate::runtime::{Binding, Engine, Result, invalid};

impl Engine {
    /// `sweeps` synchronous min-sum sweeps of loopy BP from `messages` (`edges * labels`
    /// floats, zeros to start), returning the last sweep's messages. On the GPU all sweeps are
    /// recorded into one submission, ping-ponging two message buffers; the CPU twin does the
    /// same arithmetic (see [`bel_kernels::loopy_bp`] for the update and the tolerance).
    pub fn loopy_bp_sweep(&self, problem: &BpProblem, messages: &[f32], sweeps: usize) -> Result<Vec<f32>> {
        problem.check_messages(messages)?;
        let input = problem.input();
        let cpu = |()| {
            let mut old = messages.to_vec();
            let mut new = vec![0f32; old.len()];
            for _ in 0..sweeps {
                bel_kernels::loopy_bp::bp_messages_cpu(&input, &old, &mut new);
                std::mem::swap(&mut old, &mut new);
            }
            Ok(old)
        };
        self.run((), cpu, |gpu, ()| {
            if sweeps == 0 || messages.is_empty() {
                return Ok(messages.to_vec());
            }
            let params = problem.params();
            let bytes = |n: usize| 4 * n as u64;
            let edges = gpu.upload(&problem.edges);
            let unary = gpu.upload(&problem.unary);
            let positions = gpu.upload(&problem.positions);
            let in_start = gpu.upload(problem.in_start());
            let in_edges = gpu.upload(problem.in_edges());
            let tables = gpu.upload(&problem.tables);
            let ping = [gpu.upload(messages), gpu.storage(bytes(messages.len()))];
            let mut enc = gpu.encoder();
            for s in 0..sweeps {
                let (old, new) = (&ping[s % 2], &ping[(s + 1) % 2]);
                let bindings = [
                    Binding::whole(1, &edges, 32 * problem.edges.len() as u64),
                    Binding::whole(2, &unary, bytes(problem.unary.len())),
                    Binding::whole(3, &positions, 16 * problem.positions.len() as u64),
                    Binding::whole(4, &in_start, bytes(problem.in_start().len())),
                    Binding::whole(5, &in_edges, bytes(problem.in_edges().len())),
                    Binding::whole(6, &tables, bytes(problem.tables.len())),
                    Binding::whole(7, old, bytes(messages.len())),
                    Binding::whole(8, new, bytes(messages.len())),
                ];
                gpu.record(&mut enc, (&LOOPY_BP, "bp_messages"), 0, &params, &bindings, params.edges)?;
            }
            let last = &ping[sweeps % 2];
            let mut read = gpu.submit_and_read::<f32>(enc, &[(last, 0, bytes(messages.len()))])?;
            let [a, b] = ping;
            gpu.recycle([edges, unary, positions, in_start, in_edges, tables, a, b]);
            Ok(read.remove(0))
        })
    }
}

/// A pairwise MRF with `labels` labels per node and pairwise costs from label positions (see
/// [`bel_kernels::loopy_bp`] for the potentials and the message update).
#[derive(Clone, Debug, Default)]
pub struct BpProblem {
    pub nodes: usize,
    pub labels: usize,
    /// nodes * labels.
    pub unary: Vec<f32>,
    /// nodes * labels (x, y, z, w); w = 0 marks a missing label.
    pub positions: Vec<[f32; 4]>,
    /// Directed edges, each with its reverse where there is one.
    pub edges: Vec<BpEdge>,
    /// Per-edge L x L geodesic tables (see [`BpEdge::table`]).
    pub tables: Vec<f32>,
    pub damping: f32,
    pub missing_pair: f32,
    pub pair_cap: f32,
    in_start: Vec<u32>,
    in_edges: Vec<u32>,
}

impl BpProblem {
    /// Builds the incoming lists and checks shapes, indices and finiteness, so neither backend
    /// can read out of bounds.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        nodes: usize,
        labels: usize,
        unary: Vec<f32>,
        positions: Vec<[f32; 4]>,
        edges: Vec<BpEdge>,
        tables: Vec<f32>,
        damping: f32,
        missing_pair: f32,
        pair_cap: f32,
    ) -> Result<BpProblem> {
        if !(1..=MAX_LABELS).contains(&labels) {
            return Err(invalid(format!("loopy BP: {labels} labels outside 1..={MAX_LABELS}")));
        }
        if nodes >= u32::MAX as usize / labels || edges.len() >= u32::MAX as usize / labels {
            return Err(invalid(format!("loopy BP: {nodes} nodes and {} edges are too many", edges.len())));
        }
        if unary.len() != nodes * labels || positions.len() != nodes * labels {
            return Err(invalid(format!(
                "loopy BP: {nodes} nodes x {labels} labels need {} unaries and positions, got {} and {}",
                nodes * labels,
                unary.len(),
                positions.len()
            )));
        }
        if !(0.0..1.0).contains(&damping) {
            return Err(invalid(format!("loopy BP: damping {damping} outside [0, 1)")));
        }
        let finite = unary.iter().all(|v| v.is_finite())
            && positions.iter().all(|p| p.iter().all(|v| v.is_finite()))
            && tables.iter().all(|v| v.is_finite())
            && missing_pair.is_finite()
            && pair_cap.is_finite();
        if !finite {
            return Err(invalid("loopy BP: a unary, position, table entry or cost holds a NaN or an infinity"));
        }
        for (i, e) in edges.iter().enumerate() {
            let bad_node = e.src as usize >= nodes || e.dst as usize >= nodes || e.src == e.dst;
            let bad_rev = e.rev != NONE && edges.get(e.rev as usize).is_none_or(|r| r.src != e.dst || r.dst != e.src);
            let bad_table = e.table != NONE && (e.table as usize).saturating_add(labels * labels) > tables.len();
            if bad_node || bad_rev || bad_table || !e.dist.is_finite() || !e.weight.is_finite() {
                return Err(invalid(format!("loopy BP: edge {i} ({} -> {}) is malformed", e.src, e.dst)));
            }
        }
        let (in_start, in_edges) = loopy_bp::incoming(nodes, &edges);
        Ok(BpProblem {
            nodes,
            labels,
            unary,
            positions,
            edges,
            tables,
            damping,
            missing_pair,
            pair_cap,
            in_start,
            in_edges,
        })
    }

    /// The kernel's view of the problem.
    pub fn input(&self) -> BpInput<'_> {
        BpInput {
            params: self.params(),
            edges: &self.edges,
            unary: &self.unary,
            positions: &self.positions,
            in_start: &self.in_start,
            in_edges: &self.in_edges,
            tables: &self.tables,
        }
    }

    pub fn params(&self) -> BpParams {
        BpParams {
            edges: self.edges.len() as u32,
            labels: self.labels as u32,
            damping: self.damping,
            missing_pair: self.missing_pair,
            pair_cap: self.pair_cap,
            ..BpParams::default()
        }
    }

    pub fn in_start(&self) -> &[u32] {
        &self.in_start
    }

    pub fn in_edges(&self) -> &[u32] {
        &self.in_edges
    }

    /// Number of message floats (`edges * labels`).
    pub fn message_len(&self) -> usize {
        self.edges.len() * self.labels
    }

    pub(crate) fn check_messages(&self, messages: &[f32]) -> Result<()> {
        if messages.len() != self.message_len() {
            return Err(invalid(format!(
                "loopy BP: {} message floats for {} edges x {} labels",
                messages.len(),
                self.edges.len(),
                self.labels
            )));
        }
        if !messages.iter().all(|v| v.is_finite()) {
            return Err(invalid("loopy BP: the messages hold a NaN or an infinity"));
        }
        Ok(())
    }
}

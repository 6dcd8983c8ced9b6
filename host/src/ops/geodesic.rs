use bel_geometry::EdgeGraph;
use bel_kernels::GEODESIC;
use bel_kernels::geodesic::{GeoParams, WG, relax_cpu};

use crate::runtime::{BelError, Binding, Engine, Result, invalid};

/// Sweeps recorded per GPU submission between reads of the "changed" flag.
const SWEEPS_PER_SUBMIT: usize = 16;

impl Engine {
    /// Distances along `graph`'s edges from each of `sources` to every vertex, `sources x
    /// vertices` (row per source), by min-plus relaxation sweeps until none changes (see
    /// `bel_kernels::geodesic`); CPU twin and GPU agree bit for bit. f32: within about 1e-6
    /// relative of Dijkstra in f64. Errors on no sources, one out of range and a batch too large.
    pub fn edge_geodesics(&self, graph: &EdgeGraph, sources: &[u32]) -> Result<Vec<f32>> {
        graph.check_sources(sources).map_err(|e| invalid(e.to_string()))?;
        let n = graph.vertex_count();
        let (offsets, neighbours) = (graph.offsets(), graph.neighbours());
        let weights: Vec<f32> = graph.weights().iter().map(|&w| w as f32).collect();
        let start = |batch: &[u32]| -> Vec<f32> {
            let mut d = vec![f32::INFINITY; batch.len() * n];
            for (i, &s) in batch.iter().enumerate() {
                d[i * n + s as usize] = 0.0;
            }
            d
        };
        let cpu = |()| {
            let mut a = start(sources);
            let mut b = a.clone();
            while relax_cpu(offsets, neighbours, &weights, &a, &mut b) {
                std::mem::swap(&mut a, &mut b);
            }
            Ok(b)
        };
        self.run((), cpu, |gpu, ()| {
            let limit = gpu.max_binding_bytes();
            let per_batch = ((limit / (4 * n as u64)) as usize).clamp(1, sources.len());
            if n as u64 * 4 > limit {
                return Err(BelError::TooLarge { what: "distances of one source".into(), needed: 4 * n as u64, limit });
            }
            let mut out = Vec::with_capacity(sources.len() * n);
            let off = gpu.upload(offsets);
            let nb = gpu.upload(neighbours);
            let w = gpu.upload(&weights);
            for batch in sources.chunks(per_batch) {
                let m = batch.len();
                let bytes = 4 * (m * n) as u64;
                let bufs = [gpu.upload(&start(batch)), gpu.storage(bytes)];
                let flag = gpu.storage(4);
                let params = GeoParams { vertices: n as u32, sources: m as u32, pad0: 0, pad1: 0 };
                let wgs = ((m * n) as u32).div_ceil(WG);
                let mut from = 0;
                // At most n - 1 sweeps are ever needed; one more shows nothing changes.
                for _ in 0..n.div_ceil(SWEEPS_PER_SUBMIT) + 1 {
                    let mut enc = gpu.encoder();
                    enc.clear_buffer(&flag, 0, None);
                    for _ in 0..SWEEPS_PER_SUBMIT {
                        let bindings = [
                            Binding::whole(1, &off, 4 * offsets.len() as u64),
                            Binding::whole(2, &nb, 4 * neighbours.len().max(1) as u64),
                            Binding::whole(3, &w, 4 * weights.len().max(1) as u64),
                            Binding::whole(4, &bufs[from], bytes),
                            Binding::whole(5, &bufs[1 - from], bytes),
                            Binding::whole(6, &flag, 4),
                        ];
                        gpu.record(&mut enc, (&GEODESIC, "geodesic_relax"), 0, &params, &bindings, wgs)?;
                        from = 1 - from;
                    }
                    let changed = gpu.submit_and_read::<u32>(enc, &[(&flag, 0, 4)])?;
                    if changed[0][0] == 0 {
                        break;
                    }
                }
                let mut read = gpu.submit_and_read::<f32>(gpu.encoder(), &[(&bufs[from], 0, bytes)])?;
                out.append(&mut read[0]);
                let [a, b] = bufs;
                gpu.recycle([a, b, flag]);
            }
            gpu.recycle([off, nb, w]);
            Ok(out)
        })
    }
}

//! Edge-graph distances from many sources (`geodesic` kernel): the CPU twin equals Dijkstra
//! (f64) to f32 rounding, and the GPU equals the twin bit for bit, on the finger mesh; with
//! batches split by a small binding limit too.

mod common;

use bel::Engine;
use bel::geometry::{EdgeGraph, ply};

fn finger() -> EdgeGraph {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/registration/meshes/finger/finger0.ply");
    EdgeGraph::new(&ply::read(path).unwrap()).unwrap()
}

#[test]
fn twin_equals_dijkstra_and_gpu_equals_twin() {
    let g = finger();
    let n = g.vertex_count();
    let sources = [0u32, 100, 777, (n - 1) as u32, 1500, 3];
    let cpu = Engine::cpu().edge_geodesics(&g, &sources).unwrap();
    assert_eq!(cpu.len(), sources.len() * n);
    for (i, &s) in sources.iter().enumerate() {
        let want = g.distances(&[s]).unwrap();
        for (v, (&got, &w)) in cpu[i * n..(i + 1) * n].iter().zip(&want).enumerate() {
            assert!((f64::from(got) - w).abs() <= 2e-6 * w.max(1e-6), "source {s} vertex {v}: {got} vs {w}");
        }
    }
    let gpu = common::gpu().edge_geodesics(&g, &sources).unwrap();
    assert_eq!(cpu, gpu, "GPU distances differ from the twin's");
    // Batches of five sources and one, on an engine whose binding limit just holds the graph.
    let limit = 4 * g.neighbours().len() as u64;
    assert_eq!(limit / (4 * n as u64), 5);
    let small = common::gpu_with(bel::GpuOptions { max_binding_bytes: Some(limit), ..Default::default() });
    assert_eq!(cpu, small.edge_geodesics(&g, &sources).unwrap());
}

#[test]
fn bad_sources_are_errors() {
    let g = finger();
    assert!(Engine::cpu().edge_geodesics(&g, &[]).is_err());
    let err = Engine::cpu().edge_geodesics(&g, &[0, 1_000_000]).unwrap_err().to_string();
    assert!(err.contains("1000000"), "{err}");
}

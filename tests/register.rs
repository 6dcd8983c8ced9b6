//! Correlated correspondence: the loopy BP kernel (CPU twin = GPU, exact MAP on trees) and the
//! registration of a deformed, shuffled, rigidly moved finger scan against its model.

mod common;

use std::time::Instant;

use bel::Engine;
use bel::geometry::{TriMesh, read_mesh};
use bel::kernels::loopy_bp::{BpEdge, NONE};
use bel_host::pgm::infer::loopy_bp::{BpProblem, push_undirected};
use bel_host::registration::{CorrelatedParams, make_task, register, score};

/// A random MRF: `n` nodes, `l` labels (the last one missing), `e` undirected edges, every
/// third edge geodesic with a random table.
fn random_mrf(seed: u64, n: usize, l: usize, e: usize, damping: f32) -> BpProblem {
    let mut rng = bel::kernels::philox::Sequence::new(seed);
    let unary: Vec<f32> = (0..n * l).map(|_| 3.0 * (rng.uniform() as f32)).collect();
    let positions: Vec<[f32; 4]> = (0..n * l)
        .map(|i| {
            let w = if i % l == l - 1 { 0.0 } else { 1.0 };
            [rng.uniform() as f32, rng.uniform() as f32, rng.uniform() as f32, w]
        })
        .collect();
    let mut edges: Vec<BpEdge> = Vec::new();
    let mut tables = Vec::new();
    let mut seen = std::collections::HashSet::new();
    while edges.len() < 2 * e {
        let (a, b) = (rng.below(n as u64) as usize, rng.below(n as u64) as usize);
        if a == b || !seen.insert((a.min(b), a.max(b))) {
            continue;
        }
        let dist = 0.8 * (rng.uniform() as f32);
        let t = if edges.len().is_multiple_of(3) {
            let at = tables.len() as u32;
            for _ in 0..2 * l * l {
                tables.push(1.5 * (rng.uniform() as f32));
            }
            Some([at, at + (l * l) as u32])
        } else {
            None
        };
        push_undirected(&mut edges, a as u32, b as u32, dist, 2.0 + 4.0 * (rng.uniform() as f32), t);
    }
    BpProblem::new(n, l, unary, positions, edges, tables, damping, 0.7, 6.0).unwrap()
}

#[test]
fn gpu_messages_match_the_cpu_twin_after_ten_sweeps() {
    let p = random_mrf(3, 200, 16, 1000, 0.5);
    let zeros = vec![0f32; p.message_len()];
    let t = Instant::now();
    let cpu = Engine::cpu().loopy_bp_sweep(&p, &zeros, 10).unwrap();
    let cpu_s = t.elapsed().as_secs_f64();
    // Once to compile the pipeline, once to time.
    common::gpu().loopy_bp_sweep(&p, &zeros, 1).unwrap();
    let t = Instant::now();
    let gpu = common::gpu().loopy_bp_sweep(&p, &zeros, 10).unwrap();
    let gpu_s = t.elapsed().as_secs_f64();
    let worst = cpu.iter().zip(&gpu).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    let scale = cpu.iter().fold(0f32, |a, &b| a.max(b.abs()));
    println!(
        "10 sweeps, N=200 L=16 E=1000: CPU {cpu_s:.4} s, GPU {gpu_s:.4} s, max |diff| {worst:.2e} (max |m| {scale:.2})"
    );
    assert!(worst <= 1e-4, "CPU vs GPU messages differ by {worst}");
    assert_eq!(p.decode(&cpu).unwrap(), p.decode(&gpu).unwrap());
}

/// A random tree on `n` nodes (each node hangs from an earlier one).
fn random_tree(seed: u64, n: usize, l: usize) -> BpProblem {
    let mut rng = bel::kernels::philox::Sequence::new(seed);
    let unary: Vec<f32> = (0..n * l).map(|_| 3.0 * (rng.uniform() as f32)).collect();
    let positions: Vec<[f32; 4]> = (0..n * l)
        .map(|i| [rng.uniform() as f32, rng.uniform() as f32, rng.uniform() as f32, if i % l == 2 { 0.0 } else { 1.0 }])
        .collect();
    let mut edges = Vec::new();
    let mut tables = Vec::new();
    for v in 1..n {
        let parent = rng.below(v as u64) as usize;
        let t = if v % 2 == 0 {
            let at = tables.len() as u32;
            let forward: Vec<f32> = (0..l * l).map(|_| rng.uniform() as f32).collect();
            tables.extend(&forward);
            // The reverse edge's table is the transpose: one potential seen from either end
            // (two independent tables are two potentials, and min-sum is then not exact).
            tables.extend((0..l * l).map(|k| forward[(k % l) * l + k / l]));
            Some([at, at + (l * l) as u32])
        } else {
            None
        };
        push_undirected(&mut edges, parent as u32, v as u32, 0.5 * (rng.uniform() as f32), 3.0, t);
    }
    BpProblem::new(n, l, unary, positions, edges, tables, 0.0, 0.4, 1.5).unwrap()
}

/// Brute-force minimum energy over all l^n labellings.
fn brute_force(p: &BpProblem) -> (Vec<u32>, f64) {
    let (n, l) = (p.nodes, p.labels);
    let mut best = (vec![0; n], f64::INFINITY);
    let mut lab = vec![0u32; n];
    for code in 0..l.pow(n as u32) {
        let mut c = code;
        for x in lab.iter_mut() {
            *x = (c % l) as u32;
            c /= l;
        }
        let e = p.energy(&lab).unwrap();
        if e < best.1 {
            best = (lab.clone(), e);
        }
    }
    best
}

#[test]
fn min_sum_on_a_tree_is_the_exact_map() {
    for seed in 0..6 {
        let p = random_tree(seed, 8, 4);
        let (map, e_map) = brute_force(&p);
        for engine in [Engine::cpu(), common::gpu().clone()] {
            let m = engine.loopy_bp_sweep(&p, &vec![0f32; p.message_len()], 8).unwrap();
            let lab = p.decode(&m).unwrap();
            let e = p.energy(&lab).unwrap();
            assert!((e - e_map).abs() < 1e-4, "seed {seed}: BP energy {e} vs MAP {e_map}");
            assert_eq!(lab, map, "seed {seed}");
        }
    }
}

#[test]
fn malformed_mrfs_are_errors() {
    let ok = random_tree(1, 4, 3);
    let edges = ok.edges.clone();
    let mut bad = edges.clone();
    bad[0].dst = 9;
    let mk = |edges: Vec<BpEdge>, labels: usize| {
        BpProblem::new(
            4,
            labels,
            vec![0.0; 4 * labels],
            vec![[0.0; 4]; 4 * labels],
            edges,
            vec![0.0; 64],
            0.0,
            0.0,
            1.0,
        )
    };
    assert!(mk(bad, 3).is_err());
    assert!(mk(edges.clone(), 65).is_err());
    let mut bad = edges.clone();
    bad[1].rev = 0;
    bad[0].rev = NONE;
    bad[1].table = 1000;
    assert!(mk(bad, 3).is_err());
    assert!(Engine::cpu().loopy_bp_sweep(&ok, &[0.0; 3], 1).is_err());
}

fn finger(name: &str) -> TriMesh {
    read_mesh(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/registration/meshes/finger").join(name))
        .unwrap()
}

#[test]
fn finger_registration_finds_correspondences() {
    let model = finger("finger0.ply");
    let params = CorrelatedParams::default();
    for seed in [11, 12, 13] {
        let full = finger("finger1.ply");
        let task = make_task(&full, 1.0, seed).unwrap();
        let scan = &task.scan;
        let t = Instant::now();
        let reg = register(&Engine::cpu(), &model, scan, &params).unwrap();
        let cpu_s = t.elapsed().as_secs_f64();
        let sc = score(&task, full.total_area(), &reg.correspondence, &reg.deformed.vertices).unwrap();
        let missing = reg.sample_matches.iter().filter(|m| m.is_none()).count();
        let scale = scan.total_area().sqrt() as f32;
        // Nothing is cut away, so `moved` is where every model vertex truly is.
        let deform_err =
            (0..model.vertices.len()).map(|i| reg.deformed.vertices[i].distance(task.moved[i]) / scale).sum::<f32>()
                / model.vertices.len() as f32;
        // The same pipeline with the descriptor alone (no BP sweeps): what the MRF adds.
        let alone = register(&Engine::cpu(), &model, scan, &CorrelatedParams { sweeps: 0, ..params.clone() }).unwrap();
        let alone_sc = score(&task, full.total_area(), &alone.correspondence, &alone.deformed.vertices).unwrap();
        let mut line = format!(
            "finger seed {seed}: CC share within 0.05 sqrt(area) {:.3}, within 0.1 {:.3}, mean error {:.4} \
             sqrt(area); energy {:.2}, {} samples ({missing} missing), {} vertices declared missing; deformed model \
             off the truth by {deform_err:.4} sqrt(area) on average; CPU {cpu_s:.2} s; descriptor alone: {:.3} / {:.3}",
            sc.share(0.05),
            sc.share(0.1),
            sc.mean_error(),
            reg.energy,
            reg.samples.len(),
            sc.false_missing,
            alone_sc.share(0.05),
            alone_sc.share(0.1),
        );
        if seed == 11 {
            register(common::gpu(), &model, scan, &CorrelatedParams { sweeps: 1, ..params.clone() }).unwrap();
            let t = Instant::now();
            let reg_gpu = register(common::gpu(), &model, scan, &params).unwrap();
            let gpu_s = t.elapsed().as_secs_f64();
            let agree = reg.correspondence.iter().zip(&reg_gpu.correspondence).filter(|(a, b)| a == b).count();
            let n = model.vertices.len();
            line += &format!("; GPU {gpu_s:.2} s, CPU = GPU for {agree} of {n} vertices");
            assert!(agree as f64 >= 0.99 * n as f64);
        }
        println!("{line}");
        // Measured with the defaults: 0.991-1.000 within 0.1, 0.978-0.999 within 0.05, mean
        // 0.0055-0.0087, deformed model 0.007-0.008 off, nothing declared missing.
        assert!(sc.share(0.1) >= 0.98, "seed {seed}: {line}");
        assert!(sc.share(0.05) >= 0.95, "seed {seed}: {line}");
        assert!(sc.mean_error() <= 0.015, "seed {seed}: {line}");
        assert!(sc.false_missing <= model.vertices.len() / 100, "seed {seed}: {line}");
        assert!(deform_err <= 0.02, "seed {seed}: {line}");
    }
}

#[test]
fn partial_scan_is_matched_and_filled_in() {
    let model = finger("finger0.ply");
    let full = finger("finger1.ply");
    let task = make_task(&full, 0.5, 5).unwrap();
    let reg = register(&Engine::cpu(), &model, &task.scan, &CorrelatedParams::default()).unwrap();
    let sc = score(&task, full.total_area(), &reg.correspondence, &reg.deformed.vertices).unwrap();
    let cut = task.truth.iter().filter(|t| t.is_none()).count();
    let missing = reg.correspondence.iter().filter(|m| m.is_none()).count();
    let fill = sc.fill_error.unwrap();
    println!(
        "partial finger ({} of {} scan vertices): CC share within 0.05 {:.3}, within 0.1 {:.3}, mean error {:.4} \
         sqrt(area); {missing} model vertices missing ({cut} cut away; {} kept ones missing, {} cut ones matched); \
         fill-in off the truth by {fill:.4} sqrt(area)",
        task.scan.vertices.len(),
        full.vertices.len(),
        sc.share(0.05),
        sc.share(0.1),
        sc.mean_error(),
        sc.false_missing,
        sc.false_present,
    );
    // Measured: 0.923 within 0.05, 0.981 within 0.1, 15 kept vertices missing, 16 cut ones
    // matched, fill-in 0.063 sqrt(area) off.
    assert!(missing > 0, "nothing declared missing on a partial scan");
    assert!(sc.share(0.1) >= 0.95 && sc.share(0.05) >= 0.85, "{} / {}", sc.share(0.05), sc.share(0.1));
    assert!(sc.false_missing <= 50 && sc.false_present <= 50, "{} / {}", sc.false_missing, sc.false_present);
    assert!(fill <= 0.1, "fill-in {fill}");
    // The completed scan: the scan, plus one vertex per missing model vertex, plus faces.
    assert_eq!(reg.completed.vertices.len(), task.scan.vertices.len() + missing);
    assert!(reg.completed.faces.len() > task.scan.faces.len());
    reg.completed.check().unwrap();
}

/// A scan given as points alone (its faces dropped: a point cloud) registers through its
/// neighbour graph nearly as well as the mesh it came from, whole and cut in half.
#[test]
fn a_scan_without_faces_registers_like_its_mesh() {
    let model = finger("finger0.ply");
    let full = finger("finger1.ply");
    for (keep, seed) in [(1.0, 11), (0.5, 5)] {
        let task = make_task(&full, keep, seed).unwrap();
        let cloud = TriMesh { vertices: task.scan.vertices.clone(), faces: Vec::new() };
        let params = CorrelatedParams::default();
        let mesh_reg = register(&Engine::cpu(), &model, &task.scan, &params).unwrap();
        let cloud_reg = register(&Engine::cpu(), &model, &cloud, &params).unwrap();
        let on_mesh = score(&task, full.total_area(), &mesh_reg.correspondence, &mesh_reg.deformed.vertices).unwrap();
        let on_cloud =
            score(&task, full.total_area(), &cloud_reg.correspondence, &cloud_reg.deformed.vertices).unwrap();
        println!(
            "keep {keep}: mesh scan {:.3} / {:.3} within 0.05 / 0.1, mean {:.4}; point cloud {:.3} / {:.3}, mean {:.4}; \
             {} / {} kept vertices missing, {} / {} cut ones matched",
            on_mesh.share(0.05),
            on_mesh.share(0.1),
            on_mesh.mean_error(),
            on_cloud.share(0.05),
            on_cloud.share(0.1),
            on_cloud.mean_error(),
            on_mesh.false_missing,
            on_cloud.false_missing,
            on_mesh.false_present,
            on_cloud.false_present,
        );
        // Measured: whole 0.838 / 0.898 within 0.05 / 0.1 (the mesh 0.998 / 1.000), mean 0.029;
        // half 0.711 / 0.831 (0.903 / 0.977), mean 0.044.
        let (share, mean) = if keep >= 1.0 { (0.85, 0.04) } else { (0.75, 0.06) };
        assert!(on_cloud.share(0.1) >= share, "keep {keep}: {}", on_cloud.share(0.1));
        assert!(on_cloud.mean_error() <= mean, "keep {keep}: {}", on_cloud.mean_error());
        // The completed scan is the points plus the missing model vertices, with the model's
        // faces around those.
        let missing = cloud_reg.correspondence.iter().filter(|m| m.is_none()).count();
        assert_eq!(cloud_reg.completed.vertices.len(), cloud.vertices.len() + missing);
        cloud_reg.completed.check().unwrap();
    }
    // Too few points for a neighbour graph.
    let few = TriMesh { vertices: full.vertices[..5].to_vec(), faces: Vec::new() };
    assert!(register(&Engine::cpu(), &model, &few, &CorrelatedParams::default()).is_err());
}

#[test]
fn bad_registration_inputs_are_errors() {
    let model = finger("finger0.ply");
    let scan = finger("finger1.ply");
    let with = |p: CorrelatedParams| register(&Engine::cpu(), &model, &scan, &p);
    assert!(with(CorrelatedParams { fill_distance: -1.0, ..CorrelatedParams::default() }).is_err());
    assert!(with(CorrelatedParams { consistency: f32::NAN, ..CorrelatedParams::default() }).is_err());
    assert!(with(CorrelatedParams { local: 2, ..CorrelatedParams::default() }).is_err());
    assert!(with(CorrelatedParams { labels: 65, ..CorrelatedParams::default() }).is_err());
    // A task that cuts everything away, and a score with the wrong number of matches.
    assert!(make_task(&scan, -10.0, 1).is_err());
    let task = make_task(&scan, 1.0, 1).unwrap();
    assert!(score(&task, scan.total_area(), &[Some(0)], &[glam::Vec3::ZERO]).is_err());
}

#[test]
fn register_cli_writes_its_outputs() {
    let dir = std::env::temp_dir().join(format!("bel-register-{}", std::process::id()));
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/registration/meshes/finger");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_bel"))
        .arg("register")
        .arg(data.join("finger0.ply"))
        .arg(data.join("finger1.ply"))
        .args(["--samples", "100", "--backend", "cpu", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let csv = std::fs::read_to_string(dir.join("correspondences.csv")).unwrap();
    assert!(csv.starts_with("model_vertex,scan_vertex\n"));
    assert_eq!(csv.lines().count(), 1 + finger("finger0.ply").vertices.len());
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    for key in ["seconds", "samples", "bp_iterations", "energy", "missing_vertices"] {
        assert!(metrics[key].is_number(), "metrics.json lacks {key}");
    }
    assert_eq!(metrics["samples"], 100);
    let deformed = read_mesh(dir.join("deformed.ply")).unwrap();
    assert_eq!(deformed.vertices.len(), finger("finger0.ply").vertices.len());
    let completed = read_mesh(dir.join("completed.ply")).unwrap();
    let missing = metrics["missing_vertices"].as_u64().unwrap() as usize;
    assert_eq!(
        completed.vertices.len(),
        finger("finger1.ply").vertices.len() + missing,
        "the completed scan is the scan and a vertex for each missing one"
    );
    let png = std::fs::read(dir.join("correspondence.png")).unwrap();
    assert_eq!(&png[..4], b"\x89PNG");
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_bel"))
        .args(["register", "/nonexistent.ply", "/nonexistent.ply", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    std::fs::remove_dir_all(&dir).ok();
}

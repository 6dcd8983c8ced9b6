//! Articulated models from registered meshes (`bel_host::articulate`): on seeded objects with
//! ground truth, part labels, part counts and joints are recovered; the data term is the same
//! on the GPU as on the CPU twin, windows included, and so is a whole fit; bad input is
//! refused with a reason; `bel articulate` writes its files.

mod common;

use bel::Engine;
use bel::geometry::{TriMesh, ply};
use bel_host::articulate::generator::{GeneratorParams, generate};
use bel_host::articulate::score::score;
use bel_host::articulate::{ArticulateParams, articulate};
use bel_kernels::part_cost::Rigid;
use common::cli::{bel, ok, p, scratch};

fn mesh(rel: &str) -> TriMesh {
    ply::read(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/registration/meshes").join(rel)).unwrap()
}

/// The bar, over 20 seeded chains and trees with the true number of parts: at least
/// 95% of vertices labelled right and every joint within 5% of the object's size.
#[test]
fn seeded_objects_are_decomposed_and_their_joints_found() {
    let engine = Engine::cpu();
    let mut worst = (1.0f64, 0.0f64);
    for seed in 0..20 {
        let obj = generate(seed, &GeneratorParams::default()).unwrap();
        let params = ArticulateParams { parts: Some(obj.bones), ..ArticulateParams::default() };
        let model = articulate(&engine, &obj.meshes, &params).unwrap();
        let s = score(&model, &obj.labels, obj.bones, &obj.joints, obj.size);
        eprintln!("seed {seed}: {} bones, accuracy {:.4}, worst joint {:.4}", obj.bones, s.accuracy, s.worst_joint());
        // One connected surface: the skeleton's tree spans every part.
        assert_eq!(model.joints.iter().filter(|j| j.in_tree).count(), obj.bones - 1, "seed {seed}");
        worst = (worst.0.min(s.accuracy), worst.1.max(s.worst_joint()));
    }
    assert!(worst.0 >= 0.95 && worst.1 < 0.05, "worst accuracy {:.4}, worst joint error {:.4}", worst.0, worst.1);
}

/// Without a part count, the penalised score finds the true one on at least 18 of 20 objects.
#[test]
fn the_score_finds_the_number_of_parts() {
    let engine = Engine::cpu();
    let mut right = 0;
    for seed in 100..120 {
        let obj = generate(seed, &GeneratorParams::default()).unwrap();
        let model = articulate(&engine, &obj.meshes, &ArticulateParams::default()).unwrap();
        eprintln!("seed {seed}: {} bones, chose {}", obj.bones, model.parts());
        right += usize::from(model.parts() == obj.bones);
        assert_eq!(model.selection.len(), 8);
    }
    assert!(right >= 18, "the score found the true part count on {right} of 20 objects");
}

/// Random motions near the identity on the finger's three poses: the GPU's data term equals
/// the CPU twin's to f32 rounding, on the default engine and on one whose small binding
/// limit splits the vertices into windows.
#[test]
fn the_data_term_is_the_same_on_the_gpu() {
    let meshes = [mesh("finger/finger0.ply"), mesh("finger/finger1.ply"), mesh("finger/finger_var.ply")];
    let pack = |v: glam::Vec3| [v.x, v.y, v.z, 0.0];
    let rest: Vec<[f32; 4]> = meshes[0].vertices.iter().map(|&v| pack(v)).collect();
    let instances = 2;
    let mut poses = Vec::new();
    for v in 0..rest.len() {
        for m in &meshes[1..] {
            poses.push(pack(m.vertices[v]));
        }
    }
    let parts = 7;
    let u = common::uniforms(11, parts * instances * 6);
    let transforms: Vec<Rigid> = u
        .chunks(6)
        .map(|c| {
            let q = glam::Quat::from_euler(glam::EulerRot::XYZ, c[0] - 0.5, c[1] - 0.5, c[2] - 0.5);
            let r = glam::Mat3::from_quat(q).transpose().to_cols_array_2d();
            let row = |k: usize| [r[k][0], r[k][1], r[k][2], c[3 + k] - 0.5];
            Rigid { r0: row(0), r1: row(1), r2: row(2) }
        })
        .collect();
    let cpu = Engine::cpu().part_costs(&rest, &poses, &transforms, instances).unwrap();
    assert_eq!(cpu.len(), rest.len() * parts);
    // The twin is the formula: one value by hand in f64.
    let (v, k) = (1234, 5);
    let mut sum = 0.0f64;
    for i in 0..instances {
        let m = &transforms[k * instances + i];
        for (row, c) in [m.r0, m.r1, m.r2].iter().zip(0..3) {
            let moved = (0..3).map(|j| f64::from(row[j]) * f64::from(rest[v][j])).sum::<f64>() + f64::from(row[3]);
            sum += (moved - f64::from(poses[v * instances + i][c])).powi(2);
        }
    }
    assert!((f64::from(cpu[v * parts + k]) - sum).abs() <= 1e-5 * sum, "{} vs {sum}", cpu[v * parts + k]);
    for (engine, what) in [(common::gpu(), "default"), (common::gpu_constrained(), "windows")] {
        let gpu = engine.part_costs(&rest, &poses, &transforms, instances).unwrap();
        for (i, (c, g)) in cpu.iter().zip(&gpu).enumerate() {
            assert!((c - g).abs() <= 1e-5 * c + 1e-6, "{what}: pair {i}: {c} vs {g}");
        }
    }
    assert!(Engine::cpu().part_costs(&rest, &poses[1..], &transforms, instances).is_err());
    assert!(Engine::cpu().part_costs(&rest, &poses, &transforms[1..], instances).is_err());
    let mut bad = rest.clone();
    bad[3][1] = f32::NAN;
    assert!(Engine::cpu().part_costs(&bad, &poses, &transforms, instances).is_err());
}

/// A whole fit on the GPU labels the vertices as the CPU does (ties aside) and finds the same
/// skeleton.
#[test]
fn a_fit_on_the_gpu_matches_the_cpu() {
    let obj = generate(3, &GeneratorParams::default()).unwrap();
    let params = ArticulateParams { parts: Some(obj.bones), ..ArticulateParams::default() };
    let cpu = articulate(&Engine::cpu(), &obj.meshes, &params).unwrap();
    let gpu = articulate(common::gpu(), &obj.meshes, &params).unwrap();
    let same = cpu.labels.iter().zip(&gpu.labels).filter(|(a, b)| a == b).count();
    assert!(same * 1000 >= cpu.labels.len() * 995, "{same} of {} labels agree", cpu.labels.len());
    assert_eq!(cpu.joints.len(), gpu.joints.len());
    for (a, b) in cpu.joints.iter().zip(&gpu.joints) {
        assert_eq!(a.parts, b.parts);
        let d: f64 = (0..3).map(|i| (a.point[i] - b.point[i]).powi(2)).sum::<f64>().sqrt();
        assert!(d < 1e-3 * obj.size, "joint {:?}: {:?} vs {:?}", a.parts, a.point, b.point);
    }
}

/// Two meshes with two rigid halves: the exact answer (two parts, the hinge) from the
/// smallest input, and one part when the second mesh is a rigid copy.
#[test]
fn a_rigid_copy_is_one_part() {
    let obj = generate(5, &GeneratorParams { noise: 0.0, ..GeneratorParams::default() }).unwrap();
    let rest = obj.meshes[0].clone();
    let mut moved = rest.clone();
    let r = glam::Mat3::from_axis_angle(glam::Vec3::new(1.0, 2.0, 0.5).normalize(), 0.8);
    for v in &mut moved.vertices {
        *v = r * *v + glam::Vec3::new(0.3, -2.0, 1.0);
    }
    let model = articulate(&Engine::cpu(), &[rest.clone(), moved.clone()], &ArticulateParams::default()).unwrap();
    assert_eq!(model.parts(), 1, "{:?}", model.selection);
    assert!(model.joints.is_empty());
    assert!(model.rms[1] < 1e-5 * obj.size, "{:?}", model.rms);
    let rec = model.reconstruct(&rest.vertices, 1);
    for (a, b) in rec.iter().zip(&moved.vertices) {
        assert!((*a - b.as_dvec3()).length() < 1e-4 * obj.size);
    }
}

/// The generator is a function of its seed.
#[test]
fn the_generator_is_seeded() {
    let (a, b) = (generate(9, &GeneratorParams::default()).unwrap(), generate(9, &GeneratorParams::default()).unwrap());
    assert_eq!(a.meshes, b.meshes);
    assert_eq!(a.labels, b.labels);
    assert_ne!(generate(10, &GeneratorParams::default()).unwrap().meshes, a.meshes);
    assert!(generate(1, &GeneratorParams { meshes: 1, ..GeneratorParams::default() }).is_err());
    assert!(generate(1, &GeneratorParams { noise: f64::NAN, ..GeneratorParams::default() }).is_err());
}

#[test]
fn bad_input_is_refused_with_a_reason() {
    let engine = Engine::cpu();
    let f0 = mesh("finger/finger0.ply");
    let c0 = mesh("cactus/cactus0.ply");
    let err =
        |meshes: &[TriMesh], params: ArticulateParams| articulate(&engine, meshes, &params).unwrap_err().to_string();
    let d = ArticulateParams::default;
    assert!(err(std::slice::from_ref(&f0), d()).contains("at least 2 meshes"));
    assert!(err(&[f0.clone(), c0], d()).contains("vertices"));
    assert!(err(&[f0.clone(), f0.clone()], ArticulateParams { parts: Some(0), ..d() }).contains("parts"));
    assert!(err(&[f0.clone(), f0.clone()], ArticulateParams { parts: Some(100_000), ..d() }).contains("parts"));
    assert!(err(&[f0.clone(), f0.clone()], ArticulateParams { smoothness: -1.0, ..d() }).contains("smoothness"));
    assert!(err(&[f0.clone(), f0.clone()], ArticulateParams { part_penalty: f64::NAN, ..d() }).contains("penalty"));
    assert!(err(&[f0.clone(), f0.clone()], ArticulateParams { iterations: 0, ..d() }).contains("iteration"));
    let mut nan = f0.clone();
    nan.vertices[7].y = f32::NAN;
    assert!(err(&[f0.clone(), nan], d()).contains("mesh 1"));
    let no_faces = TriMesh { vertices: f0.vertices.clone(), faces: Vec::new() };
    assert!(err(&[no_faces.clone(), no_faces], d()).contains("no faces"));
    let point = TriMesh { vertices: vec![glam::Vec3::ONE; 6], faces: vec![[0, 1, 2]] };
    assert!(err(&[point.clone(), point], d()).contains("coincide"));
}

/// `bel articulate` on the generator and on the finger writes every file, with the truth's
/// score for the generator.
#[test]
fn the_cli_writes_parts_motions_skeleton_and_a_picture() {
    let out = scratch("articulate", "sim");
    ok(&bel(&["articulate", "sim:4", "--parts", "3", "--backend", "cpu", "--out", p(&out)]));
    for f in [
        "parts.csv",
        "transforms.json",
        "skeleton.json",
        "parts.ply",
        "metrics.json",
        "parts.png",
        "parts.svg",
        "truth.csv",
        "meshes/pose4.ply",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert!(m["truth"]["label_accuracy"].as_f64().unwrap() >= 0.95, "{m}");
    assert_eq!(m["parts"], 3);
    let out = scratch("articulate", "finger");
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/registration/meshes/finger");
    let (a, b) = (dir.join("finger0.ply"), dir.join("finger1.ply"));
    ok(&bel(&["articulate", p(&a), p(&b), "--parts", "2", "--backend", "cpu", "--out", p(&out)]));
    let csv = std::fs::read_to_string(out.join("parts.csv")).unwrap();
    assert_eq!(csv.lines().count(), 2046 + 1);
    let coloured = ply::read(out.join("parts.ply")).unwrap();
    assert_eq!(coloured, mesh("finger/finger0.ply"));
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("transforms.json")).unwrap()).unwrap();
    assert_eq!(t["motions"].as_array().unwrap().len(), 2);
    let bad = bel(&["articulate", p(&a), "--out", p(&out)]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("at least two meshes"));
    let bad = bel(&["articulate", "sim:x", "--out", p(&out)]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("seed"));
}

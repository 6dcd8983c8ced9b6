//! Closest points on a mesh through its BVH (`closest_point` kernel): the CPU twin equals
//! brute force over every triangle, and the GPU equals the CPU twin within f32 rounding, on the
//! bundled finger and cactus meshes, with windows past a small binding too.

mod common;

use bel::Engine;
use bel::geometry::{MeshBvh, closest_point_brute_force, ply};
use glam::Vec3;

fn mesh(rel: &str) -> bel::geometry::TriMesh {
    ply::read(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/registration/meshes").join(rel)).unwrap()
}

/// `n` seeded queries in the mesh's box grown by a fifth on every side.
fn queries(bvh: &MeshBvh, n: usize, seed: u64) -> Vec<Vec3> {
    let (lo, hi) = bvh.bounds();
    let (lo, hi) = (lo - (hi - lo) * 0.2, hi + (hi - lo) * 0.2);
    let u = Engine::cpu().uniforms(seed, 0, 0, 3 * n).unwrap();
    u.chunks(3).map(|c| lo + (hi - lo) * Vec3::new(c[0], c[1], c[2])).collect()
}

fn agree(cpu: &[bel::geometry::ClosestPoint], gpu: &[bel::geometry::ClosestPoint], scale: f32, what: &str) {
    assert_eq!(cpu.len(), gpu.len());
    let mut same_face = 0;
    for (i, (c, g)) in cpu.iter().zip(gpu).enumerate() {
        let tol = 1e-5 * c.dist_sq + 1e-9 * scale * scale;
        assert!((c.dist_sq - g.dist_sq).abs() <= tol, "{what} query {i}: {} vs {}", c.dist_sq, g.dist_sq);
        if c.face == g.face {
            same_face += 1;
            assert!((c.point - g.point).length() <= 1e-4 * scale, "{what} query {i}: {:?} vs {:?}", c.point, g.point);
        }
    }
    // Ties (a query nearest a shared vertex or edge) may pick either face; they are rare.
    assert!(same_face * 100 >= cpu.len() * 95, "{what}: only {same_face} of {} faces agree", cpu.len());
}

#[test]
fn cpu_twin_equals_brute_force_and_gpu_equals_cpu() {
    for rel in ["finger/finger0.ply", "cactus/cactus0.ply"] {
        let m = mesh(rel);
        let bvh = MeshBvh::build(&m).unwrap();
        let (lo, hi) = bvh.bounds();
        let scale = (hi - lo).length();
        let qs = queries(&bvh, 20_000, 5);
        let cpu = Engine::cpu().closest_points(&bvh, &qs).unwrap();
        for (q, c) in qs.iter().zip(&cpu).step_by(97) {
            let b = closest_point_brute_force(&m, *q).unwrap();
            assert!((b.dist_sq - c.dist_sq).abs() <= 1e-6 * b.dist_sq.max(1e-12), "{rel}: {b:?} vs {c:?}");
        }
        let gpu = common::gpu().closest_points(&bvh, &qs).unwrap();
        agree(&cpu, &gpu, scale, rel);
        // Windows of queries and a folded 2-D grid, on an engine with small limits.
        let small = common::gpu_with(bel::GpuOptions {
            max_workgroups_per_dim: Some(16),
            max_binding_bytes: Some(1 << 19),
            ..bel::GpuOptions::default()
        });
        agree(&cpu, &small.closest_points(&bvh, &qs).unwrap(), scale, "small limits");
    }
}

#[test]
fn bad_queries_are_errors() {
    let bvh = MeshBvh::build(&mesh("finger/finger0.ply")).unwrap();
    let err = Engine::cpu().closest_points(&bvh, &[Vec3::ZERO, Vec3::new(f32::NAN, 0.0, 0.0)]).unwrap_err();
    assert!(err.to_string().contains("query point 1 is not finite"), "{err}");
    assert!(Engine::cpu().closest_points(&bvh, &[]).unwrap().is_empty());
}

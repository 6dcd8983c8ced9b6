//! The bundled registration meshes: they load, share connectivity within a pose set, survive
//! every writer and reader, and the closest-point and geodesic code run on the larger cactus.

use std::path::PathBuf;

use bel_geometry::mesh::Validation;
use bel_geometry::sampling::{Metric, farthest_point_sampling};
use bel_geometry::{EdgeGraph, HeatGeodesics, MeshBvh, TriMesh, closest_point_brute_force, ply, read_mesh, write_mesh};
use glam::Vec3;

fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../data/registration/meshes").join(rel)
}

#[test]
fn pose_sets_load_with_shared_connectivity() {
    for (a, b, nv, nf) in
        [("finger/finger0", "finger/finger1", 2046, 4088), ("cactus/cactus0", "cactus/cactus6", 5261, 10518)]
    {
        let ma = read_mesh(data(&format!("{a}.ply"))).unwrap();
        let mb = read_mesh(data(&format!("{b}.ply"))).unwrap();
        assert_eq!((ma.vertices.len(), ma.faces.len()), (nv, nf), "{a}");
        assert_eq!(ma.faces, mb.faces, "{a} and {b} share the face list");
        assert_eq!(ma.validate().unwrap(), Validation::default());
        assert_ne!(ma.vertices, mb.vertices);
    }
}

#[test]
fn every_format_round_trips_a_data_mesh() {
    let mesh = ply::read(data("finger/finger1.ply")).unwrap();
    let dir = std::env::temp_dir().join(format!("bel-geometry-rt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for name in ["m.ply", "m.obj", "m.off"] {
        let path = dir.join(name);
        write_mesh(&path, &mesh).unwrap();
        assert_eq!(read_mesh(&path).unwrap(), mesh, "{name}");
    }
    let ascii = dir.join("ascii.ply");
    ply::write(&ascii, &mesh, ply::Encoding::Ascii).unwrap();
    assert_eq!(ply::read(&ascii).unwrap(), mesh);
    // STL keeps corners per triangle: read back, the shared ones are welded again, so the faces
    // are the same triangles although the vertices come in first-use order.
    let stl = dir.join("m.stl");
    write_mesh(&stl, &mesh).unwrap();
    let back = read_mesh(&stl).unwrap();
    assert_eq!(back.faces.len(), mesh.faces.len());
    assert!((0..mesh.faces.len()).all(|f| back.corners(f) == mesh.corners(f)));
    let used = mesh.faces.iter().flatten().collect::<std::collections::HashSet<_>>().len();
    assert_eq!(back.vertices.len(), used);
    let e = read_mesh(dir.join("m.xyz")).unwrap_err().to_string();
    assert!(e.contains("unsupported mesh extension"), "{e}");
    let e = read_mesh(dir.join("missing.ply")).unwrap_err().to_string();
    assert!(e.contains("missing.ply"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn cactus_closest_points_and_geodesics() {
    let mesh: TriMesh = ply::read(data("cactus/cactus0.ply")).unwrap();
    let bvh = MeshBvh::build(&mesh).unwrap();
    let (lo, hi) = bvh.bounds();
    // A deterministic lattice of queries around the mesh, including far outside it.
    let queries: Vec<Vec3> = (0..1000)
        .map(|i| {
            let t = Vec3::new((i % 10) as f32, (i / 10 % 10) as f32, (i / 100) as f32) / 9.0;
            lo - 0.3 * (hi - lo) + t * 1.6 * (hi - lo)
        })
        .collect();
    for (q, hit) in queries.iter().zip(bvh.closest_points(&queries).unwrap()) {
        let slow = closest_point_brute_force(&mesh, *q).unwrap();
        assert!((hit.dist_sq.sqrt() - slow.dist_sq.sqrt()).abs() <= 1e-6 * slow.dist_sq.sqrt().max(1.0));
    }
    let many: Vec<Vec3> = (0..200_000)
        .map(|i| {
            let t = Vec3::new((i % 59) as f32 / 58.0, (i / 59 % 61) as f32 / 60.0, (i / 3599) as f32 / 55.0);
            lo - 0.1 * (hi - lo) + t * 1.2 * (hi - lo)
        })
        .collect();
    let start = std::time::Instant::now();
    let hits = bvh.closest_points(&many).unwrap();
    let query_time = start.elapsed();
    assert!(hits.iter().all(|h| h.dist_sq.is_finite()));
    println!(
        "cactus0: {} BVH nodes, depth {}; {} closest-point queries in {query_time:.2?} (rayon, {} threads)",
        bvh.nodes().len(),
        bvh.depth(),
        many.len(),
        rayon::current_num_threads()
    );
    let start = std::time::Instant::now();
    let heat = HeatGeodesics::new(&mesh).unwrap();
    let factor_time = start.elapsed();
    let picks = farthest_point_sampling(&mesh, 16, 0, Metric::Geodesic).unwrap().vertices;
    let start = std::time::Instant::now();
    let fields = heat.distances_from_each(&picks).unwrap();
    let solve_time = start.elapsed();
    let graph = EdgeGraph::new(&mesh).unwrap();
    let mut ratio = (0.0, 0);
    for (s, f) in picks.iter().zip(&fields) {
        let d = graph.distances(&[*s]).unwrap();
        let far = 0.2 * d.iter().copied().fold(0.0, f64::max);
        for (h, d) in f.iter().zip(&d) {
            // Near the source both are tiny and their ratio is noise.
            if *d > far {
                ratio.0 += d / h;
                ratio.1 += 1;
            }
        }
    }
    let mean_ratio = ratio.0 / f64::from(ratio.1);
    println!(
        "cactus0: heat factorisation {factor_time:.2?}, 16 sources batched {solve_time:.2?}, mean Dijkstra/heat {mean_ratio:.4}"
    );
    assert!((1.0..1.25).contains(&mean_ratio));
}

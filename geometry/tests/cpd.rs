//! Coherent Point Drift on the bundled data: rigid recovery of a known similarity (2-D fish, 3-D
//! finger vertices), non-rigid registration of the CPD fish pair against its index ground truth,
//! outliers, and the typed errors for bad input.

use std::path::PathBuf;

use bel_geometry::GeometryError;
use bel_geometry::cpd::{self, NonRigidParams, RigidParams};
use bel_geometry::points::read_points_2d;
use bel_geometry::sampling::{Metric, farthest_point_sampling};
use bel_geometry::{EdgeGraph, read_mesh};

fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../data/registration").join(rel)
}

fn fish(name: &str) -> Vec<[f64; 2]> {
    read_points_2d(data(&format!("pointsets-2d/{name}"))).unwrap().into_iter().map(|p| p.to_array()).collect()
}

fn dist<const D: usize>(a: &[f64; D], b: &[f64; D]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

fn mean_error<const D: usize>(a: &[[f64; D]], b: &[[f64; D]]) -> f64 {
    a.iter().zip(b).map(|(p, q)| dist(p, q)).sum::<f64>() / a.len() as f64
}

fn accuracy(corr: &[usize]) -> f64 {
    corr.iter().enumerate().filter(|&(i, &j)| i == j).count() as f64 / corr.len() as f64
}

fn apply<const D: usize>(r: &[[f64; D]; D], s: f64, t: &[f64; D], p: &[f64; D]) -> [f64; D] {
    std::array::from_fn(|i| s * (0..D).map(|j| r[i][j] * p[j]).sum::<f64>() + t[i])
}

#[test]
fn rigid_recovers_a_known_similarity_on_the_fish() {
    let x = fish("cpd_fish_X.csv");
    let (angle, scale, shift) = (0.5f64, 1.3, [0.4, -0.2]);
    let r = [[angle.cos(), -angle.sin()], [angle.sin(), angle.cos()]];
    let moved: Vec<[f64; 2]> = x.iter().map(|p| apply(&r, scale, &shift, p)).collect();
    let res = cpd::rigid(&moved, &x, &RigidParams::default()).unwrap();
    // The fit must undo the motion: R_fit = R(-angle), s_fit = 1/scale, t_fit = -R(-angle) shift / scale.
    let rot_err = (res.rotation[1][0].atan2(res.rotation[0][0]) + angle).abs();
    let t_true: [f64; 2] = std::array::from_fn(|i| -(r[0][i] * shift[0] + r[1][i] * shift[1]) / scale);
    let t_err = dist(&res.translation, &t_true) / dist(&t_true, &[0.0; 2]);
    println!(
        "rigid fish: rotation error {rot_err:e} rad, translation {t_err:e} rel, scale {:e}, {} iterations, sigma2 {:e}",
        res.scale * scale - 1.0,
        res.iterations,
        res.sigma2
    );
    assert!(rot_err < 1e-6, "rotation error {rot_err}");
    assert!(t_err < 1e-6, "translation error {t_err}");
    assert!((res.scale * scale - 1.0).abs() < 1e-6);
    assert!(res.converged);
    assert!(mean_error(&res.points, &x) < 1e-9);
    assert_eq!(accuracy(&res.correspondence), 1.0);
    for (p, q) in moved.iter().zip(&res.points) {
        assert!(dist(&res.apply(*p), q) < 1e-12);
    }
}

#[test]
fn rigid_recovers_a_known_motion_in_3d_without_scale() {
    let mesh = read_mesh(data("meshes/finger/finger0.ply")).unwrap();
    let x: Vec<[f64; 3]> = cpd::mesh_points(&mesh).into_iter().step_by(7).collect();
    // Rotation by 0.4 rad about the unit axis (1, 2, 2)/3, Rodrigues' formula.
    let (k, th) = ([1.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0], 0.4f64);
    let kx = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
    let r: [[f64; 3]; 3] = std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            let kk: f64 = (0..3).map(|l| kx[i][l] * kx[l][j]).sum();
            f64::from(u8::from(i == j)) + th.sin() * kx[i][j] + (1.0 - th.cos()) * kk
        })
    });
    let shift = [0.3, -0.5, 0.8];
    let moved: Vec<[f64; 3]> = x.iter().map(|p| apply(&r, 1.0, &shift, p)).collect();
    let res = cpd::rigid(&moved, &x, &RigidParams { estimate_scale: false, ..RigidParams::default() }).unwrap();
    // R_fit R should be the identity; for small angles |R_fit R - I|_F / sqrt 2 is the angle.
    let rot_err = (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| {
            let e: f64 = (0..3).map(|l| res.rotation[i][l] * r[l][j]).sum::<f64>() - f64::from(u8::from(i == j));
            e * e
        })
        .sum::<f64>()
        .sqrt()
        / 2f64.sqrt();
    println!("rigid 3-D: rotation error {rot_err:e} rad, {} iterations, sigma2 {:e}", res.iterations, res.sigma2);
    assert!(rot_err < 1e-6, "rotation error {rot_err}");
    assert_eq!(res.scale, 1.0);
    assert!(mean_error(&res.points, &x) < 1e-6);
    assert_eq!(accuracy(&res.correspondence), 1.0);
}

/// pycpd 2.0 with the same defaults gives mean error 0.03925, 18 iterations, sigma^2 2.189e-3 and
/// accuracy 79/91 = 0.868 (`benches/peers/pycpd_fish.py`); the bounds leave a little room.
#[test]
fn nonrigid_registers_the_fish_pair() {
    let (x, y) = (fish("cpd_fish_X.csv"), fish("cpd_fish_Y.csv"));
    let before = mean_error(&y, &x);
    let res = cpd::nonrigid(&y, &x, &NonRigidParams::default()).unwrap();
    let (err, acc) = (mean_error(&res.points, &x), accuracy(&res.correspondence));
    println!(
        "non-rigid fish: mean error {before:.4} -> {err:.5}, accuracy {acc:.4}, {} iterations, sigma2 {:e}",
        res.iterations, res.sigma2
    );
    assert!(err < 0.045, "mean error {err}");
    assert!(acc >= 0.85, "accuracy {acc}");
    assert!(res.converged);
    assert_eq!(res.coefficients.len(), y.len());
    // The E-step's parallel sums are added in a fixed order, so a rerun is bit-identical.
    assert_eq!(cpd::nonrigid(&y, &x, &NonRigidParams::default()).unwrap(), res);

    // beta = 2 is wide for a fish of extent 2, so G's spectrum decays fast: rank 12 reproduces the
    // full solve to 5 digits, rank 8 is close (measured 0.0370, 0.879), rank 5 is not (0.082).
    let low = cpd::nonrigid(&y, &x, &NonRigidParams { low_rank: Some(8), ..NonRigidParams::default() }).unwrap();
    let (lerr, lacc) = (mean_error(&low.points, &x), accuracy(&low.correspondence));
    println!("non-rigid fish, rank 8: mean error {lerr:.5}, accuracy {lacc:.4}, {} iterations", low.iterations);
    assert!(lerr < 0.045, "low-rank mean error {lerr}");
    assert!(lacc >= 0.85, "low-rank accuracy {lacc}");
}

/// With w > 0 the uniform term absorbs clutter: targets with 40 uniform outliers and one far
/// enough that its posterior column underflows entirely still register, and nothing is NaN.
#[test]
fn outlier_weight_absorbs_clutter() {
    let (x, y) = (fish("cpd_fish_X.csv"), fish("cpd_fish_Y.csv"));
    let mut rng = bel_kernels::philox::Sequence::new(7);
    let mut cluttered = x.clone();
    cluttered.extend((0..40).map(|_| [4.0 * rng.uniform() - 2.0, 4.0 * rng.uniform() - 2.0]));
    cluttered.push([1e6, -1e6]);
    let plain = cpd::nonrigid(&y, &cluttered, &NonRigidParams::default()).unwrap();
    let plain_err = mean_error(&plain.points, &x);
    let res = cpd::nonrigid(&y, &cluttered, &NonRigidParams { w: 0.5, ..NonRigidParams::default() }).unwrap();
    let (err, acc) = (mean_error(&res.points, &x), accuracy(&res.correspondence));
    println!(
        "non-rigid fish + 41 outliers: w = 0 mean error {plain_err:.4}; w = 0.5 mean error {err:.5}, accuracy {acc:.4}"
    );
    // Measured: w = 0 stays at 0.489 (the far outlier inflates sigma^2), w = 0.5 gives 0.0237 and 0.945.
    assert!(plain_err > 0.3, "w = 0 should fail on this clutter, got {plain_err}");
    assert!(err < 0.03, "mean error {err}");
    assert!(acc >= 0.9, "accuracy {acc}");
    assert!(res.sigma2.is_finite() && res.points.iter().flatten().all(|c| c.is_finite()));
}

#[test]
fn bad_input_is_a_typed_error() {
    let x = fish("cpd_fish_X.csv");
    let rp = RigidParams::default();
    let np = NonRigidParams::default();
    let empty: &[[f64; 2]] = &[];
    assert!(matches!(cpd::rigid(empty, &x, &rp), Err(GeometryError::EmptyPoints("moving"))));
    assert!(matches!(cpd::nonrigid(&x, empty, &np), Err(GeometryError::EmptyPoints("target"))));
    let mut nan = x.clone();
    nan[5][1] = f64::NAN;
    assert!(matches!(cpd::rigid(&nan, &x, &rp), Err(GeometryError::NonFinitePoint { set: "moving", index: 5 })));
    nan[5][1] = f64::INFINITY;
    assert!(matches!(cpd::nonrigid(&x, &nan, &np), Err(GeometryError::NonFinitePoint { set: "target", index: 5 })));
    for (params, name) in [
        (NonRigidParams { w: 1.0, ..np.clone() }, "w"),
        (NonRigidParams { w: f64::NAN, ..np.clone() }, "w"),
        (NonRigidParams { beta: 0.0, ..np.clone() }, "beta"),
        (NonRigidParams { lambda: f64::NAN, ..np.clone() }, "lambda"),
        (NonRigidParams { sigma2: Some(-1.0), ..np.clone() }, "sigma2"),
        (NonRigidParams { tolerance: f64::NAN, ..np.clone() }, "tolerance"),
        (NonRigidParams { low_rank: Some(0), ..np.clone() }, "low_rank"),
    ] {
        match cpd::nonrigid(&x, &x, &params) {
            Err(GeometryError::Parameter { name: got, .. }) => assert_eq!(got, name),
            other => panic!("{name}: expected a parameter error, got {other:?}"),
        }
    }
    assert!(matches!(
        cpd::rigid(&x, &x, &RigidParams { w: -0.1, ..rp.clone() }),
        Err(GeometryError::Parameter { name: "w", .. })
    ));
    // All points in one place: the initial variance is 0 and there is nothing to register.
    let same = vec![[1.0, 2.0]; 4];
    assert!(matches!(cpd::rigid(&same, &same, &rp), Err(GeometryError::Degenerate(_))));
    assert!(matches!(cpd::nonrigid(&same, &same, &np), Err(GeometryError::Degenerate(_))));
    // One moving point has no scale to estimate, but a fixed-scale fit (a translation) works.
    let one = [[0.5, 0.5]];
    assert!(matches!(cpd::rigid(&one, &x, &rp), Err(GeometryError::Degenerate(_))));
    let fixed = cpd::rigid(&one, &x, &RigidParams { estimate_scale: false, ..rp.clone() }).unwrap();
    assert!(fixed.points[0].iter().all(|c| c.is_finite()));
    // Zero-dimensional points carry no geometry.
    let zero: Vec<[f64; 0]> = vec![[]; 3];
    assert!(matches!(cpd::rigid(&zero, &zero, &rp), Err(GeometryError::Invalid(_))));
    // Mismatched set sizes are fine (CPD needs no pairing); mismatched dimensions cannot be
    // expressed, since both sets are `[[f64; D]]` with one D.
    assert!(cpd::nonrigid(&x[..40], &x, &np).is_ok());
    // A tiny initial variance must not turn into NaN: the far targets' posteriors stay defined.
    let tiny = cpd::nonrigid(&fish("cpd_fish_Y.csv"), &x, &NonRigidParams { sigma2: Some(1e-12), ..np }).unwrap();
    assert!(tiny.sigma2.is_finite() && tiny.points.iter().flatten().all(|c| c.is_finite()));
}

/// Finger pose 0 (500 farthest-point samples of its vertices) onto all vertices of pose 1,
/// shuffled and rigidly moved so nothing relies on vertex order or pre-alignment: rigid CPD, then
/// non-rigid CPD from the rigid result. Vertex i of one pose is vertex i of the other, so each
/// match's error is the edge-graph geodesic distance on pose 1 between the matched and the true
/// vertex, reported relative to sqrt(area). Release build recommended:
/// `cargo test --release -p bel-geometry --test cpd -- --ignored --nocapture`.
#[test]
#[ignore = "a few seconds in release, much longer in debug"]
fn finger_vertices_register_with_geodesic_ground_truth() {
    let template = read_mesh(data("meshes/finger/finger0.ply")).unwrap();
    let scan = read_mesh(data("meshes/finger/finger1.ply")).unwrap();
    let sample = farthest_point_sampling(&template, 500, 0, Metric::Euclidean).unwrap().vertices;
    let all0 = cpd::mesh_points(&template);
    let moving: Vec<[f64; 3]> = sample.iter().map(|&v| all0[v as usize]).collect();

    let mut rng = bel_kernels::philox::Sequence::new(2024);
    let mut perm: Vec<usize> = (0..scan.vertices.len()).collect();
    rng.shuffle(&mut perm);
    // A random rotation of 0.3-0.6 rad about a random axis, and a shift of about the finger's size.
    let axis = {
        let a = [rng.uniform() - 0.5, rng.uniform() - 0.5, rng.uniform() - 0.5];
        let n = dist(&a, &[0.0; 3]);
        a.map(|c| c / n)
    };
    let th = 0.3 + 0.3 * rng.uniform();
    let kx = [[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]];
    let r: [[f64; 3]; 3] = std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            let kk: f64 = (0..3).map(|l| kx[i][l] * kx[l][j]).sum();
            f64::from(u8::from(i == j)) + th.sin() * kx[i][j] + (1.0 - th.cos()) * kk
        })
    });
    let shift = [4.0 * rng.uniform() - 2.0, 4.0 * rng.uniform() - 2.0, 4.0 * rng.uniform() - 2.0];
    let all1 = cpd::mesh_points(&scan);
    let target: Vec<[f64; 3]> = perm.iter().map(|&v| apply(&r, 1.0, &shift, &all1[v])).collect();

    let graph = EdgeGraph::new(&scan).unwrap();
    let unit = scan.total_area().sqrt();
    let geo: Vec<Vec<f64>> = sample.iter().map(|&v| graph.distances(&[v]).unwrap()).collect();
    let shares = |corr: &[usize]| {
        let err: Vec<f64> = corr.iter().zip(&geo).map(|(&k, d)| d[perm[k]] / unit).collect();
        let within = |t: f64| err.iter().filter(|&&e| e <= t).count() as f64 / err.len() as f64;
        (within(0.05), within(0.1), err.iter().sum::<f64>() / err.len() as f64)
    };

    let start = std::time::Instant::now();
    let rigid = cpd::rigid(&moving, &target, &RigidParams::default()).unwrap();
    let t_rigid = start.elapsed().as_secs_f64();
    let (r05, r10, rmean) = shares(&rigid.correspondence);
    println!(
        "finger rigid: {:.3} within 0.05, {:.3} within 0.1 sqrt(area) (sqrt(area) = {unit:.3}), mean {rmean:.4}; \
         {} iterations, sigma2 {:.3e}, scale {:.4}, {t_rigid:.2} s",
        r05, r10, rigid.iterations, rigid.sigma2, rigid.scale
    );
    assert!(r10 > 0.45, "rigid: {r10} within 0.1");
    // Measured (2-core VM): pycpd's absolute tolerance 1e-3 on sigma^2 stops after 8 iterations
    // here (0.426 / 0.844); 1e-6 runs on to 0.866 / 1.000 (beta 2) and 0.984 / 1.000 (beta 3).
    for (beta, tolerance, min05, min10) in [(2.0, 1e-3, 0.35, 0.8), (2.0, 1e-6, 0.8, 0.99), (3.0, 1e-6, 0.95, 0.99)] {
        let params = NonRigidParams { beta, tolerance, max_iterations: 300, ..NonRigidParams::default() };
        let start = std::time::Instant::now();
        let res = cpd::nonrigid(&rigid.points, &target, &params).unwrap();
        let secs = start.elapsed().as_secs_f64();
        let (n05, n10, nmean) = shares(&res.correspondence);
        println!(
            "finger rigid + non-rigid (beta {beta}, lambda 2, tolerance {tolerance:e}): {n05:.3} within 0.05, \
             {n10:.3} within 0.1, mean {nmean:.4}; {} iterations, sigma2 {:.3e}, {secs:.2} s",
            res.iterations, res.sigma2
        );
        assert!(n05 >= min05 && n10 >= min10, "beta {beta}, tolerance {tolerance}: {n05} / {n10}");
    }
}

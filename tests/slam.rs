//! SLAM: FastSLAM on CPU and GPU makes the same association decisions and follows the same
//! trajectory (within the documented tolerance) on the simulator and on the first 500 Victoria
//! Park scans; errors on bad input.

mod common;

use bel::Engine;
use bel::slam::data::{Dataset, Event, Observation};
use bel::slam::fastslam::{FastSlam, FastSlamConfig, Version};
use bel::slam::filter::SlamFilter;
use bel::slam::sim::{SimConfig, simulate};
use bel::slam::victoria;

/// CPU and GPU trajectories may differ by this much (m): the float steps differ by a few ulps
/// per scan (GPU sin/cos/atan2/sqrt and fused multiply-adds) and the differences accumulate.
const TRAJECTORY_TOLERANCE_M: f64 = 0.05;

fn victoria_500() -> Dataset {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/victoria-park");
    victoria::load(&dir).unwrap().first_scans(500)
}

fn run(engine: &Engine, ds: &Dataset, version: Version, particles: usize) -> FastSlam {
    let cfg = FastSlamConfig { version, particles, seed: 7, ..FastSlamConfig::default() };
    let mut f = FastSlam::new(engine.clone(), ds.setup, cfg).unwrap();
    drive(&mut f, ds);
    f
}

fn drive(f: &mut FastSlam, ds: &Dataset) {
    for e in &ds.events {
        match e {
            Event::Odometry { u, dt, .. } => f.odometry(*u, *dt).unwrap(),
            Event::Scan { t, obs } => f.scan(*t, obs).unwrap(),
            Event::Gps { .. } | Event::Robot { .. } => {}
        }
    }
}

fn compare(ds: &Dataset, version: Version, particles: usize) {
    let cpu = run(&Engine::cpu(), ds, version, particles);
    let gpu = run(common::gpu(), ds, version, particles);
    let what = format!("{} {version:?} x{particles}", ds.name);
    assert_eq!(cpu.decision_digest(), gpu.decision_digest(), "{what}: association or resampling decisions differ");
    let (a, b) = (cpu.trajectory(), gpu.trajectory());
    assert_eq!(a.len(), b.len());
    let worst = a.iter().zip(&b).map(|(p, q)| (p.1[0] - q.1[0]).hypot(p.1[1] - q.1[1])).fold(0.0, f64::max);
    assert!(worst < TRAJECTORY_TOLERANCE_M, "{what}: trajectories differ by {worst} m");
    assert_eq!(cpu.landmark_count(), gpu.landmark_count(), "{what}");
    assert!(cpu.landmark_count() > 0);
}

/// On the simulator the runs are compared over 180 scans. Over longer runs with resampling a
/// near-tie can flip one ancestor: the quantised resampling itself is exact, but the weights it
/// gets differ by f32 rounding of the likelihoods (~1e-5 relative); sim:3 with 20 FastSLAM 1.0
/// particles first flips at scan 185 on lavapipe. Association decisions alone (no resampling)
/// agree over the whole 300-scan run.
#[test]
fn fastslam_cpu_and_gpu_agree_on_the_simulator() {
    let ds = simulate(&SimConfig { seed: 3, scans: 300, ..SimConfig::default() }).unwrap();
    compare(&ds.clone().first_scans(180), Version::One, 20);
    compare(&ds.clone().first_scans(180), Version::Two, 20);
    let no_resampling = |v| {
        let cfg =
            FastSlamConfig { version: v, particles: 20, seed: 7, resample_below: 0.0, ..FastSlamConfig::default() };
        let go = |e: &Engine| {
            let mut f = FastSlam::new(e.clone(), ds.setup, cfg).unwrap();
            drive(&mut f, &ds);
            f.decision_digest()
        };
        assert_eq!(go(&Engine::cpu()), go(common::gpu()), "{v:?} without resampling");
    };
    no_resampling(Version::One);
    no_resampling(Version::Two);
}

/// A scan with many controls (a long odometry gap) runs through the same poses on both sides.
#[test]
fn a_long_run_of_controls_predicts_the_same_poses() {
    use bel::kernels::fastslam::{SlamControl, SlamParams, SlamPose};
    for (algo, model) in [(1u32, 0u32), (1, 1), (2, 0)] {
        let p = SlamParams {
            particles: 100,
            n_controls: 1000,
            algo,
            model,
            veh_l: 2.83,
            veh_h: 0.76,
            veh_a: 3.78,
            veh_b: 0.5,
            sigma_u1: 0.3,
            sigma_u2: 0.02,
            key_lo: 3,
            ..SlamParams::default()
        };
        let controls: Vec<SlamControl> = (0..1000)
            .map(|i| SlamControl { u1: 3.0, u2: 0.2 * (i as f32 * 0.01).sin(), dt: 0.025, pad0: 0.0 })
            .collect();
        let start = SlamPose { x: 70.0, y: -20.0, theta: 1.0, ..SlamPose::default() };
        let (mut a, mut b) = (vec![start; 100], vec![start; 100]);
        Engine::cpu().fastslam_predict(&p, &controls, &mut a).unwrap();
        common::gpu().fastslam_predict(&p, &controls, &mut b).unwrap();
        let worst = a.iter().zip(&b).map(|(p, q)| (p.x - q.x).hypot(p.y - q.y)).fold(0f32, f32::max);
        assert!(worst < 1e-3, "algo {algo} model {model}: poses differ by {worst} m after 1000 controls");
        let spread = a.iter().map(|p| (p.x - a[0].x).hypot(p.y - a[0].y)).fold(0f32, f32::max);
        assert_eq!(spread > 0.1, algo == 1, "only FastSLAM 1.0 samples controls");
    }
}

#[test]
fn fastslam_cpu_and_gpu_agree_on_victoria_park() {
    let ds = victoria_500();
    compare(&ds, Version::Two, 1);
    compare(&ds, Version::One, 10);
}

#[test]
fn bad_input_is_an_error_not_a_nan() {
    let ds = victoria_500();
    let setup = ds.setup;
    assert!(FastSlam::new(Engine::cpu(), setup, FastSlamConfig { particles: 0, ..FastSlamConfig::default() }).is_err());
    let mut f = FastSlam::new(Engine::cpu(), setup, FastSlamConfig::default()).unwrap();
    assert!(f.odometry([f64::NAN, 0.0], 0.025).is_err());
    assert!(f.scan(1.0, &[Observation { range: -1.0, bearing: 0.0 }]).is_err());
    assert!(f.scan(1.0, &[Observation { range: 5.0, bearing: f64::INFINITY }]).is_err());
    let missing = std::env::temp_dir().join("bel-no-such-dir");
    let e = victoria::load(&missing).unwrap_err().to_string();
    assert!(e.contains("odometry.csv"), "{e}");
}

/// The paper's claim on the full Victoria Park run: FastSLAM 2.0 with a single particle is as
/// accurate as EKF-SLAM (here: RMS against GPS within 15% of EKF's, or better).
#[test]
fn fastslam2_with_one_particle_matches_ekf_on_victoria_park() {
    use bel::slam::ekf::EkfConfig;
    use bel::slam::run::{Algorithm, RunConfig, run as run_filter};
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/victoria-park");
    let ds = victoria::load(&dir).unwrap();
    let rms = |algorithm| {
        let cfg = RunConfig {
            algorithm,
            fastslam: FastSlamConfig { particles: 1, ..FastSlamConfig::for_version(Version::Two) },
            ekf: EkfConfig::default(),
        };
        run_filter(&Engine::cpu(), &ds, &cfg, |_, _| {}).unwrap().gps_fit.unwrap().rms_m
    };
    let (ekf, fs2) = (rms(Algorithm::Ekf), rms(Algorithm::FastSlam2));
    assert!(ekf < 4.0, "EKF-SLAM RMS against GPS {ekf} m");
    assert!(fs2 <= 1.15 * ekf, "FastSLAM 2.0 x1 {fs2} m vs EKF {ekf} m");
}

/// #15's done-when on the real data: more particles are no worse than one. Untempered
/// (likelihood power 1) FastSLAM 2.0 with 100 particles averaged 3.01 m RMS against GPS over
/// filter seeds 1-4, against 1.81 m with one particle: the detections' errors persist from scan
/// to scan, the weights counted them as independent and resampling kept the wrong particles.
/// With Victoria Park's likelihood power of 0.1 the 100-particle mean is 1.75 m.
#[test]
fn fastslam2_with_100_particles_is_no_worse_than_with_one_on_victoria_park() {
    use bel::slam::run::{Algorithm, RunConfig, run as run_filter};
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/victoria-park");
    let ds = victoria::load(&dir).unwrap();
    assert_eq!(ds.setup.likelihood_power, victoria::LIKELIHOOD_POWER);
    let mean_rms = |particles| {
        let seeds = 1..=4u64;
        let total: f64 = seeds
            .clone()
            .map(|seed| {
                let cfg = RunConfig::new(Algorithm::FastSlam2, particles, seed);
                run_filter(&Engine::cpu(), &ds, &cfg, |_, _| {}).unwrap().gps_fit.unwrap().rms_m
            })
            .sum();
        total / seeds.count() as f64
    };
    let (one, hundred) = (mean_rms(1), mean_rms(100));
    assert!(hundred <= one, "mean RMS against GPS over seeds 1-4: {hundred} m with 100 particles, {one} m with 1");
}

#[test]
fn a_likelihood_power_outside_zero_to_one_is_refused_by_the_filter_and_the_data_set() {
    let mut ds = simulate(&SimConfig { scans: 5, ..SimConfig::default() }).unwrap();
    for bad in [0.0, -0.5, 1.5, f64::NAN] {
        ds.setup.likelihood_power = bad;
        let e = FastSlam::new(Engine::cpu(), ds.setup, FastSlamConfig::default()).err().expect("refused").to_string();
        assert!(e.contains("likelihood power"), "{e}");
        assert!(ds.validate().unwrap_err().to_string().contains("likelihood power"));
    }
    // FastSLAM 1.0 is untempered unless told, however its configuration was built; 2.0 takes the
    // data set's power.
    ds.setup.likelihood_power = 0.1;
    let one = FastSlamConfig { version: Version::One, ..FastSlamConfig::default() };
    assert_eq!(one.power(&ds.setup), 1.0);
    assert_eq!(FastSlamConfig::for_version(Version::Two).power(&ds.setup), 0.1);
    assert_eq!(FastSlamConfig { likelihood_power: Some(0.5), ..one }.power(&ds.setup), 0.5);
}

//! EKF-SLAM and FastSLAM against the truth on seeded simulated worlds of graded difficulty
//! ([`bel::slam::worlds`]), whose noise is the filters' model: the map holds the landmarks the
//! sensor saw (not clutter, not duplicates), and FastSLAM stays within a factor of EKF's RMS
//! position error on the default world. What the tests do not assert, and why, is in the README
//! (FastSLAM section): FastSLAM 2.0's pose NEES and its RMS on the large loop.

use bel::Engine;
use bel::slam::data::Dataset;
use bel::slam::run::{Algorithm, RunConfig, RunResult, run};
use bel::slam::sim::simulate;
use bel::slam::worlds::world;

fn filter(ds: &Dataset, algorithm: Algorithm, particles: usize) -> RunResult {
    run(&Engine::cpu(), ds, &RunConfig::new(algorithm, particles, 1), |_, _| {}).unwrap()
}

/// Before provisional landmarks were dropped when they left the view unconfirmed, every filter
/// kept clutter seen once at the edge of the view: 149 landmarks for 114 on the default world.
/// The large loop's bound is 15%: FastSLAM maps 8-15% more there, over seeds (the README's
/// graded-worlds table), where a duplicate is made at the loop closure.
#[test]
fn the_map_holds_the_landmarks_the_sensor_saw_twice_on_the_default_world_and_the_large_loop() {
    for (difficulty, seed, bound) in [(0.0, 1, 0.1), (0.5, 2, 0.15)] {
        let w = world(difficulty, seed);
        let ds = simulate(&w.sim).unwrap();
        let seen = ds.truth.as_ref().unwrap().landmarks_detected(2);
        for (algorithm, particles) in [(Algorithm::Ekf, 1), (Algorithm::FastSlam1, 100), (Algorithm::FastSlam2, 100)] {
            let mapped = filter(&ds, algorithm, particles).landmarks.len();
            let error = (mapped as f64 - seen as f64).abs() / seen as f64;
            assert!(
                error <= bound,
                "{}: {} x {particles} mapped {mapped} landmarks for {seen}",
                w.name,
                algorithm.name()
            );
        }
    }
}

/// Before the association fixes (mutual exclusion in a sweep, "new landmark" on the Mahalanobis
/// distance) FastSLAM 2.0 with 100 particles was 4.8x EKF here and FastSLAM 1.0 6x.
#[test]
fn fastslam_is_within_its_factor_of_ekf_on_the_default_world() {
    let ds = simulate(&world(0.0, 1).sim).unwrap();
    let ekf = filter(&ds, Algorithm::Ekf, 1);
    let ekf_rms = ekf.rms_truth_m.unwrap();
    assert!(ekf.mean_nees.unwrap() < 4.0, "EKF NEES {:?}", ekf.mean_nees);
    for (algorithm, factor) in [(Algorithm::FastSlam2, 1.3), (Algorithm::FastSlam1, 2.0)] {
        let rms = filter(&ds, algorithm, 100).rms_truth_m.unwrap();
        assert!(rms <= factor * ekf_rms, "{} x 100: RMS {rms} m, EKF {ekf_rms} m", algorithm.name());
    }
}

//! Multi-robot mapping (#19, the seed's "multi-robot mapping simulation"): robots with known
//! relative starts drive the default simulated field from evenly spaced points of its circuit
//! and build one map, on EKF-SLAM and the thin junction tree filter, through the library's
//! runner as `bel slam --dataset robots:R:SEED` runs them.

use bel::Engine;
use bel::slam::data::{Dataset, Event};
use bel::slam::run::{Algorithm, RunConfig, RunResult, run};
use bel::slam::sim::{SimConfig, simulate};
use bel::slam::source;

fn filter(ds: &Dataset, algorithm: Algorithm) -> bel::Result<RunResult> {
    run(&Engine::cpu(), ds, &RunConfig::new(algorithm, 10, 1), |_, _| {})
}

fn field(robots: usize) -> Dataset {
    simulate(&SimConfig { seed: 1, robots, ..SimConfig::default() }).unwrap()
}

/// Every robot re-observes what the others mapped, so the shared map (and every pose against
/// it) is better than one robot's: on seed 1 the EKF's RMS against the truth is 0.79 m with one
/// robot, 0.29 m with two and 0.07 m with four; the thin filter (width 8) 1.18, 0.35 and 0.10 m.
/// The map holds the landmarks the robots saw twice or more, and the EKF stays consistent.
#[test]
fn robots_with_known_starts_map_the_field_together_better_than_one() {
    let alone = filter(&field(1), Algorithm::Ekf).unwrap().rms_truth_m.unwrap();
    let mut previous = alone;
    for robots in [2, 4] {
        let ds = field(robots);
        let seen = ds.truth.as_ref().unwrap().landmarks_detected(2);
        let ekf = filter(&ds, Algorithm::Ekf).unwrap();
        let thin = filter(&ds, Algorithm::Tjtf { width: 8 }).unwrap();
        let (e, t) = (ekf.rms_truth_m.unwrap(), thin.rms_truth_m.unwrap());
        assert!(e < 0.6 * previous, "{robots} robots: EKF RMS {e} m, with fewer robots {previous} m");
        assert!(t < 1.6 * e, "{robots} robots: thin filter RMS {t} m against the EKF's {e} m");
        assert!(ekf.mean_nees.unwrap() < 5.0, "{robots} robots: EKF NEES {:?}", ekf.mean_nees);
        for r in [&ekf, &thin] {
            let error = (r.landmarks.len() as f64 - seen as f64).abs() / seen as f64;
            assert!(
                error <= 0.1,
                "{robots} robots, {}: {} landmarks for {seen}",
                r.algorithm.name(),
                r.landmarks.len()
            );
            assert_eq!(r.scans, robots * 1500);
        }
        previous = e;
    }
}

/// Before a provisional landmark was dropped only when it left its own robot's view, every
/// other robot's scan dropped it (it is out of their view): two robots kept 4 landmarks of 117
/// and drifted 112 m. And RMS against the truth compares each robot's path with its own truth.
#[test]
fn a_landmark_is_dropped_for_leaving_the_view_of_the_robot_that_mapped_it_only() {
    let ds = field(2).first_scans(600);
    let r = filter(&ds, Algorithm::Ekf).unwrap();
    assert!(r.landmarks.len() > 40, "{} landmarks", r.landmarks.len());
    assert!(r.rms_truth_m.unwrap() < 0.5, "RMS {:?}", r.rms_truth_m);
}

#[test]
fn multi_robot_data_is_refused_where_it_cannot_be_run_and_named_in_its_errors() {
    let ds = field(2).first_scans(20);
    for algorithm in [Algorithm::FastSlam1, Algorithm::FastSlam2] {
        let e = filter(&ds, algorithm).unwrap_err().to_string();
        assert!(e.contains("one robot") && e.contains("ekf or tjtf"), "{e}");
    }
    // A record naming a robot the data set does not have, and a start that is not a pose.
    let mut bad = ds.clone();
    bad.events.insert(1, Event::Robot { t: 0.0, robot: 2 });
    let e = filter(&bad, Algorithm::Ekf).unwrap_err().to_string();
    assert!(e.contains("robot 2 is not one of the data set's 2 robots"), "{e}");
    let mut bad = ds.clone();
    bad.robots[0][2] = f64::NAN;
    let e = filter(&bad, Algorithm::Ekf).unwrap_err().to_string();
    assert!(e.contains("robot 1's start pose"), "{e}");
    let dir = std::path::Path::new("unused");
    for spec in ["robots:0:1", "robots:17:1", "robots:2", "robots:two:1", "robots:2:x"] {
        let e = source::open(spec, None, dir).unwrap_err().to_string();
        assert!(e.contains("robots:<number of robots, 1 to 16>:<seed>"), "{spec}: {e}");
    }
    assert_eq!(source::open("robots:3:5", None, dir).unwrap().robot_count(), 3);
}

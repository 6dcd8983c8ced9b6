//! Seeded simulated worlds of graded difficulty, for `bel bench slam --worlds N` and the
//! FastSLAM accuracy tests: the same circuit-driving vehicle as [`super::sim`], with the four
//! things that make SLAM hard turned up together from world 0 (easy) to world N-1 (hard):
//!
//! - **tree density** falls from the default field's 3.75 per 1,000 m² to 1.5 per 1,000 m²
//!   (between the default field and the sparse park of issue #15, 110 trees over 340 m x 340 m),
//!   so fewer landmarks are in view;
//! - **loop size**: the field's side grows from 200 m to 400 m, so the loop is closed after
//!   twice the distance (and the run, 1.7 laps, is twice as long);
//! - **odometry drift**: the control noise grows from (0.1 m/s, 0.02 rad/s) to (0.15, 0.03)
//!   per 25 ms step;
//! - **clutter** grows from 0.5 to 1.5 false detections per scan.
//!
//! The hard end is where EKF-SLAM itself starts to fail (first tried: 1 tree per 1,000 m²,
//! noise (0.25, 0.05) and 2 false detections per scan, where EKF's RMS was 10-50 m).
//!
//! The simulator's noise is the filter's model in every world (the data set's `Setup` carries
//! it), so a consistent filter is possible and its NEES is meaningful.

use super::sim::SimConfig;

/// One world: its name, where it sits on the difficulty scale (0 easy, 1 hard) and its
/// simulator settings.
#[derive(Clone, Debug, PartialEq)]
pub struct World {
    pub name: String,
    pub difficulty: f64,
    pub sim: SimConfig,
}

/// Geometric interpolation from `a` (difficulty 0) to `b` (difficulty 1).
fn between(a: f64, b: f64, d: f64) -> f64 {
    a * (b / a).powf(d)
}

/// The world at difficulty `d` in [0, 1], with the simulator seeded by `seed`.
pub fn world(d: f64, seed: u64) -> World {
    let d = d.clamp(0.0, 1.0);
    let base = SimConfig::default();
    let area = between(base.area, 2.0 * base.area, d);
    let density = between(base.landmarks as f64 / (base.area * base.area), 1.5e-3, d);
    let sim = SimConfig {
        seed,
        landmarks: (density * area * area).round() as usize,
        area,
        scans: (base.scans as f64 * area / base.area).round() as usize,
        control_noise: [between(0.1, 0.15, d), between(0.02, 0.03, d)],
        clutter_rate: between(0.5, 1.5, d),
        ..base
    };
    World { name: format!("world-{:.2}", d), difficulty: d, sim }
}

/// `count` worlds evenly spaced in difficulty from 0 to 1 (one world: the easiest), the
/// simulator of world k seeded with `seed + k`.
pub fn graded(count: usize, seed: u64) -> Vec<World> {
    (0..count)
        .map(|k| {
            let d = if count > 1 { k as f64 / (count - 1) as f64 } else { 0.0 };
            world(d, seed + k as u64)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::slam::sim::simulate;

    #[test]
    fn the_ends_of_the_scale_are_the_default_field_and_the_sparse_park() {
        let easy = world(0.0, 1).sim;
        assert_eq!((easy.landmarks, easy.area, easy.scans), (150, 200.0, 1500));
        assert_eq!(easy.control_noise, SimConfig::default().control_noise);
        let hard = world(1.0, 1).sim;
        assert_eq!((hard.landmarks, hard.area, hard.scans), (240, 400.0, 3000));
        assert!((hard.control_noise[1] - 0.03).abs() < 1e-12 && (hard.clutter_rate - 1.5).abs() < 1e-12);
        let ws = graded(4, 7);
        assert_eq!(ws.iter().map(|w| w.sim.seed).collect::<Vec<_>>(), [7, 8, 9, 10]);
        assert!(ws.windows(2).all(|p| p[0].difficulty < p[1].difficulty && p[0].sim.area < p[1].sim.area));
        assert_eq!(graded(1, 3)[0].difficulty, 0.0);
    }

    #[test]
    fn every_world_simulates_and_its_landmarks_are_seen() {
        for w in graded(3, 1) {
            let ds = simulate(&SimConfig { scans: 300, ..w.sim.clone() }).unwrap();
            let truth = ds.truth.as_ref().unwrap();
            assert!(truth.landmarks_detected(3) > 10, "{}: {}", w.name, truth.landmarks_detected(3));
            assert!(truth.landmarks_detected(3) <= truth.landmarks.len());
        }
    }
}

//! What every SLAM filter offers the runner, and the settings they share.

use super::data::Observation;
pub use super::data::Setup;
use crate::runtime::{Result, invalid};

/// Landmark existence counting, which removes spurious landmarks (clutter, detector
/// artefacts): a landmark gains `hit` when an observation is associated with it and loses `miss`
/// when it lies in view (closer than `visible_range`, inside the field of view) and nothing was
/// associated with it; it is removed when the count drops below zero. Counts are capped at `cap`
/// so a long-established landmark that becomes occluded is not kept forever.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Existence {
    pub hit: i32,
    pub miss: i32,
    pub cap: i32,
    /// Count of a new landmark.
    pub initial: i32,
    /// Count at which a landmark is confirmed; below it the landmark is provisional.
    pub confirm: i32,
    pub visible_range: f64,
}

impl Default for Existence {
    fn default() -> Self {
        Existence { hit: 1, miss: 1, cap: 20, initial: 1, confirm: 2, visible_range: 30.0 }
    }
}

impl Existence {
    /// The count after a hit.
    pub fn hit(&self, count: i32) -> i32 {
        (count + self.hit).min(self.cap)
    }

    /// The count of a landmark the scan did not see, at `range`, `bearing` from the pose; below
    /// zero, the filter removes it. One miss when it was in view. Out of view a confirmed
    /// landmark keeps its count, but a provisional one is removed: clutter seen once near the
    /// edge of the view leaves it at the next scan and would otherwise never be missed and stay
    /// in the map for good (on the simulated worlds that was a quarter of the map).
    pub fn unseen(&self, setup: &Setup, range: f64, bearing: f64, count: i32) -> i32 {
        if self.in_view(setup, range, bearing) {
            count - self.miss
        } else if count < self.confirm {
            -1
        } else {
            count
        }
    }

    /// Whether `range`, `bearing` (relative to the heading) is where a landmark should be seen.
    pub fn in_view(&self, setup: &Setup, range: f64, bearing: f64) -> bool {
        range < self.visible_range.min(setup.max_range) && bearing.abs() < 0.5 * setup.field_of_view
    }
}

/// A landmark as filters report it: mean and covariance (xx, xy, yy).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LandmarkEstimate {
    pub xy: [f64; 2],
    pub cov: [f64; 3],
}

/// A SLAM filter driven by the event stream.
pub trait SlamFilter {
    fn odometry(&mut self, u: [f64; 2], dt: f64) -> Result<()>;
    fn scan(&mut self, t: f64, obs: &[Observation]) -> Result<()>;
    /// Adds a robot that starts at `start`, known exactly in the map frame (multi-robot mapping
    /// with known relative starts), and returns its index. Filters that map with one robot
    /// refuse.
    fn add_robot(&mut self, _start: [f64; 3]) -> Result<usize> {
        Err(invalid("this filter maps with one robot; multi-robot data runs on --algo ekf or tjtf"))
    }
    /// Makes `robot` the one whose odometry and scans follow (and whose pose [`SlamFilter::pose`]
    /// and the trajectory report).
    fn select_robot(&mut self, robot: usize) -> Result<()> {
        if robot == 0 { Ok(()) } else { Err(invalid(format!("robot {robot}: this filter maps with one robot"))) }
    }
    /// Current pose estimate and its covariance (row-major 3x3).
    fn pose(&self) -> ([f64; 3], [[f64; 3]; 3]);
    /// The estimated trajectory at each scan so far: (time, pose), the pose of the robot that
    /// made the scan. For particle filters this is the history of the best particle, which
    /// resampling has kept consistent with its map.
    fn trajectory(&self) -> Vec<(f64, [f64; 3])>;
    fn landmarks(&self) -> Vec<LandmarkEstimate>;
    /// Figures particular to the filter, for metrics.json (the thin junction tree filter's
    /// width, clusters and thinning cost; FastSLAM's likelihood power and resamplings); none by
    /// default.
    fn diagnostics(&self) -> Vec<(&'static str, f64)> {
        Vec::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bel_kernels::slam_model::Motion;

    #[test]
    fn an_unseen_landmark_loses_a_count_in_view_and_a_provisional_one_out_of_view_is_dropped() {
        let setup = Setup {
            motion: Motion::Velocity,
            control_noise: [0.1, 0.01],
            measurement_noise: [0.3, 0.01],
            max_range: 30.0,
            field_of_view: std::f64::consts::PI,
            start_pose: [0.0; 3],
            likelihood_power: 1.0,
        };
        let ex = Existence::default();
        assert_eq!(ex.unseen(&setup, 10.0, 0.2, 5), 4, "in view: one miss");
        assert_eq!(ex.unseen(&setup, 10.0, 2.0, 5), 5, "confirmed, out of view: kept as it is");
        assert!(ex.unseen(&setup, 10.0, 2.0, ex.confirm - 1) < 0, "provisional, out of view: dropped");
        assert!(ex.unseen(&setup, 40.0, 0.0, ex.initial) < 0, "provisional, out of range: dropped");
    }
}

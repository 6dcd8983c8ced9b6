//! What every SLAM filter offers the runner, and the settings they share.

use bel_kernels::slam_model::Motion;

use super::data::{Dataset, Observation};
use crate::runtime::Result;

/// The models and noise a filter assumes, taken from the data set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setup {
    pub motion: Motion<f64>,
    /// Std of the two controls per odometry step.
    pub control_noise: [f64; 2],
    /// Std of range (m) and bearing (rad).
    pub measurement_noise: [f64; 2],
    pub max_range: f64,
    pub field_of_view: f64,
    pub start_pose: [f64; 3],
}

impl Setup {
    pub fn of(ds: &Dataset) -> Setup {
        Setup {
            motion: ds.motion,
            control_noise: ds.control_noise,
            measurement_noise: ds.measurement_noise,
            max_range: ds.max_range,
            field_of_view: ds.field_of_view,
            start_pose: ds.start_pose,
        }
    }
}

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
    pub visible_range: f64,
}

impl Default for Existence {
    fn default() -> Self {
        Existence { hit: 1, miss: 1, cap: 20, initial: 1, visible_range: 30.0 }
    }
}

impl Existence {
    /// The count after a hit.
    pub fn hit(&self, count: i32) -> i32 {
        (count + self.hit).min(self.cap)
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
    /// Current pose estimate and its covariance (row-major 3x3).
    fn pose(&self) -> ([f64; 3], [[f64; 3]; 3]);
    /// The estimated trajectory at each scan so far: (time, pose). For particle filters this is
    /// the history of the best particle, which resampling has kept consistent with its map.
    fn trajectory(&self) -> Vec<(f64, [f64; 3])>;
    fn landmarks(&self) -> Vec<LandmarkEstimate>;
}

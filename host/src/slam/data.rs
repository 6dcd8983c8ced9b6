//! The time-ordered stream every SLAM filter consumes, whatever its source.

use bel_kernels::slam_model::Motion;
use glam::DVec2;

/// A range-bearing detection; the bearing is relative to the heading, left positive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    pub range: f64,
    pub bearing: f64,
}

/// One record of the stream.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// Apply control `u` (meaning set by the data set's [`Motion`]) for `dt` seconds from `t`.
    Odometry { t: f64, u: [f64; 2], dt: f64 },
    /// The detections of one sensor sweep at time `t` (possibly none).
    Scan { t: f64, obs: Vec<Observation> },
    /// A GPS fix (metres, local frame).
    Gps { t: f64, xy: DVec2 },
}

impl Event {
    pub fn time(&self) -> f64 {
        match self {
            Event::Odometry { t, .. } | Event::Scan { t, .. } | Event::Gps { t, .. } => *t,
        }
    }
}

/// What a simulator knows and a filter is scored against.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Truth {
    /// The true pose at each scan, in scan order: (time, [x, y, theta]).
    pub poses: Vec<(f64, [f64; 3])>,
    pub landmarks: Vec<DVec2>,
}

/// The models and noise a filter assumes, as the data set prescribes them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setup {
    pub motion: Motion<f64>,
    /// Standard deviations of the two controls (per odometry step) and of range (m) and
    /// bearing (rad).
    pub control_noise: [f64; 2],
    pub measurement_noise: [f64; 2],
    /// Largest range the sensor reports (m) and its field of view (rad, centred ahead).
    pub max_range: f64,
    pub field_of_view: f64,
    pub start_pose: [f64; 3],
}

/// A data set ready for a filter.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub name: String,
    pub setup: Setup,
    /// Sorted by time.
    pub events: Vec<Event>,
    pub truth: Option<Truth>,
}

impl Dataset {
    pub fn scans(&self) -> usize {
        self.events.iter().filter(|e| matches!(e, Event::Scan { .. })).count()
    }

    /// The stream cut after its first `n` scans (what tests and quick runs use).
    pub fn first_scans(mut self, n: usize) -> Dataset {
        let mut seen = 0;
        let cut = self
            .events
            .iter()
            .position(|e| {
                if matches!(e, Event::Scan { .. }) {
                    seen += 1;
                }
                seen > n
            })
            .unwrap_or(self.events.len());
        self.events.truncate(cut);
        if let Some(t) = &mut self.truth {
            t.poses.truncate(n);
        }
        self
    }
}

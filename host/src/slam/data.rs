//! The time-ordered stream every SLAM filter consumes, whatever its source.

use bel_kernels::slam_model::Motion;
use glam::DVec2;

use crate::runtime::{Result, invalid};

/// The largest size of a control reading [`Dataset::validate`] accepts (m/s, rad/s or a
/// steering angle in rad): far beyond any vehicle, far below where squares overflow.
pub const MAX_CONTROL: f64 = 1e6;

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
    /// The odometry and scans that follow are robot `robot`'s (0 is the first robot, the one
    /// whose start is [`Setup::start_pose`]), until the next such record. Only data sets of
    /// several robots ([`Dataset::robots`]) have them.
    Robot { t: f64, robot: usize },
}

impl Event {
    pub fn time(&self) -> f64 {
        match self {
            Event::Odometry { t, .. } | Event::Scan { t, .. } | Event::Gps { t, .. } | Event::Robot { t, .. } => *t,
        }
    }
}

/// What a simulator knows and a filter is scored against.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Truth {
    /// The true pose at each scan, in scan order: (time, [x, y, theta]); with several robots,
    /// the pose of the robot that made the scan.
    pub poses: Vec<(f64, [f64; 3])>,
    pub landmarks: Vec<DVec2>,
    /// Per scan, where each detection came from: the landmark's index, `None` for clutter.
    pub sources: Vec<Vec<Option<u32>>>,
}

impl Truth {
    /// The landmarks detected in at least `scans` scans: what a filter can be expected to map
    /// (a landmark seen once cannot be told from clutter, and existence counting drops it).
    pub fn landmarks_detected(&self, scans: usize) -> usize {
        let mut hits = vec![0usize; self.landmarks.len()];
        for j in self.sources.iter().flatten().flatten() {
            hits[*j as usize] += 1;
        }
        hits.iter().filter(|&&h| h >= scans).count()
    }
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
    /// The power, in (0, 1], to which FastSLAM raises each scan's measurement likelihood in
    /// its particle weights (a tempered likelihood). 1 where the readings' errors are
    /// independent from scan to scan, as the model says: the simulators. Real detections are
    /// not: a tree's detected centre keeps its error over the many scans that see it from
    /// nearly the same place, so the model counts one piece of evidence many times, the
    /// weights turn overconfident and resampling keeps the wrong particles. A power p counts
    /// 1/p scans as one independent look.
    pub likelihood_power: f64,
}

/// A data set ready for a filter.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub name: String,
    pub setup: Setup,
    /// Sorted by time.
    pub events: Vec<Event>,
    pub truth: Option<Truth>,
    /// The start poses of the robots after the first, in the map frame and known exactly (the
    /// known relative starts of multi-robot mapping): robot `r >= 1` starts at `robots[r - 1]`.
    /// Empty for one robot.
    pub robots: Vec<[f64; 3]>,
}

impl Dataset {
    /// Checks that every model parameter and every reading is a finite number (a NaN laser
    /// offset or an odometry speed of 1e300 m/s turns every later pose into NaN), that noise
    /// levels, ranges and time steps are not negative, and that time does not run backwards.
    /// The error names the parameter, or the record by its position and time.
    pub fn validate(&self) -> Result<()> {
        let s = &self.setup;
        let name = &self.name;
        let mut params: Vec<(&str, f64)> = vec![
            ("the first control's noise", s.control_noise[0]),
            ("the second control's noise", s.control_noise[1]),
            ("the range noise", s.measurement_noise[0]),
            ("the bearing noise", s.measurement_noise[1]),
            ("the maximum range", s.max_range),
            ("the field of view", s.field_of_view),
        ];
        if let Motion::Ackermann(a) = s.motion {
            params.extend([
                ("the wheelbase L", a.l),
                ("the encoder offset H", a.h),
                ("the laser offset a", a.a),
                ("the laser offset b", a.b),
            ]);
        }
        for (what, v) in params {
            if !v.is_finite() || (v < 0.0 && !what.starts_with("the laser offset")) {
                return Err(invalid(format!("{name}: {what} is {v}; it must be a finite number, not negative")));
            }
        }
        if !(s.likelihood_power > 0.0 && s.likelihood_power <= 1.0) {
            return Err(invalid(format!(
                "{name}: the likelihood power is {}; it must lie in (0, 1]",
                s.likelihood_power
            )));
        }
        if s.start_pose.iter().any(|v| !v.is_finite()) {
            return Err(invalid(format!("{name}: the start pose {:?} is not finite", s.start_pose)));
        }
        if let Some((r, p)) = self.robots.iter().enumerate().find(|(_, p)| p.iter().any(|v| !v.is_finite())) {
            return Err(invalid(format!("{name}: robot {}'s start pose {p:?} is not finite", r + 1)));
        }
        let mut last = f64::NEG_INFINITY;
        for (i, e) in self.events.iter().enumerate() {
            let t = e.time();
            let bad = |what: String| invalid(format!("{name}: record {} (t = {t}): {what}", i + 1));
            if !t.is_finite() {
                return Err(bad("the time is not finite".into()));
            }
            if t < last {
                return Err(bad(format!("time runs backwards (the record before is at {last})")));
            }
            last = t;
            match e {
                Event::Odometry { u, dt, .. } => {
                    // Faster than any vehicle and any turn rate: such a reading is corrupt, and
                    // squared in the covariances it overflows to infinity.
                    if u.iter().any(|v| !v.is_finite() || v.abs() > MAX_CONTROL) || !dt.is_finite() || *dt < 0.0 {
                        return Err(bad(format!(
                            "odometry {u:?} over dt = {dt} is not a reading: controls must be finite and at most                              {MAX_CONTROL:e} in size, dt finite and not negative"
                        )));
                    }
                }
                Event::Scan { obs, .. } => {
                    if let Some(o) =
                        obs.iter().find(|o| !(o.range.is_finite() && o.range >= 0.0 && o.bearing.is_finite()))
                    {
                        return Err(bad(format!(
                            "a detection at range {} and bearing {} is not a reading (a finite range >= 0 and a finite bearing)",
                            o.range, o.bearing
                        )));
                    }
                }
                Event::Gps { xy, .. } => {
                    if !xy.is_finite() {
                        return Err(bad(format!("the GPS fix ({}, {}) is not finite", xy.x, xy.y)));
                    }
                }
                Event::Robot { robot, .. } => {
                    if *robot > self.robots.len() {
                        return Err(bad(format!(
                            "robot {robot} is not one of the data set's {} robots (0 to {})",
                            self.robots.len() + 1,
                            self.robots.len()
                        )));
                    }
                }
            }
        }
        Ok(())
    }

    /// The number of robots: one, plus one per entry of [`Dataset::robots`].
    pub fn robot_count(&self) -> usize {
        1 + self.robots.len()
    }

    /// The robot that makes each scan, in scan order (all 0 with one robot).
    pub fn scan_robots(&self) -> Vec<usize> {
        let mut robot = 0;
        self.events
            .iter()
            .filter_map(|e| match e {
                Event::Robot { robot: r, .. } => {
                    robot = *r;
                    None
                }
                Event::Scan { .. } => Some(robot),
                Event::Odometry { .. } | Event::Gps { .. } => None,
            })
            .collect()
    }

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
            t.sources.truncate(n);
        }
        self
    }
}

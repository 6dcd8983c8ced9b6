//! Object maps of walls and doors learned by EM from 2-D laser scans (the seed's section 2.2:
//! Anguelov, Biswas, Koller, Limketkai and Thrun, "Learning hierarchical object maps of
//! non-stationary environments with mobile robots", UAI 2002).
//!
//! The map is a set of line segments, each a wall or a door; a door is hinged at one end and
//! open by some angle in some visits, closed in others. [`build`] runs the pipeline of
//! [`em`]: split-and-merge segments from every scan, pooled over scans and visits; EM over the
//! points' assignments to segments or clutter (the `segment_assign` kernel) with weighted
//! total-least-squares refits; every segment cut where what the visits saw along it changes
//! (present in some visits, absent in others) or, with the appearance feature, where its
//! colour changes; doors assembled from the pieces that come and go around a shared hinge;
//! then EM over the class of every static piece (wall or door) from its width and colour,
//! with the doors that moved as labelled examples, so doors that never moved are found from
//! what the moving ones look like.

pub mod carmen;
pub mod em;
pub mod score;
pub mod sim;

use glam::DVec2;

use crate::runtime::{Result, invalid};

/// One laser scan with its pose (`x, y, theta` in the world frame) and, where the data have
/// it, a colour per beam (NaN where no return).
#[derive(Clone, Debug, PartialEq)]
pub struct Scan {
    pub visit: usize,
    pub pose: [f64; 3],
    pub ranges: Vec<f64>,
    pub colours: Option<Vec<f64>>,
}

/// Scans of one or more visits, with the beam geometry shared by all: beam `b` points at
/// `theta - pi/2 + b * step`; a reading at `max_range` (within 1 cm) is no return.
#[derive(Clone, Debug, PartialEq)]
pub struct Observations {
    pub scans: Vec<Scan>,
    pub beams: usize,
    pub step: f64,
    pub max_range: f64,
}

/// A return in the world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    pub p: DVec2,
    /// Where the beam started.
    pub origin: DVec2,
    pub colour: f64,
    pub visit: usize,
    pub scan: usize,
    pub beam: usize,
}

impl Observations {
    /// Checks every scan has `beams` readings (and colours, where given) and that the
    /// geometry is sane.
    pub fn new(scans: Vec<Scan>, beams: usize, step: f64, max_range: f64) -> Result<Observations> {
        if !(step > 0.0 && step.is_finite() && max_range > 0.0 && max_range.is_finite()) {
            return Err(invalid(format!("beam step {step} and maximum range {max_range} must be positive")));
        }
        for (i, s) in scans.iter().enumerate() {
            if s.ranges.len() != beams || s.colours.as_ref().is_some_and(|c| c.len() != beams) {
                return Err(invalid(format!("scan {i} does not have {beams} readings")));
            }
            if !s.pose.iter().all(|x| x.is_finite()) {
                return Err(invalid(format!("scan {i}'s pose is not finite")));
            }
        }
        Ok(Observations { scans, beams, step, max_range })
    }

    /// Several logs as successive visits.
    pub fn concat(parts: Vec<Observations>) -> Result<Observations> {
        let first = parts.first().ok_or_else(|| invalid("no observations"))?;
        let (beams, step) = (first.beams, first.step);
        let max_range = parts.iter().map(|o| o.max_range).fold(0.0, f64::max);
        if parts.iter().any(|o| o.beams != beams || (o.step - step).abs() > 1e-12) {
            return Err(invalid("the logs have different beam geometries"));
        }
        Observations::new(parts.into_iter().flat_map(|o| o.scans).collect(), beams, step, max_range)
    }

    pub fn visits(&self) -> usize {
        self.scans.iter().map(|s| s.visit + 1).max().unwrap_or(0)
    }

    pub fn has_colour(&self) -> bool {
        !self.scans.is_empty() && self.scans.iter().all(|s| s.colours.is_some())
    }

    /// The direction of beam `b` of a scan.
    pub fn beam_angle(&self, scan: &Scan, b: usize) -> f64 {
        scan.pose[2] - std::f64::consts::FRAC_PI_2 + b as f64 * self.step
    }

    /// Every return, in scan and beam order.
    pub fn points(&self) -> Vec<Point> {
        let mut out = Vec::new();
        for (k, s) in self.scans.iter().enumerate() {
            let origin = DVec2::new(s.pose[0], s.pose[1]);
            for (b, &r) in s.ranges.iter().enumerate() {
                if r <= 0.0 || r >= self.max_range - 0.01 {
                    continue;
                }
                let a = self.beam_angle(s, b);
                let colour = s.colours.as_ref().map_or(f64::NAN, |c| c[b]);
                out.push(Point {
                    p: origin + DVec2::new(a.cos(), a.sin()) * r,
                    origin,
                    colour,
                    visit: s.visit,
                    scan: k,
                    beam: b,
                });
            }
        }
        out
    }
}

/// Where the ray `o + t d` meets the segment `a b`: `(t, u)` with the meeting point
/// `a + u (b - a)`, `None` for a ray parallel to the segment. The simulator's ray caster and
/// the map's free-space pass share it.
pub fn ray_segment(o: DVec2, d: DVec2, a: DVec2, b: DVec2) -> Option<(f64, f64)> {
    let e = b - a;
    let denom = d.perp_dot(e);
    if denom.abs() < 1e-12 {
        return None;
    }
    let w = a - o;
    Some((w.perp_dot(e) / denom, w.perp_dot(d) / denom))
}

/// What a map segment is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Class {
    Wall,
    Door,
}

/// A segment of the map with its class and the probability of that class.
#[derive(Clone, Debug, PartialEq)]
pub struct MapSegment {
    pub a: DVec2,
    pub b: DVec2,
    pub class: Class,
    pub probability: f64,
    /// Mean colour of its points (NaN without colour).
    pub colour: f64,
}

/// A door of the map: hinge, width, the closed direction, its angle in every visit (signed,
/// counter-clockwise from the closed direction; `None` where the visit did not see it) and
/// whether it was seen to move.
#[derive(Clone, Debug, PartialEq)]
pub struct Door {
    pub hinge: DVec2,
    pub width: f64,
    pub closed_dir: DVec2,
    pub angles: Vec<Option<f64>>,
    pub moved: bool,
    pub probability: f64,
    /// The side of the wall it swings to: +1 counter-clockwise from `closed_dir`, -1 clockwise;
    /// seen for a door seen open, predicted from the class for a door found by its looks.
    pub swing: Option<f64>,
}

/// The learned map.
#[derive(Clone, Debug)]
pub struct ObjectMap {
    pub segments: Vec<MapSegment>,
    pub doors: Vec<Door>,
    /// RMS distance of the points assigned to a segment from it.
    pub rms: f64,
    /// Points assigned to a segment / all points.
    pub explained: f64,
    pub em_iterations: usize,
    /// Learned class parameters (door width mean and spread, colour means and spreads).
    pub classes: serde_json::Value,
}

/// What [`build`] is asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct MapParams {
    /// Use the colour of the points (when the data have it).
    pub appearance: bool,
    /// Range noise of the beam model (m), the floor of the estimated spread.
    pub sigma: f64,
    pub em_iterations: usize,
}

impl Default for MapParams {
    fn default() -> Self {
        MapParams { appearance: true, sigma: 0.02, em_iterations: 8 }
    }
}

pub use em::build;

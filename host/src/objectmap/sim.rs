//! A seeded office with ground truth for object maps: a corridor with rooms on both sides,
//! one door per room at a hinge in the corridor wall (widths from one class distribution),
//! several visits in which each door is closed or open by some angle (some doors never move:
//! closed in every visit), a robot driving the corridor in each visit with a 180-degree laser,
//! a few clutter objects that differ per visit, and a colour per segment (walls and doors from
//! different class distributions, as the seed's camera saw them) observed with noise per point.
//!
//! Randomness is one Philox sequence keyed by the seed.

use bel_kernels::philox::Sequence;
use glam::DVec2;

use super::{Observations, Scan};
use crate::runtime::{Result, invalid};

/// What [`simulate`] draws.
#[derive(Clone, Debug, PartialEq)]
pub struct OfficeParams {
    /// Rooms on each side of the corridor.
    pub rooms_per_side: usize,
    pub visits: usize,
    /// Share of doors that never move (closed in every visit).
    pub never_moved: f64,
    /// Beams per scan over 180 degrees (181: one-degree steps, both ends included).
    pub beams: usize,
    pub max_range: f64,
    /// Range noise standard deviation (m).
    pub range_noise: f64,
    /// Colour noise standard deviation per point.
    pub colour_noise: f64,
    /// Distance between scans along the robot's path (m).
    pub scan_spacing: f64,
}

impl Default for OfficeParams {
    fn default() -> Self {
        OfficeParams {
            rooms_per_side: 4,
            visits: 4,
            never_moved: 0.35,
            beams: 181,
            max_range: 8.0,
            range_noise: 0.01,
            colour_noise: 0.05,
            scan_spacing: 0.25,
        }
    }
}

/// A true wall segment.
#[derive(Clone, Debug, PartialEq)]
pub struct TrueWall {
    pub a: DVec2,
    pub b: DVec2,
}

/// A true door: hinged at `hinge`, closed along `closed_dir` (a unit vector along its wall),
/// open by `angles[v]` radians (towards its room) in visit `v`.
#[derive(Clone, Debug, PartialEq)]
pub struct TrueDoor {
    pub hinge: DVec2,
    pub width: f64,
    pub closed_dir: DVec2,
    /// +1 or -1: the side of the wall the door swings to.
    pub swing: f64,
    pub angles: Vec<f64>,
    pub moved: bool,
}

impl TrueDoor {
    /// The door's far end in visit `v`.
    pub fn tip(&self, v: usize) -> DVec2 {
        let (s, c) = (self.swing * self.angles[v]).sin_cos();
        let d =
            DVec2::new(c * self.closed_dir.x - s * self.closed_dir.y, s * self.closed_dir.x + c * self.closed_dir.y);
        self.hinge + d * self.width
    }
}

/// The simulated office: observations and the truth.
#[derive(Clone, Debug)]
pub struct Office {
    pub observations: Observations,
    pub walls: Vec<TrueWall>,
    pub doors: Vec<TrueDoor>,
}

/// Class colour distributions (mean, spread of the per-segment colour).
const WALL_COLOUR: (f64, f64) = (0.35, 0.04);
const DOOR_COLOUR: (f64, f64) = (0.62, 0.04);
/// Door widths (mean, standard deviation) in metres.
const DOOR_WIDTH: (f64, f64) = (0.9, 0.04);
const CORRIDOR_HALF: f64 = 1.0;
const ROOM_DEPTH: f64 = 4.0;

struct Seg {
    a: DVec2,
    b: DVec2,
    colour: f64,
}

pub fn simulate(seed: u64, p: &OfficeParams) -> Result<Office> {
    if p.rooms_per_side == 0 || p.visits == 0 || p.beams < 2 {
        return Err(invalid("an office needs at least one room per side, one visit and two beams per scan"));
    }
    let sane = p.max_range > 0.0
        && p.range_noise >= 0.0
        && p.colour_noise >= 0.0
        && p.scan_spacing > 0.0
        && (0.0..=1.0).contains(&p.never_moved);
    if !sane {
        return Err(invalid(
            "office parameters out of range (positive range and spacing, noises >= 0, share in [0, 1])",
        ));
    }
    let mut r = Sequence::new(seed);
    let widths: Vec<f64> = (0..p.rooms_per_side).map(|_| r.range(3.5, 5.0)).collect();
    let length: f64 = widths.iter().sum();
    let mut walls = Vec::new();
    let mut doors = Vec::new();
    let wall = |a: DVec2, b: DVec2, walls: &mut Vec<TrueWall>| walls.push(TrueWall { a, b });
    // Corridor ends.
    wall(DVec2::new(0.0, -CORRIDOR_HALF - ROOM_DEPTH), DVec2::new(0.0, CORRIDOR_HALF + ROOM_DEPTH), &mut walls);
    wall(DVec2::new(length, -CORRIDOR_HALF - ROOM_DEPTH), DVec2::new(length, CORRIDOR_HALF + ROOM_DEPTH), &mut walls);
    for side in [-1.0f64, 1.0] {
        let (y_wall, y_back) = (side * CORRIDOR_HALF, side * (CORRIDOR_HALF + ROOM_DEPTH));
        wall(DVec2::new(0.0, y_back), DVec2::new(length, y_back), &mut walls);
        let mut x0 = 0.0;
        // The corridor wall runs unbroken from doorway to doorway (the room walls meet it
        // from behind), so it is one segment between two doorways.
        let mut wall_from = 0.0;
        for (k, &w) in widths.iter().enumerate() {
            let x1 = x0 + w;
            if k + 1 < widths.len() {
                wall(DVec2::new(x1, y_wall), DVec2::new(x1, y_back), &mut walls);
            }
            let width = DOOR_WIDTH.0 + DOOR_WIDTH.1 * r.normal();
            let start = r.range(x0 + 0.5, x1 - 0.5 - width);
            wall(DVec2::new(wall_from, y_wall), DVec2::new(start, y_wall), &mut walls);
            wall_from = start + width;
            if k + 1 == widths.len() {
                wall(DVec2::new(wall_from, y_wall), DVec2::new(length, y_wall), &mut walls);
            }
            let left = r.uniform() < 0.5;
            let (hinge, closed_dir) = if left {
                (DVec2::new(start, y_wall), DVec2::X)
            } else {
                (DVec2::new(start + width, y_wall), -DVec2::X)
            };
            // Swing into the room: rotate closed_dir towards +side y.
            let swing = if (closed_dir.x > 0.0) == (side > 0.0) { 1.0 } else { -1.0 };
            let moved = r.uniform() >= p.never_moved;
            let angles = (0..p.visits)
                .map(|_| if !moved || r.uniform() < 0.35 { 0.0 } else { r.range(0.5, 1.5) })
                .collect::<Vec<_>>();
            let moved = moved && angles.iter().any(|a| (a - angles[0]).abs() > 0.2);
            doors.push(TrueDoor { hinge, width, closed_dir, swing, angles, moved });
            x0 = x1;
        }
    }
    let wall_colours: Vec<f64> = walls.iter().map(|_| WALL_COLOUR.0 + WALL_COLOUR.1 * r.normal()).collect();
    let door_colours: Vec<f64> = doors.iter().map(|_| DOOR_COLOUR.0 + DOOR_COLOUR.1 * r.normal()).collect();
    let mut scans = Vec::new();
    for v in 0..p.visits {
        let mut segs: Vec<Seg> =
            walls.iter().zip(&wall_colours).map(|(w, &colour)| Seg { a: w.a, b: w.b, colour }).collect();
        for (d, &colour) in doors.iter().zip(&door_colours) {
            segs.push(Seg { a: d.hinge, b: d.tip(v), colour });
        }
        // Clutter: two boxes' fronts (0.3-0.6 m) in the corridor, different every visit.
        for _ in 0..2 {
            let c = DVec2::new(r.range(1.0, length - 1.0), r.range(-0.6, 0.6));
            let t = r.range(0.0, std::f64::consts::PI);
            let h = DVec2::new(t.cos(), t.sin()) * r.range(0.15, 0.3);
            segs.push(Seg { a: c - h, b: c + h, colour: r.range(0.0, 1.0) });
        }
        let forward = v % 2 == 0;
        let steps = ((length - 1.0) / p.scan_spacing).floor() as usize;
        for k in 0..=steps {
            let s = 0.5 + k as f64 * p.scan_spacing;
            let x = if forward { s } else { length - s };
            let y = 0.15 * (s * 0.7 + v as f64).sin();
            let theta = if forward { 0.0 } else { std::f64::consts::PI } + 0.1 * (s * 1.3).cos();
            let mut ranges = Vec::with_capacity(p.beams);
            let mut colours = Vec::with_capacity(p.beams);
            for b in 0..p.beams {
                let angle =
                    theta - std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * b as f64 / (p.beams - 1) as f64;
                let dir = DVec2::new(angle.cos(), angle.sin());
                match cast(DVec2::new(x, y), dir, &segs, p.max_range) {
                    Some((t, i)) => {
                        ranges.push((t + p.range_noise * r.normal()).clamp(0.0, p.max_range - 1e-3));
                        colours.push(segs[i].colour + p.colour_noise * r.normal());
                    }
                    None => {
                        ranges.push(p.max_range);
                        colours.push(f64::NAN);
                    }
                }
            }
            scans.push(Scan { visit: v, pose: [x, y, theta], ranges, colours: Some(colours) });
        }
    }
    let observations = Observations::new(scans, p.beams, std::f64::consts::PI / (p.beams - 1) as f64, p.max_range)?;
    Ok(Office { observations, walls, doors })
}

/// The nearest segment a ray from `o` along unit `d` meets within `max`: its distance and index.
fn cast(o: DVec2, d: DVec2, segs: &[Seg], max: f64) -> Option<(f64, usize)> {
    let mut best: Option<(f64, usize)> = None;
    for (i, s) in segs.iter().enumerate() {
        let Some((t, u)) = super::ray_segment(o, d, s.a, s.b) else {
            continue;
        };
        if t > 1e-6 && t < max && (0.0..=1.0).contains(&u) && best.is_none_or(|(bt, _)| t < bt) {
            best = Some((t, i));
        }
    }
    best
}

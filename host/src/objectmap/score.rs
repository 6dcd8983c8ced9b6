//! Scoring an object map against the simulator's truth: wall precision and recall (a found
//! wall matches a true one when its direction is within 5 degrees and both its ends lie
//! within 0.1 m of it), and door precision and recall split into doors that moved and doors
//! that never moved, with hinge and width errors. A found door matches a true one when its
//! hinge is within 0.25 m of the true hinge, or its closed segment has the true one's ends in
//! the other order (a door seen only closed does not show which end its hinge is); a second
//! found door matching the same true door counts against precision. Only true objects the robot saw (at least
//! 10 returns within 5 cm) count towards recall.

use glam::DVec2;
use serde::Serialize;

use super::sim::Office;
use super::{Class, ObjectMap};

/// What [`score`] measures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MapScore {
    pub wall_precision: f64,
    pub wall_recall: f64,
    pub door_precision: f64,
    pub door_recall_moved: f64,
    pub door_recall_never_moved: f64,
    pub moved_doors_seen: usize,
    pub never_moved_doors_seen: usize,
    /// Mean hinge error of the matched moved doors whose hinge was put at the right end (m).
    pub hinge_error: f64,
    /// Mean width error of the matched doors (m).
    pub width_error: f64,
    /// Share of the matched doors that never moved whose predicted swing side is right.
    pub swing_accuracy_never_moved: f64,
}

const ANGLE: f64 = 0.0873;
const OFFSET: f64 = 0.1;
const DOOR_RADIUS: f64 = 0.25;

fn dist_to_segment(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    let e = b - a;
    let t = if e.length_squared() > 0.0 { ((p - a).dot(e) / e.length_squared()).clamp(0.0, 1.0) } else { 0.0 };
    (a + e * t - p).length()
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 { f64::NAN } else { a as f64 / b as f64 }
}

pub fn score(map: &ObjectMap, office: &Office) -> MapScore {
    let points = office.observations.points();
    let seen = |a: DVec2, b: DVec2| points.iter().filter(|p| dist_to_segment(p.p, a, b) < 0.05).count() >= 10;
    let walls: Vec<_> = map.segments.iter().filter(|s| s.class == Class::Wall).collect();
    let matches = |s: (DVec2, DVec2), t: (DVec2, DVec2)| {
        let (u, v) = ((s.1 - s.0).normalize_or(DVec2::X), (t.1 - t.0).normalize_or(DVec2::X));
        u.dot(v).abs() >= ANGLE.cos()
            && dist_to_segment(s.0, t.0, t.1) < OFFSET
            && dist_to_segment(s.1, t.0, t.1) < OFFSET
    };
    let true_walls: Vec<(DVec2, DVec2)> = office.walls.iter().map(|w| (w.a, w.b)).collect();
    let wall_hits = walls.iter().filter(|w| true_walls.iter().any(|t| matches((w.a, w.b), *t))).count();
    let seen_walls: Vec<&(DVec2, DVec2)> = true_walls.iter().filter(|t| seen(t.0, t.1)).collect();
    let recalled = seen_walls.iter().filter(|t| walls.iter().any(|w| matches((w.a, w.b), ***t))).count();
    // Doors: a moved door by its hinge; a door that never moved (closed: a wall-like piece)
    // by both ends, in either order.
    let door_match = |d: &super::Door, t: &super::sim::TrueDoor| {
        let tip = t.hinge + t.closed_dir * t.width;
        let far = d.hinge + d.closed_dir * d.width;
        (d.hinge - t.hinge).length() < DOOR_RADIUS
            || ((d.hinge - tip).length() < DOOR_RADIUS && (far - t.hinge).length() < DOOR_RADIUS)
    };
    let door_seen = |t: &super::sim::TrueDoor| (0..t.angles.len()).any(|v| seen(t.hinge, t.tip(v)));
    // A found door is right when it matches a true door no earlier found door matched.
    let mut claimed = vec![false; office.doors.len()];
    let found_right = map
        .doors
        .iter()
        .filter(|d| match (0..office.doors.len()).find(|&t| !claimed[t] && door_match(d, &office.doors[t])) {
            Some(t) => {
                claimed[t] = true;
                true
            }
            None => false,
        })
        .count();
    let (mut moved_seen, mut moved_hit, mut never_seen, mut never_hit) = (0, 0, 0, 0);
    let (mut hinge_err, mut width_err, mut n_hinge, mut n_width) = (0.0, 0.0, 0, 0);
    let (mut swing_right, mut swing_n) = (0, 0);
    // The side of the wall a door swings to, as a vector: independent of which end is its hinge.
    let side = |dir: DVec2, swing: f64| dir.perp() * swing;
    for t in office.doors.iter().filter(|t| door_seen(t)) {
        let hit = map.doors.iter().find(|d| door_match(d, t));
        if t.moved {
            moved_seen += 1;
        } else {
            never_seen += 1;
        }
        if let Some(d) = hit {
            if t.moved {
                moved_hit += 1;
                if (d.hinge - t.hinge).length() < DOOR_RADIUS {
                    hinge_err += (d.hinge - t.hinge).length();
                    n_hinge += 1;
                }
            } else {
                never_hit += 1;
                if let Some(sw) = d.swing {
                    swing_n += 1;
                    swing_right += usize::from(side(d.closed_dir, sw).dot(side(t.closed_dir, t.swing)) > 0.0);
                }
            }
            width_err += (d.width - t.width).abs();
            n_width += 1;
        }
    }
    MapScore {
        wall_precision: ratio(wall_hits, walls.len()),
        wall_recall: ratio(recalled, seen_walls.len()),
        door_precision: ratio(found_right, map.doors.len()),
        door_recall_moved: ratio(moved_hit, moved_seen),
        door_recall_never_moved: ratio(never_hit, never_seen),
        moved_doors_seen: moved_seen,
        never_moved_doors_seen: never_seen,
        hinge_error: if n_hinge > 0 { hinge_err / n_hinge as f64 } else { f64::NAN },
        width_error: if n_width > 0 { width_err / n_width as f64 } else { f64::NAN },
        swing_accuracy_never_moved: ratio(swing_right, swing_n),
    }
}

//! A filter's trajectory and map in the formats other SLAM tools read: the TUM RGB-D benchmark's
//! trajectory text (`evo`, the TUM tools) and g2o's graph text (g2o, GTSAM's `readG2o`). bel's
//! own CSV (time, x, y, heading) stays the primary output; these are for comparing with peers.

use std::fmt::Write;

use super::filter::LandmarkEstimate;

/// TUM trajectory: `timestamp tx ty tz qx qy qz qw` per pose, the planar pose lifted to 3D
/// (z = 0, the heading as a rotation about z: q = (0, 0, sin(theta/2), cos(theta/2))).
pub fn tum(trajectory: &[(f64, [f64; 3])]) -> String {
    let mut s = String::from("# timestamp tx ty tz qx qy qz qw\n");
    for (t, [x, y, theta]) in trajectory {
        let (qz, qw) = (0.5 * theta).sin_cos();
        let _ = writeln!(s, "{t:.6} {x:.6} {y:.6} 0 0 0 {qz:.9} {qw:.9}");
    }
    s
}

/// g2o's 2D vocabulary: one `VERTEX_SE2 id x y theta` per pose (ids 0, 1, ... in time order),
/// then one `VERTEX_XY id x y` per landmark (ids after the poses), and `FIX 0` for the start.
/// The file holds the estimate only, no edges: a filter keeps no factors between poses, and
/// made-up information matrices would mislead an optimiser. It loads as initial values (g2o,
/// GTSAM's `readG2o`) beside a graph built from the measurements of `bel slam --measurements`.
pub fn g2o(trajectory: &[(f64, [f64; 3])], landmarks: &[LandmarkEstimate]) -> String {
    let mut s = String::new();
    for (i, (_, [x, y, theta])) in trajectory.iter().enumerate() {
        let _ = writeln!(s, "VERTEX_SE2 {i} {x:.6} {y:.6} {theta:.9}");
    }
    for (j, l) in landmarks.iter().enumerate() {
        let _ = writeln!(s, "VERTEX_XY {} {:.6} {:.6}", trajectory.len() + j, l.xy[0], l.xy[1]);
    }
    if !trajectory.is_empty() {
        s.push_str("FIX 0\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numbers(line: &str) -> Vec<f64> {
        line.split_whitespace().filter_map(|t| t.parse().ok()).collect()
    }

    #[test]
    fn tum_quaternions_give_the_heading_back_and_are_unit() {
        let traj = [(0.0, [0.0, 0.0, 0.0]), (0.2, [1.5, -2.0, 3.0]), (0.4, [2.0, 1.0, -2.5])];
        let text = tum(&traj);
        let rows: Vec<Vec<f64>> = text.lines().skip(1).map(numbers).collect();
        assert_eq!(rows.len(), 3);
        for (row, (t, p)) in rows.iter().zip(&traj) {
            assert_eq!(row.len(), 8);
            assert!((row[0] - t).abs() < 1e-9 && (row[1] - p[0]).abs() < 1e-6 && (row[2] - p[1]).abs() < 1e-6);
            let norm = row[3..].iter().map(|q| q * q).sum::<f64>();
            assert!((norm - 1.0).abs() < 1e-8);
            let heading = 2.0 * row[6].atan2(row[7]);
            assert!((heading - p[2]).abs() < 1e-8, "{heading} vs {}", p[2]);
        }
    }

    #[test]
    fn g2o_numbers_poses_then_landmarks_and_fixes_the_start() {
        let traj = [(0.0, [0.0, 0.0, 0.1]), (0.2, [1.0, 0.5, 0.2])];
        let lm = [LandmarkEstimate { xy: [4.0, -3.0], cov: [1.0, 0.0, 1.0] }];
        let text = g2o(&traj, &lm);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4);
        assert_eq!(numbers(lines[1]), vec![1.0, 1.0, 0.5, 0.2]);
        assert!(lines[1].starts_with("VERTEX_SE2 "));
        assert_eq!(lines[2], "VERTEX_XY 2 4.000000 -3.000000");
        assert_eq!(lines[3], "FIX 0");
        assert_eq!(g2o(&[], &[]), "");
    }
}

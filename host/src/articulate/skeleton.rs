//! The skeleton of an articulated model: parts that share mesh edges are joined, and each
//! joint sits at the point that moves least between the two parts' motions across instances.
//!
//! For parts `a` and `b` the joint `x` minimises
//! `sum_i |(R_ai - R_bi) x + t_ai - t_bi|^2 + mu |x - c|^2`, with `c` the midpoint of the edges
//! the two parts share. A ball joint seen in two or more non-degenerate rotations fixes `x`
//! alone; a hinge leaves its axis free, and the small `mu` picks the point of the axis nearest
//! the contact, which is where a hinge is drawn.

use std::collections::BTreeMap;

use glam::{DMat3, DVec3};

use super::{Joint, Motion};

/// The weight of the pull towards the contact, relative to the mean squared size of the
/// rotation differences (so it only decides what the motions leave free).
const MU: f64 = 1e-6;

/// The joints between parts of `labels` over `edges`, in the rest pose's coordinates; pairs
/// sharing fewer than `min_contact` edges are not joined.
pub fn joints(
    rest: &[DVec3],
    edges: &[[u32; 2]],
    labels: &[u32],
    motions: &[Vec<Motion>],
    min_contact: usize,
) -> Vec<Joint> {
    let mut contact: BTreeMap<(u32, u32), (usize, DVec3)> = BTreeMap::new();
    for &[u, v] in edges {
        let (a, b) = (labels[u as usize], labels[v as usize]);
        if a != b {
            let e = contact.entry((a.min(b), a.max(b))).or_insert((0, DVec3::ZERO));
            e.0 += 1;
            e.1 += (rest[u as usize] + rest[v as usize]) / 2.0;
        }
    }
    let mut joints: Vec<Joint> = contact
        .into_iter()
        .filter(|(_, (count, _))| *count >= min_contact.max(1))
        .map(|((a, b), (count, sum))| {
            let c = sum / count as f64;
            let point = joint_point(&motions[a as usize], &motions[b as usize], c);
            Joint {
                parts: [a, b],
                point: point.to_array(),
                contacts: count,
                movement: movement(&motions[a as usize], &motions[b as usize], point),
                in_tree: false,
            }
        })
        .collect();
    spanning_tree(&mut joints, motions.len());
    joints
}

/// Marks the maximum spanning forest of the joints by contact count (Kruskal, ties by parts).
fn spanning_tree(joints: &mut [Joint], parts: usize) {
    let mut root: Vec<usize> = (0..parts).collect();
    fn find(root: &mut [usize], mut x: usize) -> usize {
        while root[x] != x {
            root[x] = root[root[x]];
            x = root[x];
        }
        x
    }
    let mut order: Vec<usize> = (0..joints.len()).collect();
    order.sort_by(|&i, &j| joints[j].contacts.cmp(&joints[i].contacts).then(joints[i].parts.cmp(&joints[j].parts)));
    for i in order {
        let (a, b) = (find(&mut root, joints[i].parts[0] as usize), find(&mut root, joints[i].parts[1] as usize));
        if a != b {
            root[a] = b;
            joints[i].in_tree = true;
        }
    }
}

/// The least-squares joint of two parts' motion sequences, pulled towards `c` by [`MU`].
pub fn joint_point(ma: &[Motion], mb: &[Motion], c: DVec3) -> DVec3 {
    let mut lhs = DMat3::ZERO;
    let mut rhs = DVec3::ZERO;
    let mut size = 0.0;
    for (a, b) in ma.iter().zip(mb) {
        let d = a.matrix() - b.matrix();
        let dt = DVec3::from_array(b.translation) - DVec3::from_array(a.translation);
        lhs += d.transpose() * d;
        rhs += d.transpose() * dt;
        size += (d.transpose() * d).to_cols_array().iter().step_by(4).sum::<f64>();
    }
    let mu = MU * (size / ma.len().max(1) as f64).max(f64::MIN_POSITIVE);
    lhs += DMat3::from_diagonal(DVec3::splat(mu));
    rhs += mu * c;
    let x = lhs.inverse() * rhs;
    if x.is_finite() { x } else { c }
}

/// RMS over instances of `|T_a x - T_b x|`.
pub fn movement(ma: &[Motion], mb: &[Motion], x: DVec3) -> f64 {
    let sum: f64 = ma.iter().zip(mb).map(|(a, b)| (a.apply(x) - b.apply(x)).length_squared()).sum();
    (sum / ma.len().max(1) as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three parts touching pairwise: the tree keeps the two strongest contacts.
    #[test]
    fn the_tree_drops_the_weakest_contact_of_a_cycle() {
        let joint = |a: u32, b: u32, contacts: usize| Joint {
            parts: [a, b],
            point: [0.0; 3],
            contacts,
            movement: 0.0,
            in_tree: false,
        };
        let mut js = vec![joint(0, 1, 40), joint(0, 2, 5), joint(1, 2, 30), joint(2, 3, 3)];
        spanning_tree(&mut js, 4);
        assert_eq!(js.iter().map(|j| j.in_tree).collect::<Vec<_>>(), [true, false, true, true]);
    }

    fn about(axis: DVec3, angle: f64, pivot: DVec3) -> Motion {
        let r = DMat3::from_axis_angle(axis.normalize(), angle);
        let t = pivot - r * pivot;
        Motion { rotation: r.transpose().to_cols_array_2d(), translation: t.to_array() }
    }

    /// Two parts rotating against each other about a fixed pivot, under a common motion:
    /// the joint is the pivot, and it does not move.
    #[test]
    fn a_ball_joint_is_found_at_its_pivot() {
        let pivot = DVec3::new(0.3, -1.0, 2.0);
        let common = about(DVec3::new(1.0, 2.0, 0.5), 0.7, DVec3::new(5.0, 0.0, 0.0));
        let compose = |m: &Motion, n: &Motion| {
            let r = m.matrix() * n.matrix();
            let t = m.matrix() * DVec3::from_array(n.translation) + DVec3::from_array(m.translation);
            Motion { rotation: r.transpose().to_cols_array_2d(), translation: t.to_array() }
        };
        let ma: Vec<Motion> =
            [0.0, 0.4, -0.8].iter().map(|&a| compose(&common, &about(DVec3::Z, a * 0.1, DVec3::ZERO))).collect();
        let mb: Vec<Motion> = [(DVec3::X, 0.5), (DVec3::Y, 0.9), (DVec3::new(1.0, 1.0, 0.0), -0.6)]
            .iter()
            .zip(&ma)
            .map(|(&(axis, angle), a)| compose(a, &about(axis, angle, pivot)))
            .collect();
        let x = joint_point(&ma, &mb, DVec3::ZERO);
        assert!((x - pivot).length() < 1e-5, "{x} vs {pivot}");
        assert!(movement(&ma, &mb, pivot) < 1e-12 && movement(&ma, &mb, x) < 1e-5, "{}", movement(&ma, &mb, x));
        // A hinge: every rotation about one axis through the pivot; the joint is the point of
        // the axis nearest the contact.
        let mh: Vec<Motion> = [0.5, -0.9].iter().map(|&a| about(DVec3::Z, a, pivot)).collect();
        let id = vec![Motion::IDENTITY; 2];
        let c = pivot + DVec3::new(0.0, 0.0, 0.7) + DVec3::new(0.05, 0.0, 0.0);
        let x = joint_point(&id, &mh, c);
        assert!((x - (pivot + DVec3::new(0.0, 0.0, 0.7))).length() < 1e-3, "{x}");
    }
}

//! A seeded articulated object with ground truth, for scoring part labels and joints: a chain
//! of 3 to 5 bones, or a tree (the chain and a branch of 1 or 2 bones at one of its inner
//! joints), each bone a tube of rings around its axis, skinned to its bone and blended with its
//! neighbour within a short zone at each joint (so the surface is only approximately rigid
//! there, as skin is), posed by forward kinematics with random joint rotations and a random
//! global motion, with Gaussian noise on every vertex of every mesh.
//!
//! Randomness is one Philox sequence keyed by the seed, so an object is the same everywhere.

use bel_geometry::TriMesh;
use bel_kernels::philox::Sequence;
use glam::{DMat3, DVec3};

use crate::runtime::{Result, invalid};

/// What [`generate`] draws.
#[derive(Clone, Debug, PartialEq)]
pub struct GeneratorParams {
    /// Meshes, the rest pose first.
    pub meshes: usize,
    /// Noise standard deviation per coordinate, as a fraction of the object's size.
    pub noise: f64,
    /// Joint rotation angles are drawn from this range (radians), with a random sign.
    pub angle: (f64, f64),
}

impl Default for GeneratorParams {
    fn default() -> Self {
        GeneratorParams { meshes: 5, noise: 0.005, angle: (0.45, 1.0) }
    }
}

/// A true joint: the bones it joins and where it is in the rest pose.
#[derive(Clone, Debug, PartialEq)]
pub struct TrueJoint {
    pub parts: [u32; 2],
    pub point: DVec3,
}

/// An articulated object and its truth.
#[derive(Clone, Debug)]
pub struct Articulated {
    /// The rest pose first, then the posed meshes; all share the faces.
    pub meshes: Vec<TriMesh>,
    /// The bone of every vertex.
    pub labels: Vec<u32>,
    pub joints: Vec<TrueJoint>,
    pub bones: usize,
    /// Whether the bones form a tree (a branch) rather than a chain.
    pub tree: bool,
    /// The rest pose's bounding-box diagonal.
    pub size: f64,
}

struct Bone {
    parent: Option<usize>,
    start: DVec3,
    dir: DVec3,
    length: f64,
    radius: f64,
    /// The child continuing this bone's tube, blended with it at this bone's end.
    tube_child: Option<usize>,
}

/// A vertex of the rest pose: its position, its bone, and the bone it blends with and its
/// own weight there (1 away from joints).
struct Skin {
    x: DVec3,
    bone: usize,
    other: usize,
    weight: f64,
}

const RING: usize = 16;
const SPACING: f64 = 0.1;

fn unit(r: &mut Sequence) -> DVec3 {
    loop {
        let v = DVec3::new(r.normal(), r.normal(), r.normal());
        if v.length() > 1e-6 {
            return v.normalize();
        }
    }
}

/// A unit vector perpendicular to `d`.
fn perpendicular(d: DVec3) -> DVec3 {
    d.any_orthonormal_vector()
}

fn smooth(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// One seeded object.
pub fn generate(seed: u64, params: &GeneratorParams) -> Result<Articulated> {
    if params.meshes < 2 {
        return Err(invalid(format!("an articulated object needs at least 2 meshes (got {})", params.meshes)));
    }
    if !(params.noise >= 0.0 && params.noise.is_finite()) {
        return Err(invalid(format!("noise {} is not a finite non-negative number", params.noise)));
    }
    let mut r = Sequence::new(seed);
    let chain = 3 + r.below(3) as usize;
    let tree = r.uniform() < 0.5;
    let radius = r.range(0.18, 0.25);
    let mut bones: Vec<Bone> = Vec::new();
    let (mut start, mut dir) = (DVec3::ZERO, DVec3::X);
    for k in 0..chain {
        if k > 0 {
            let bend = r.range(0.3, 0.6) * if r.uniform() < 0.5 { -1.0 } else { 1.0 };
            dir = (DMat3::from_axis_angle(DVec3::Z, bend) * DMat3::from_axis_angle(DVec3::Y, r.range(-0.2, 0.2)) * dir)
                .normalize();
        }
        let length = r.range(1.0, 1.5);
        if k > 0 {
            bones[k - 1].tube_child = Some(k);
        }
        bones.push(Bone { parent: k.checked_sub(1), start, dir, length, radius, tube_child: None });
        start += dir * length;
    }
    let mut branch_parent = None;
    if tree {
        // The branch leaves the end of an inner bone, sideways.
        let parent = r.below(chain as u64 - 1) as usize;
        branch_parent = Some(parent);
        let p = &bones[parent];
        let side = if r.uniform() < 0.5 { -1.0 } else { 1.0 };
        let mut dir = (DMat3::from_axis_angle(DVec3::Z, side * r.range(1.1, 1.5)) * p.dir).normalize();
        let mut start = p.start + p.dir * p.length;
        let count = 1 + r.below(2) as usize;
        for k in 0..count {
            let length = r.range(0.8, 1.2);
            let id = bones.len();
            let parent = if k == 0 { parent } else { id - 1 };
            if k > 0 {
                bones[id - 1].tube_child = Some(id);
                dir = (DMat3::from_axis_angle(DVec3::Z, r.range(-0.5, 0.5)) * dir).normalize();
            }
            bones.push(Bone { parent: Some(parent), start, dir, length, radius: radius * 0.7, tube_child: None });
            start += dir * length;
        }
    }
    let (skin, faces) = surface(&bones, chain, branch_parent);
    let n = skin.len();
    let rest: Vec<DVec3> = skin.iter().map(|s| s.x).collect();
    let (lo, hi) = rest.iter().fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), &x| (lo.min(x), hi.max(x)));
    let size = (hi - lo).length();
    let sigma = params.noise * size;
    let mut meshes = Vec::with_capacity(params.meshes);
    for i in 0..params.meshes {
        let motions =
            if i == 0 { vec![(DMat3::IDENTITY, DVec3::ZERO); bones.len()] } else { pose(&bones, &mut r, params) };
        let apply = |b: usize, x: DVec3| motions[b].0 * x + motions[b].1;
        let vertices = skin
            .iter()
            .map(|s| {
                let y = s.weight * apply(s.bone, s.x) + (1.0 - s.weight) * apply(s.other, s.x);
                let e = DVec3::new(r.normal(), r.normal(), r.normal()) * sigma;
                (y + e).as_vec3()
            })
            .collect();
        meshes.push(TriMesh::new(vertices, faces.clone()).map_err(|e| invalid(format!("generated mesh: {e}")))?);
    }
    let joints = bones
        .iter()
        .enumerate()
        .filter_map(|(b, bone)| bone.parent.map(|p| TrueJoint { parts: [p as u32, b as u32], point: bone.start }))
        .collect();
    debug_assert_eq!(n, meshes[0].vertices.len());
    Ok(Articulated {
        meshes,
        labels: skin.iter().map(|s| s.bone as u32).collect(),
        joints,
        bones: bones.len(),
        tree,
        size,
    })
}

/// Every bone's motion in one posed instance: a random rotation about each bone's start joint
/// composed down the tree, after a random global motion.
fn pose(bones: &[Bone], r: &mut Sequence, params: &GeneratorParams) -> Vec<(DMat3, DVec3)> {
    let global = (DMat3::from_axis_angle(unit(r), r.range(0.0, std::f64::consts::PI)), unit(r) * r.range(0.0, 1.0));
    let mut out: Vec<(DMat3, DVec3)> = Vec::with_capacity(bones.len());
    for b in bones {
        let angle = r.range(params.angle.0, params.angle.1) * if r.uniform() < 0.5 { -1.0 } else { 1.0 };
        let q = DMat3::from_axis_angle(unit(r), angle);
        // About the start joint J: x -> Q (x - J) + J, after the parent's motion.
        let local = (q, b.start - q * b.start);
        let parent = b.parent.map_or(global, |p| out[p]);
        out.push((parent.0 * local.0, parent.0 * local.1 + parent.1));
    }
    out
}

/// The tubes' vertices (skinned) and faces: one tube along the chain, one along the branch
/// with its first ring stitched to the nearest chain vertices, caps closing the free ends.
fn surface(bones: &[Bone], chain: usize, branch_parent: Option<usize>) -> (Vec<Skin>, Vec<[u32; 3]>) {
    let mut skin = Vec::new();
    let mut faces = Vec::new();
    let chain_tube: Vec<usize> = (0..chain).collect();
    tube(bones, &chain_tube, 0.0, true, &mut skin, &mut faces);
    if let Some(parent) = branch_parent {
        let main_end = skin.len();
        let branch: Vec<usize> = (chain..bones.len()).collect();
        let first_ring = skin.len() as u32;
        tube(bones, &branch, bones[parent].radius, false, &mut skin, &mut faces);
        // Stitched to the parent bone's own vertices, so the branch touches the bone it hangs
        // from (not its sibling across the joint).
        let nearest = |x: DVec3| {
            (0..main_end)
                .filter(|&a| skin[a].bone == parent)
                .min_by(|&a, &b| skin[a].x.distance_squared(x).total_cmp(&skin[b].x.distance_squared(x)))
                .unwrap_or(0) as u32
        };
        for j in 0..RING as u32 {
            let (a, b) = (first_ring + j, first_ring + (j + 1) % RING as u32);
            faces.push([a, b, nearest(skin[a as usize].x)]);
        }
    }
    (skin, faces)
}

/// Rings along consecutive bones `path`, from `offset` along the first; a start cap when
/// `cap_start`, an end cap always.
fn tube(bones: &[Bone], path: &[usize], offset: f64, cap_start: bool, skin: &mut Vec<Skin>, faces: &mut Vec<[u32; 3]>) {
    let mut frame = perpendicular(bones[path[0]].dir);
    let mut rings: Vec<u32> = Vec::new();
    let mut prev_dir = bones[path[0]].dir;
    for (k, &b) in path.iter().enumerate() {
        let bone = &bones[b];
        // Parallel transport of the ring's frame from the previous bone's axis to this one's.
        let q = glam::DQuat::from_rotation_arc(prev_dir, bone.dir);
        frame = (q * frame - bone.dir * (q * frame).dot(bone.dir)).normalize();
        prev_dir = bone.dir;
        let blend = 0.6 * bone.radius;
        let first = if k == 0 { offset } else { 0.0 };
        let rings_here = ((bone.length - first) / SPACING).round().max(1.0) as usize;
        for j in 0..rings_here {
            let s = first + (j as f64 + 0.5) * (bone.length - first) / rings_here as f64;
            // Blend with the parent near the start (on the tube) and the tube child near the end.
            let (other, weight) = if k > 0 && s < blend {
                (bones[b].parent.unwrap_or(b), 0.5 + 0.5 * smooth(s / blend))
            } else if let Some(c) = bone.tube_child.filter(|_| bone.length - s < blend) {
                (c, 0.5 + 0.5 * smooth((bone.length - s) / blend))
            } else {
                (b, 1.0)
            };
            rings.push(skin.len() as u32);
            let centre = bone.start + bone.dir * s;
            let side = bone.dir.cross(frame);
            for t in 0..RING {
                let a = std::f64::consts::TAU * t as f64 / RING as f64;
                let x = centre + bone.radius * (a.cos() * frame + a.sin() * side);
                skin.push(Skin { x, bone: b, other, weight });
            }
        }
    }
    let ring = RING as u32;
    for w in rings.windows(2) {
        for t in 0..ring {
            let (a0, a1) = (w[0] + t, w[0] + (t + 1) % ring);
            let (b0, b1) = (w[1] + t, w[1] + (t + 1) % ring);
            faces.push([a0, a1, b1]);
            faces.push([a0, b1, b0]);
        }
    }
    let mut cap = |ring_start: u32, bone: usize, centre: DVec3, flip: bool| {
        let c = skin.len() as u32;
        skin.push(Skin { x: centre, bone, other: bone, weight: 1.0 });
        for t in 0..ring {
            let (a, b) = (ring_start + t, ring_start + (t + 1) % ring);
            faces.push(if flip { [c, b, a] } else { [c, a, b] });
        }
    };
    let (first, last) = (path[0], path[path.len() - 1]);
    if cap_start {
        cap(rings[0], first, bones[first].start, true);
    }
    let end = bones[last].start + bones[last].dir * bones[last].length;
    cap(*rings.last().unwrap_or(&0), last, end, false);
}

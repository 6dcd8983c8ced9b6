//! Closest points on a triangle mesh through its BVH: the CPU twin of
//! `wgsl/closest_point.wgsl`, one query per invocation.
//!
//! The traversal is depth-first with a fixed stack of [`STACK`] node indices: at an inner node
//! both children's boxes are measured and the nearer is visited first (pushed last); a node is
//! skipped when its box is farther than the best triangle found so far, both when it is pushed
//! and when it is popped. Leaves test each triangle with Ericson's point-triangle routine
//! (Real-Time Collision Detection, 5.1.5), Voronoi regions of the vertices, then the edges,
//! then the interior, written with the same operations in the same order on both sides.
//!
//! Tolerance: f32 on both sides and the same order of operations, so a GPU that fuses
//! multiply-adds differs by a few ulps in the distance; where two faces tie (a query nearest a
//! shared vertex or edge) either may be reported, at the same distance.

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

/// The traversal stack's depth: a BVH deeper than `STACK - 1` levels is refused by the host.
pub const STACK: usize = 64;
/// No face found (only for an empty BVH, which the host refuses).
pub const NO_FACE: u32 = u32::MAX;
/// Threads per workgroup.
pub const WG: u32 = 64;

/// WGSL `BvhNode` (32 bytes): an inner node (`count == 0`) has children `index` and
/// `index + 1`; a leaf holds triangles `index .. index + count`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct BvhNode {
    pub min: [f32; 3],
    /// 0 for an inner node, else the number of triangles in the leaf.
    pub count: u32,
    pub max: [f32; 3],
    /// First child (inner node) or first triangle (leaf).
    pub index: u32,
}

/// WGSL `BvhTriangle` (48 bytes): corners in leaf order and the source face.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct BvhTriangle {
    pub v0: [f32; 3],
    /// Index of this triangle in the source mesh's face list.
    pub face: u32,
    pub v1: [f32; 3],
    pub pad0: u32,
    pub v2: [f32; 3],
    pub pad1: u32,
}

/// WGSL `ClosestParams`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct ClosestParams {
    pub count: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

/// WGSL `ClosestQuery` (16 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ClosestQuery {
    pub p: [f32; 3],
    pub pad: u32,
}

/// WGSL `ClosestHit` (32 bytes): the nearest point, its face and squared distance.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ClosestHit {
    pub point: [f32; 3],
    pub face: u32,
    pub dist_sq: f32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

type V = [f32; 3];

fn sub(a: V, b: V) -> V {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: V, b: V) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `a + s * d`.
fn along(a: V, s: f32, d: V) -> V {
    [a[0] + s * d[0], a[1] + s * d[1], a[2] + s * d[2]]
}

fn dist_sq(a: V, b: V) -> f32 {
    let d = sub(a, b);
    dot(d, d)
}

fn on_segment(p: V, a: V, b: V) -> V {
    let ab = sub(b, a);
    let len = dot(ab, ab);
    if len <= 0.0 {
        return a;
    }
    along(a, (dot(sub(p, a), ab) / len).clamp(0.0, 1.0), ab)
}

/// The point of triangle `abc` nearest `p`; a zero-area triangle falls back to the nearest of
/// its edges.
pub fn closest_on_triangle(p: V, a: V, b: V, c: V) -> V {
    let ab = sub(b, a);
    let ac = sub(c, a);
    let ap = sub(p, a);
    let d1 = dot(ab, ap);
    let d2 = dot(ac, ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = sub(p, b);
    let d3 = dot(ab, bp);
    let d4 = dot(ac, bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return along(a, d1 / (d1 - d3), ab);
    }
    let cp = sub(p, c);
    let d5 = dot(ab, cp);
    let d6 = dot(ac, cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return along(a, d2 / (d2 - d6), ac);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return along(b, (d4 - d3) / ((d4 - d3) + (d5 - d6)), sub(c, b));
    }
    let denom = va + vb + vc;
    if denom > 0.0 && denom.is_finite() {
        let v = vb / denom;
        let w = vc / denom;
        return along(along(a, v, ab), w, ac);
    }
    // Degenerate (collinear) triangle: the nearest of the three segments.
    let mut best = on_segment(p, a, b);
    for q in [on_segment(p, b, c), on_segment(p, c, a)] {
        if dist_sq(q, p) < dist_sq(best, p) {
            best = q;
        }
    }
    best
}

fn box_dist_sq(p: V, n: &BvhNode) -> f32 {
    let d = |k: usize| (n.min[k] - p[k]).max(p[k] - n.max[k]).max(0.0);
    let (x, y, z) = (d(0), d(1), d(2));
    x * x + y * y + z * z
}

/// The closest point of the BVH's triangles to `p`.
pub fn closest(nodes: &[BvhNode], tris: &[BvhTriangle], p: V) -> ClosestHit {
    let mut hit = ClosestHit { face: NO_FACE, dist_sq: f32::INFINITY, ..ClosestHit::default() };
    let mut stack = [0u32; STACK];
    let mut sp = 1;
    while sp > 0 {
        sp -= 1;
        let n = &nodes[stack[sp] as usize];
        if box_dist_sq(p, n) > hit.dist_sq {
            continue;
        }
        if n.count > 0 {
            for t in &tris[n.index as usize..(n.index + n.count) as usize] {
                let q = closest_on_triangle(p, t.v0, t.v1, t.v2);
                let d = dist_sq(q, p);
                // The second test keeps a face even where every distance overflows to infinity.
                if d < hit.dist_sq || hit.face == NO_FACE {
                    hit = ClosestHit { point: q, face: t.face, dist_sq: d, ..ClosestHit::default() };
                }
            }
        } else {
            let (a, b) = (n.index, n.index + 1);
            let (da, db) = (box_dist_sq(p, &nodes[a as usize]), box_dist_sq(p, &nodes[b as usize]));
            // The farther child first, so that the nearer is popped next.
            let (near, far, dn, df) = if da <= db { (a, b, da, db) } else { (b, a, db, da) };
            if df <= hit.dist_sq && sp < STACK {
                stack[sp] = far;
                sp += 1;
            }
            if dn <= hit.dist_sq && sp < STACK {
                stack[sp] = near;
                sp += 1;
            }
        }
    }
    hit
}

/// [`closest`] for every query, in parallel.
pub fn closest_cpu(nodes: &[BvhNode], tris: &[BvhTriangle], queries: &[ClosestQuery], out: &mut [ClosestHit]) {
    out.par_iter_mut().zip(queries).for_each(|(o, q)| *o = closest(nodes, tris, q.p));
}

// Closest points on a triangle mesh through its BVH, one query per invocation. CPU twin:
// src/closest_point.rs (same traversal, same operations in the same order).
//
// Depth-first with a fixed stack: at an inner node the nearer child is visited first, and a
// node is skipped when its box is farther than the best triangle so far, when pushed and when
// popped. Leaves use Ericson's point-triangle test (Voronoi regions: vertices, edges, interior).

struct ClosestParams {
    count: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

struct BvhNode {
    min: vec3<f32>,
    count: u32,
    max: vec3<f32>,
    index: u32,
}

struct BvhTriangle {
    v0: vec3<f32>,
    face: u32,
    v1: vec3<f32>,
    pad0: u32,
    v2: vec3<f32>,
    pad1: u32,
}

struct ClosestQuery {
    p: vec3<f32>,
    pad: u32,
}

struct ClosestHit {
    point: vec3<f32>,
    face: u32,
    dist_sq: f32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<uniform> params: ClosestParams;
@group(0) @binding(1) var<storage, read> nodes: array<BvhNode>;
@group(0) @binding(2) var<storage, read> tris: array<BvhTriangle>;
@group(0) @binding(3) var<storage, read> queries: array<ClosestQuery>;
@group(0) @binding(4) var<storage, read_write> hits: array<ClosestHit>;

const STACK: u32 = 64u;
const NO_FACE: u32 = 0xFFFFFFFFu;

fn dot3(a: vec3<f32>, b: vec3<f32>) -> f32 {
    return a.x * b.x + a.y * b.y + a.z * b.z;
}

fn along(a: vec3<f32>, s: f32, d: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(a.x + s * d.x, a.y + s * d.y, a.z + s * d.z);
}

fn dist_sq(a: vec3<f32>, b: vec3<f32>) -> f32 {
    let d = a - b;
    return dot3(d, d);
}

fn on_segment(p: vec3<f32>, a: vec3<f32>, b: vec3<f32>) -> vec3<f32> {
    let ab = b - a;
    let len = dot3(ab, ab);
    if len <= 0.0 {
        return a;
    }
    return along(a, clamp(dot3(p - a, ab) / len, 0.0, 1.0), ab);
}

fn is_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7F800000u) != 0x7F800000u;
}

fn closest_on_triangle(p: vec3<f32>, a: vec3<f32>, b: vec3<f32>, c: vec3<f32>) -> vec3<f32> {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = dot3(ab, ap);
    let d2 = dot3(ac, ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let d3 = dot3(ab, bp);
    let d4 = dot3(ac, bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return along(a, d1 / (d1 - d3), ab);
    }
    let cp = p - c;
    let d5 = dot3(ab, cp);
    let d6 = dot3(ac, cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return along(a, d2 / (d2 - d6), ac);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return along(b, (d4 - d3) / ((d4 - d3) + (d5 - d6)), c - b);
    }
    let denom = va + vb + vc;
    if denom > 0.0 && is_finite(denom) {
        let v = vb / denom;
        let w = vc / denom;
        return along(along(a, v, ab), w, ac);
    }
    var best = on_segment(p, a, b);
    let q1 = on_segment(p, b, c);
    if dist_sq(q1, p) < dist_sq(best, p) {
        best = q1;
    }
    let q2 = on_segment(p, c, a);
    if dist_sq(q2, p) < dist_sq(best, p) {
        best = q2;
    }
    return best;
}

fn box_dist_sq(p: vec3<f32>, n: BvhNode) -> f32 {
    let d = max(max(n.min - p, p - n.max), vec3<f32>(0.0));
    return d.x * d.x + d.y * d.y + d.z * d.z;
}

@compute @workgroup_size(64)
fn closest_point(@builtin(global_invocation_id) gid: vec3<u32>,
                 @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * 64u;
    if t >= params.count {
        return;
    }
    let p = queries[t].p;
    var best_point = vec3<f32>(0.0);
    var best_face = NO_FACE;
    var best_d = bitcast<f32>(0x7F800000u);
    var stack: array<u32, 64>;
    stack[0] = 0u;
    var sp = 1u;
    while sp > 0u {
        sp -= 1u;
        let n = nodes[stack[sp]];
        if box_dist_sq(p, n) > best_d {
            continue;
        }
        if n.count > 0u {
            for (var k = n.index; k < n.index + n.count; k++) {
                let tri = tris[k];
                let q = closest_on_triangle(p, tri.v0, tri.v1, tri.v2);
                let d = dist_sq(q, p);
                if d < best_d || best_face == NO_FACE {
                    best_point = q;
                    best_face = tri.face;
                    best_d = d;
                }
            }
        } else {
            let a = n.index;
            let b = n.index + 1u;
            let da = box_dist_sq(p, nodes[a]);
            let db = box_dist_sq(p, nodes[b]);
            var near = a;
            var far = b;
            var dn = da;
            var df = db;
            if da > db {
                near = b;
                far = a;
                dn = db;
                df = da;
            }
            if df <= best_d && sp < STACK {
                stack[sp] = far;
                sp += 1u;
            }
            if dn <= best_d && sp < STACK {
                stack[sp] = near;
                sp += 1u;
            }
        }
    }
    hits[t] = ClosestHit(best_point, best_face, best_d, 0u, 0u, 0u);
}

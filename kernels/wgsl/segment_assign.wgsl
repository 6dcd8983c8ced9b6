// The E-step of object-map EM: every scan point against the candidate segments of its grid
// cell (every segment that comes near the cell) and the clutter class. A point's likelihood under a segment is a Gaussian in its distance to the
// segment (the nearest point of it, ends included); under clutter a constant density. Each
// invocation keeps, for one point, the best segment, its responsibility (its share of the
// mixture, segments and clutter together, by a running log-sum-exp) and the squared distance.
// CPU twin: src/segment_assign.rs (same loop, same operations in the same order).

struct AssignParams {
    points: u32,
    segments: u32,
    // 1 / (2 sigma^2).
    inv_two_var: f32,
    // log of the clutter density relative to a segment's peak density.
    log_clutter: f32,
}

struct Assignment {
    segment: u32,
    resp: f32,
    dist_sq: f32,
    pad: u32,
}

@group(0) @binding(0) var<uniform> params: AssignParams;
// (x, y, cell as u32 bits, unused).
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>;
// (ax, ay, bx, by).
@group(0) @binding(2) var<storage, read> segments: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> assignments: array<Assignment>;
// Cell c's candidates are cell_segments[cell_start[c] .. cell_start[c + 1]], ascending.
@group(0) @binding(4) var<storage, read> cell_start: array<u32>;
@group(0) @binding(5) var<storage, read> cell_segments: array<u32>;

const NONE: u32 = 0xFFFFFFFFu;

fn segment_dist_sq(p: vec2<f32>, s: vec4<f32>) -> f32 {
    let a = s.xy;
    let e = s.zw - a;
    let len = e.x * e.x + e.y * e.y;
    var t = 0.0;
    if len > 0.0 {
        t = clamp(((p.x - a.x) * e.x + (p.y - a.y) * e.y) / len, 0.0, 1.0);
    }
    let dx = a.x + t * e.x - p.x;
    let dy = a.y + t * e.y - p.y;
    return dx * dx + dy * dy;
}

@compute @workgroup_size(64)
fn segment_assign(@builtin(global_invocation_id) gid: vec3<u32>,
                  @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    if i >= params.points {
        return;
    }
    let p = points[i].xy;
    let cell = bitcast<u32>(points[i].z);
    // Running log-sum-exp over the clutter and every segment.
    var m = params.log_clutter;
    var sum = 1.0;
    var best = NONE;
    var best_ll = params.log_clutter;
    var best_d = 0.0;
    for (var k = cell_start[cell]; k < cell_start[cell + 1u]; k++) {
        let s = cell_segments[k];
        let d = segment_dist_sq(p, segments[s]);
        let ll = -d * params.inv_two_var;
        if ll > m {
            sum = sum * exp(m - ll) + 1.0;
            m = ll;
        } else {
            sum += exp(ll - m);
        }
        if ll > best_ll {
            best = s;
            best_ll = ll;
            best_d = d;
        }
    }
    var resp = 0.0;
    if best != NONE {
        resp = exp(best_ll - m) / sum;
    }
    assignments[i] = Assignment(best, resp, best_d, 0u);
}

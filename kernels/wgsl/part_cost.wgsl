// The data term of articulated-model EM: for every vertex v and part p, the squared distance
// between vertex v's rest position moved by part p's rigid transform in each instance and its
// position in that instance, summed over instances. One (vertex, part) pair per invocation.
// CPU twin: src/part_cost.rs (same loop, same operations in the same order).

struct PartCostParams {
    vertices: u32,
    parts: u32,
    instances: u32,
    pad: u32,
}

// Rows of [R | t]: row k is (R[k][0], R[k][1], R[k][2], t[k]).
struct Rigid {
    r0: vec4<f32>,
    r1: vec4<f32>,
    r2: vec4<f32>,
}

@group(0) @binding(0) var<uniform> params: PartCostParams;
// Rest positions (xyz; w unused), one per vertex.
@group(0) @binding(1) var<storage, read> rest: array<vec4<f32>>;
// Positions in every instance, vertex-major: poses[v * instances + i].
@group(0) @binding(2) var<storage, read> poses: array<vec4<f32>>;
// Part-major: transforms[p * instances + i].
@group(0) @binding(3) var<storage, read> transforms: array<Rigid>;
// Vertex-major: costs[v * parts + p].
@group(0) @binding(4) var<storage, read_write> costs: array<f32>;

fn row(r: vec4<f32>, x: vec3<f32>) -> f32 {
    return r.x * x.x + r.y * x.y + r.z * x.z + r.w;
}

@compute @workgroup_size(64)
fn part_cost(@builtin(global_invocation_id) gid: vec3<u32>,
             @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * 64u;
    if t >= params.vertices * params.parts {
        return;
    }
    let v = t / params.parts;
    let p = t % params.parts;
    let x = rest[v].xyz;
    var sum = 0.0;
    for (var i = 0u; i < params.instances; i++) {
        let m = transforms[p * params.instances + i];
        let y = poses[v * params.instances + i];
        let dx = row(m.r0, x) - y.x;
        let dy = row(m.r1, x) - y.y;
        let dz = row(m.r2, x) - y.z;
        sum += dx * dx + dy * dy + dz * dz;
    }
    costs[t] = sum;
}

// Edge-graph distances from many sources: one min-plus relaxation sweep over every
// (source, vertex) pair, reading the previous sweep's distances. CPU twin: src/geodesic.rs.
// `changed[0]` is set when any distance falls, so the host knows when to stop.

struct GeoParams {
    vertices: u32,
    sources: u32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> params: GeoParams;
@group(0) @binding(1) var<storage, read> offsets: array<u32>;
@group(0) @binding(2) var<storage, read> neighbours: array<u32>;
@group(0) @binding(3) var<storage, read> weights: array<f32>;
@group(0) @binding(4) var<storage, read> src: array<f32>;
@group(0) @binding(5) var<storage, read_write> dst: array<f32>;
@group(0) @binding(6) var<storage, read_write> changed: array<atomic<u32>>;

@compute @workgroup_size(64)
fn geodesic_relax(@builtin(global_invocation_id) gid: vec3<u32>,
                  @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * 64u;
    let n = params.vertices;
    if t >= n * params.sources {
        return;
    }
    let row = (t / n) * n;
    let x = t - row;
    let own = src[t];
    var d = own;
    for (var k = offsets[x]; k < offsets[x + 1u]; k++) {
        let c = src[row + neighbours[k]] + weights[k];
        if c < d {
            d = c;
        }
    }
    dst[t] = d;
    if d < own {
        atomicOr(&changed[0], 1u);
    }
}

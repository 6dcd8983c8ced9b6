// The free-space half of object-map EM's beam model: every laser beam against every map
// segment. A beam that crosses a segment and ends beyond it by more than `margin` saw through
// it: the segment was not there in that beam's visit. Each invocation takes one beam, walks
// every segment and adds one to the crossed bin of that segment's count for the beam's visit.
// CPU twin: src/beam_pass.rs (same arithmetic; atomic adds there too, so counts are equal).

struct PassParams {
    beams: u32,
    segments: u32,
    margin: f32,
    pad: u32,
}

struct Beam {
    origin: vec2<f32>,
    dir: vec2<f32>,
    range: f32,
    visit: u32,
    pad0: u32,
    pad1: u32,
}

// Counts of segment s live at offset + visit * bins + bin.
struct PassSegment {
    a: vec2<f32>,
    b: vec2<f32>,
    offset: u32,
    bins: u32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> params: PassParams;
@group(0) @binding(1) var<storage, read> beams: array<Beam>;
@group(0) @binding(2) var<storage, read> segments: array<PassSegment>;
@group(0) @binding(3) var<storage, read_write> passes: array<atomic<u32>>;

@compute @workgroup_size(64)
fn beam_pass(@builtin(global_invocation_id) gid: vec3<u32>,
             @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    if i >= params.beams {
        return;
    }
    let beam = beams[i];
    let o = beam.origin;
    let d = beam.dir;
    for (var s = 0u; s < params.segments; s++) {
        let seg = segments[s];
        let ex = seg.b.x - seg.a.x;
        let ey = seg.b.y - seg.a.y;
        let denom = d.x * ey - d.y * ex;
        if abs(denom) < 1e-12 {
            continue;
        }
        let wx = seg.a.x - o.x;
        let wy = seg.a.y - o.y;
        let t = (wx * ey - wy * ex) / denom;
        let u = (wx * d.y - wy * d.x) / denom;
        if t > 0.0 && t + params.margin < beam.range && u >= 0.0 && u < 1.0 {
            let bin = min(u32(u * f32(seg.bins)), seg.bins - 1u);
            atomicAdd(&passes[seg.offset + beam.visit * seg.bins + bin], 1u);
        }
    }
}

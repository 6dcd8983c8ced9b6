// Vehicle and range-bearing sensor models of planar SLAM. Library: functions only.
// CPU twin: kernels/src/slam_model.rs (generic over the float type; f32 here).
// Matrices are WGSL's column-major types: matCxR has C columns and R rows.

const PI: f32 = 3.14159265358979;
const TAU: f32 = 6.28318530717959;
const MODEL_ACKERMANN: u32 = 0u;
const MODEL_VELOCITY: u32 = 1u;
const LN_2PI_SLAM: f32 = 1.8378770664093453;

fn wrap_angle(a: f32) -> f32 {
    return a - TAU * floor((a + PI) / TAU);
}

struct Vehicle {
    model: u32,
    l: f32,
    h: f32,
    a: f32,
    b: f32,
}

struct MotionStep {
    pose: vec3<f32>,
    // d pose / d pose (3x3) and d pose / d control (3 rows, 2 columns).
    f: mat3x3<f32>,
    g: mat2x3<f32>,
}

fn motion_step(veh: Vehicle, pose: vec3<f32>, u: vec2<f32>, dt: f32) -> MotionStep {
    let s = sin(pose.z);
    let co = cos(pose.z);
    var out: MotionStep;
    if veh.model == MODEL_VELOCITY {
        let v = u.x;
        out.pose = vec3<f32>(pose.x + dt * v * co, pose.y + dt * v * s, wrap_angle(pose.z + dt * u.y));
        out.f = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0),
            vec3<f32>(-dt * v * s, dt * v * co, 1.0));
        out.g = mat2x3<f32>(vec3<f32>(dt * co, dt * s, 0.0), vec3<f32>(0.0, 0.0, dt));
        return out;
    }
    let ve = u.x;
    let t = tan(u.y);
    let denom = 1.0 - t * veh.h / veh.l;
    let cv = 1.0 / denom;
    let vc = ve * cv;
    let k = vc / veh.l * t;
    let fwd = veh.a * s + veh.b * co;
    let side = veh.a * co - veh.b * s;
    out.pose = vec3<f32>(pose.x + dt * (vc * co - k * fwd), pose.y + dt * (vc * s + k * side),
        wrap_angle(pose.z + dt * k));
    out.f = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0),
        vec3<f32>(dt * (-vc * s - k * side), dt * (vc * co - k * fwd), 1.0));
    let dt2 = 1.0 + t * t;
    let dvc = ve * (veh.h / veh.l) * dt2 / (denom * denom);
    let dk = (dvc * t + vc * dt2) / veh.l;
    let dkv = cv * t / veh.l;
    out.g = mat2x3<f32>(
        vec3<f32>(dt * cv * (co - t / veh.l * fwd), dt * cv * (s + t / veh.l * side), dt * dkv),
        vec3<f32>(dt * (dvc * co - dk * fwd), dt * (dvc * s + dk * side), dt * dk));
    return out;
}

struct RangeBearing {
    z: vec2<f32>,
    // d z / d pose (2 rows, 3 columns) and d z / d landmark (2x2).
    hx: mat3x2<f32>,
    hm: mat2x2<f32>,
    ok: bool,
}

fn range_bearing(pose: vec3<f32>, m: vec2<f32>) -> RangeBearing {
    var out: RangeBearing;
    let dx = m.x - pose.x;
    let dy = m.y - pose.y;
    let q = dx * dx + dy * dy;
    let r = sqrt(q);
    out.ok = r >= 1e-6;
    if !out.ok {
        return out;
    }
    out.z = vec2<f32>(r, wrap_angle(atan2(dy, dx) - pose.z));
    out.hx = mat3x2<f32>(vec2<f32>(-dx / r, dy / q), vec2<f32>(-dy / r, -dx / q), vec2<f32>(0.0, -1.0));
    out.hm = mat2x2<f32>(vec2<f32>(dx / r, -dy / q), vec2<f32>(dy / r, dx / q));
    return out;
}

struct InverseRangeBearing {
    m: vec2<f32>,
    g: mat2x2<f32>,
}

fn inverse_range_bearing(pose: vec3<f32>, z: vec2<f32>) -> InverseRangeBearing {
    let s = sin(pose.z + z.y);
    let co = cos(pose.z + z.y);
    var out: InverseRangeBearing;
    out.m = vec2<f32>(pose.x + z.x * co, pose.y + z.x * s);
    out.g = mat2x2<f32>(vec2<f32>(co, s), vec2<f32>(-z.x * s, z.x * co));
    return out;
}

fn innovation(z: vec2<f32>, h: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(z.x - h.x, wrap_angle(z.y - h.y));
}

struct Inverse2 {
    inv: mat2x2<f32>,
    log_det: f32,
    ok: bool,
}

fn inverse2(s: mat2x2<f32>) -> Inverse2 {
    var out: Inverse2;
    let det = s[0][0] * s[1][1] - s[1][0] * s[1][0];
    out.ok = det > 0.0 && s[0][0] > 0.0;
    if !out.ok {
        return out;
    }
    out.inv = mat2x2<f32>(vec2<f32>(s[1][1] / det, -s[1][0] / det), vec2<f32>(-s[1][0] / det, s[0][0] / det));
    out.log_det = log(det);
    return out;
}

fn gauss_loglik2(v: vec2<f32>, inv: mat2x2<f32>, log_det: f32) -> f32 {
    return -0.5 * (dot(v, inv * v) + log_det) - LN_2PI_SLAM;
}

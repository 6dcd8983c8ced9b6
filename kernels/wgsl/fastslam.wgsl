// FastSLAM 1.0 and 2.0 per-particle steps with unknown data association. Needs philox.wgsl
// and slam_model.wgsl. CPU twin: src/fastslam.rs.
//
// One thread per particle. `predict` moves the particle through a run of the scan's controls
// (1.0: sampling noisy controls; 2.0: propagating the mean and accumulating its covariance;
// the host dispatches long runs in pieces of at most `MAX_CONTROLS_PER_DISPATCH`). `observe` scores each
// observation against the particle's gated candidate landmarks (chosen by the host), picks the
// maximum-likelihood one or declares a new landmark when the best log-likelihood is below
// `new_loglik`, updates the landmark EKFs and returns the log-weight increment. FastSLAM 2.0
// first folds the associated observations into the pose proposal, samples the pose from it and
// then updates the landmarks at the sampled pose (Montemerlo et al. 2003).

struct SlamParams {
    particles: u32,
    first_particle: u32,
    n_controls: u32,
    n_obs: u32,
    max_cand: u32,
    model: u32,
    algo: u32,
    first_control: u32,
    veh_l: f32,
    veh_h: f32,
    veh_a: f32,
    veh_b: f32,
    sigma_u1: f32,
    sigma_u2: f32,
    sigma_r: f32,
    sigma_b: f32,
    new_loglik: f32,
    new_weight: f32,
    pad2: u32,
    pad3: u32,
    key_lo: u32,
    key_hi: u32,
    counter_lo: u32,
    counter_hi: u32,
}

struct SlamPose {
    x: f32,
    y: f32,
    theta: f32,
    pad0: f32,
    // Pose covariance (FastSLAM 2.0 proposal): xx, xy, xt, yy, yt, tt.
    cov: array<f32, 6>,
    pad1: f32,
    pad2: f32,
}

struct SlamControl {
    u1: f32,
    u2: f32,
    dt: f32,
    pad0: f32,
}

struct SlamObs {
    range: f32,
    bearing: f32,
    pad0: f32,
    pad1: f32,
}

struct SlamLandmark {
    x: f32,
    y: f32,
    cxx: f32,
    cxy: f32,
    cyy: f32,
    id: u32,
    pad0: u32,
    pad1: u32,
}

struct SlamAssoc {
    id: u32,
    slot: u32,
    loglik: f32,
    x: f32,
    y: f32,
    cxx: f32,
    cxy: f32,
    cyy: f32,
}

@group(0) @binding(0) var<uniform> params: SlamParams;
@group(0) @binding(1) var<storage, read> controls: array<SlamControl>;
@group(0) @binding(2) var<storage, read_write> poses: array<SlamPose>;
@group(0) @binding(3) var<storage, read> observations: array<SlamObs>;
@group(0) @binding(4) var<storage, read> candidates: array<SlamLandmark>;
@group(0) @binding(5) var<storage, read_write> assoc: array<SlamAssoc>;
@group(0) @binding(6) var<storage, read_write> dlogw: array<f32>;

const EMPTY_SLOT: u32 = 0xFFFFFFFFu;
const NEW_LANDMARK: u32 = 0xFFFFFFFEu;
const SAMPLE_DRAW: u32 = 0x80000000u;
const NEG_BIG_SLAM: f32 = -3.0e38;

fn vehicle() -> Vehicle {
    return Vehicle(params.model, params.veh_l, params.veh_h, params.veh_a, params.veh_b);
}

fn normals4(t: u32, index: u32) -> vec4<f32> {
    let w = philox_draw(vec2<u32>(params.key_lo, params.key_hi), params.first_particle + t,
        vec2<u32>(params.counter_lo, params.counter_hi), index);
    let a = box_muller(w.x, w.y);
    let b = box_muller(w.z, w.w);
    return vec4<f32>(a.x, a.y, b.x, b.y);
}

fn sym3(c: array<f32, 6>) -> mat3x3<f32> {
    return mat3x3<f32>(vec3<f32>(c[0], c[1], c[2]), vec3<f32>(c[1], c[3], c[4]), vec3<f32>(c[2], c[4], c[5]));
}

fn unsym3(m: mat3x3<f32>) -> array<f32, 6> {
    return array<f32, 6>(m[0][0], 0.5 * (m[1][0] + m[0][1]), 0.5 * (m[2][0] + m[0][2]), m[1][1],
        0.5 * (m[2][1] + m[1][2]), m[2][2]);
}

fn meas_noise() -> mat2x2<f32> {
    return mat2x2<f32>(vec2<f32>(params.sigma_r * params.sigma_r, 0.0),
        vec2<f32>(0.0, params.sigma_b * params.sigma_b));
}

@compute @workgroup_size(64)
fn predict(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * 64u;
    if t >= params.particles {
        return;
    }
    let veh = vehicle();
    let p0 = poses[t];
    var pose = vec3<f32>(p0.x, p0.y, p0.theta);
    var cov = sym3(p0.cov);
    let q = vec2<f32>(params.sigma_u1 * params.sigma_u1, params.sigma_u2 * params.sigma_u2);
    for (var i = 0u; i < params.n_controls; i++) {
        let c = controls[i];
        var u = vec2<f32>(c.u1, c.u2);
        if params.algo == 1u {
            let n = normals4(t, params.first_control + i);
            u = u + vec2<f32>(params.sigma_u1 * n.x, params.sigma_u2 * n.y);
        }
        let st = motion_step(veh, pose, u, c.dt);
        pose = st.pose;
        if params.algo == 2u {
            let gq = mat2x3<f32>(st.g[0] * q.x, st.g[1] * q.y);
            cov = st.f * cov * transpose(st.f) + gq * transpose(st.g);
        }
    }
    var out = p0;
    out.x = pose.x;
    out.y = pose.y;
    out.theta = pose.z;
    out.cov = unsym3(cov);
    poses[t] = out;
}

// The candidate's current estimate: its slot, or the result of an earlier observation of this
// scan that updated the same landmark.
fn current(t: u32, o: u32, k: u32) -> SlamLandmark {
    var c = candidates[(t * params.n_obs + o) * params.max_cand + k];
    for (var o1 = 0u; o1 < o; o1++) {
        let a = assoc[t * params.n_obs + o1];
        if a.id == c.id {
            c.x = a.x;
            c.y = a.y;
            c.cxx = a.cxx;
            c.cxy = a.cxy;
            c.cyy = a.cyy;
        }
    }
    return c;
}

fn lm_cov(c: SlamLandmark) -> mat2x2<f32> {
    return mat2x2<f32>(vec2<f32>(c.cxx, c.cxy), vec2<f32>(c.cxy, c.cyy));
}

// EKF update of landmark c by observation z from pose; `ok` false leaves it unchanged.
fn update_landmark(t: u32, o: u32, c: SlamLandmark, z: vec2<f32>, pose: vec3<f32>, loglik: f32, slot: u32) {
    var a = SlamAssoc(c.id, slot, loglik, c.x, c.y, c.cxx, c.cxy, c.cyy);
    let rb = range_bearing(pose, vec2<f32>(c.x, c.y));
    let sigma = lm_cov(c);
    let s = rb.hm * sigma * transpose(rb.hm) + meas_noise();
    let inv = inverse2(s);
    if rb.ok && inv.ok {
        let k = sigma * transpose(rb.hm) * inv.inv;
        let m = vec2<f32>(c.x, c.y) + k * innovation(z, rb.z);
        let p = sigma - k * s * transpose(k);
        a.x = m.x;
        a.y = m.y;
        a.cxx = p[0][0];
        a.cxy = 0.5 * (p[0][1] + p[1][0]);
        a.cyy = p[1][1];
    }
    assoc[t * params.n_obs + o] = a;
}

fn new_landmark(t: u32, o: u32, z: vec2<f32>, pose: vec3<f32>) {
    let inv = inverse_range_bearing(pose, z);
    let p = inv.g * meas_noise() * transpose(inv.g);
    assoc[t * params.n_obs + o] = SlamAssoc(NEW_LANDMARK, EMPTY_SLOT, params.new_loglik, inv.m.x, inv.m.y,
        p[0][0], 0.5 * (p[0][1] + p[1][0]), p[1][1]);
}

struct Best {
    k: u32,
    ll: f32,
}

// The maximum-likelihood candidate of observation o at pose x with pose covariance cov (zero
// for FastSLAM 1.0); k is EMPTY_SLOT when no candidate scores or the best is below new_loglik.
fn best_candidate(t: u32, o: u32, x: vec3<f32>, cov: mat3x3<f32>) -> Best {
    let z = obs_z(o);
    var best = Best(EMPTY_SLOT, NEG_BIG_SLAM);
    var best_log_det = 0.0;
    for (var k = 0u; k < params.max_cand; k++) {
        let c = current(t, o, k);
        if c.id == EMPTY_SLOT || taken(t, o, c.id) {
            continue;
        }
        let rb = range_bearing(x, vec2<f32>(c.x, c.y));
        let s = rb.hx * cov * transpose(rb.hx) + rb.hm * lm_cov(c) * transpose(rb.hm) + meas_noise();
        let inv = inverse2(s);
        if !(rb.ok && inv.ok) {
            continue;
        }
        let ll = gauss_loglik2(innovation(z, rb.z), inv.inv, inv.log_det);
        if ll > best.ll {
            best = Best(k, ll);
            best_log_det = inv.log_det;
        }
    }
    // New when the best candidate's density, as it would be with the measurement noise alone
    // as the innovation covariance, is below the threshold (the twin explains why).
    let r = params.sigma_r * params.sigma_r * params.sigma_b * params.sigma_b;
    if best.k == EMPTY_SLOT || best.ll + 0.5 * (best_log_det - log(r)) < params.new_loglik {
        best.k = EMPTY_SLOT;
    }
    return best;
}

// Whether an earlier observation of this scan took landmark `id` (two detections of one sweep
// are two objects).
fn taken(t: u32, o: u32, id: u32) -> bool {
    for (var o1 = 0u; o1 < o; o1++) {
        if assoc[t * params.n_obs + o1].id == id {
            return true;
        }
    }
    return false;
}

fn obs_z(o: u32) -> vec2<f32> {
    let ob = observations[o];
    return vec2<f32>(ob.range, ob.bearing);
}

// FastSLAM 1.0: the pose is already sampled; associate each observation by likelihood.
fn observe_1(t: u32) {
    let p = poses[t];
    let pose = vec3<f32>(p.x, p.y, p.theta);
    var dlw = 0.0;
    for (var o = 0u; o < params.n_obs; o++) {
        let z = obs_z(o);
        let best = best_candidate(t, o, pose, mat3x3<f32>());
        if best.k == EMPTY_SLOT {
            new_landmark(t, o, z, pose);
            dlw = dlw + params.new_weight;
        } else {
            update_landmark(t, o, current(t, o, best.k), z, pose, best.ll, best.k);
            dlw = dlw + best.ll;
        }
    }
    dlogw[t] = dlw;
}

// FastSLAM 2.0: fold the associated observations into the Gaussian pose proposal, sample the
// pose, then update the landmarks at the sampled pose.
fn observe_2(t: u32) {
    let p = poses[t];
    var mu = vec3<f32>(p.x, p.y, p.theta);
    var cov = sym3(p.cov);
    var dlw = 0.0;
    for (var o = 0u; o < params.n_obs; o++) {
        let z = obs_z(o);
        let best = best_candidate(t, o, mu, cov);
        if best.k == EMPTY_SLOT {
            assoc[t * params.n_obs + o] = SlamAssoc(NEW_LANDMARK, EMPTY_SLOT, params.new_loglik, 0.0, 0.0, 0.0, 0.0, 0.0);
            dlw = dlw + params.new_weight;
            continue;
        }
        let c = current(t, o, best.k);
        let rb = range_bearing(mu, vec2<f32>(c.x, c.y));
        let s = rb.hx * cov * transpose(rb.hx) + rb.hm * lm_cov(c) * transpose(rb.hm) + meas_noise();
        let inv = inverse2(s);
        let k = cov * transpose(rb.hx) * inv.inv;
        mu = mu + k * innovation(z, rb.z);
        mu.z = wrap_angle(mu.z);
        cov = sym3(unsym3(cov - k * s * transpose(k)));
        // Keep the candidate's own estimate for the landmark pass; it is updated there.
        assoc[t * params.n_obs + o] = SlamAssoc(c.id, best.k, best.ll, c.x, c.y, c.cxx, c.cxy, c.cyy);
        dlw = dlw + best.ll;
    }
    // Sample from N(mu, cov) through a guarded Cholesky factor (directions without variance
    // stay at the mean).
    let n = normals4(t, SAMPLE_DRAW);
    let l00 = sqrt(max(cov[0][0], 0.0));
    var l10 = 0.0;
    var l20 = 0.0;
    if l00 > 1e-9 {
        l10 = cov[0][1] / l00;
        l20 = cov[0][2] / l00;
    }
    let l11 = sqrt(max(cov[1][1] - l10 * l10, 0.0));
    var l21 = 0.0;
    if l11 > 1e-9 {
        l21 = (cov[1][2] - l20 * l10) / l11;
    }
    let l22 = sqrt(max(cov[2][2] - l20 * l20 - l21 * l21, 0.0));
    let x = vec3<f32>(mu.x + l00 * n.x, mu.y + l10 * n.x + l11 * n.y,
        wrap_angle(mu.z + l20 * n.x + l21 * n.y + l22 * n.z));
    for (var o = 0u; o < params.n_obs; o++) {
        let a = assoc[t * params.n_obs + o];
        if a.id == NEW_LANDMARK {
            new_landmark(t, o, obs_z(o), x);
        } else {
            update_landmark(t, o, current(t, o, a.slot), obs_z(o), x, a.loglik, a.slot);
        }
    }
    var out = p;
    out.x = x.x;
    out.y = x.y;
    out.theta = x.z;
    out.cov = array<f32, 6>(0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    poses[t] = out;
    dlogw[t] = dlw;
}

@compute @workgroup_size(64)
fn observe(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * 64u;
    if t >= params.particles {
        return;
    }
    if params.algo == 1u {
        observe_1(t);
    } else {
        observe_2(t);
    }
}

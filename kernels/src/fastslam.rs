//! FastSLAM 1.0 / 2.0 per-particle steps: the CPU twin of `wgsl/fastslam.wgsl`, the same f32
//! arithmetic in the same order through the generic models of [`crate::slam_model`].
//!
//! Tolerance: random draws are bit-identical (Philox, integer Box-Muller); the float steps
//! differ between CPU and GPU only by `sin`/`cos`/`tan`/`atan2`/`log`/`sqrt` rounding and
//! fused multiply-adds, a few ulps per step (poses agree to ~1e-5 m after one scan). Association
//! decisions are equal unless two candidates' log-likelihoods tie within ~1e-4.

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

use crate::philox;
use crate::slam_model::{
    Ackermann, MODEL_VELOCITY, Motion, gauss_loglik2, innovation, inverse_range_bearing, inverse2, motion_step,
    range_bearing, wrap,
};

/// Candidate slot without a landmark.
pub const EMPTY_SLOT: u32 = 0xFFFF_FFFF;
/// `SlamAssoc::id` of an observation that starts a new landmark.
pub const NEW_LANDMARK: u32 = 0xFFFF_FFFE;
/// Philox draw index of FastSLAM 2.0's pose sample (controls use 0..n_controls).
pub const SAMPLE_DRAW: u32 = 0x8000_0000;
/// Controls one `predict` dispatch runs through. Longer runs are split: on lavapipe (Mesa 22.3)
/// a thread looping over more than about 530 controls with Philox draws silently stopped
/// advancing (found by `tests/slam.rs`'s long-run check, cause not diagnosed).
pub const MAX_CONTROLS_PER_DISPATCH: usize = 64;
const NEG_BIG: f32 = -3.0e38;

/// WGSL `SlamParams`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SlamParams {
    pub particles: u32,
    pub first_particle: u32,
    pub n_controls: u32,
    pub n_obs: u32,
    pub max_cand: u32,
    pub model: u32,
    /// 1: FastSLAM 1.0, 2: FastSLAM 2.0.
    pub algo: u32,
    /// Index of the first control of this dispatch within the scan (its Philox draw index).
    pub first_control: u32,
    pub veh_l: f32,
    pub veh_h: f32,
    pub veh_a: f32,
    pub veh_b: f32,
    pub sigma_u1: f32,
    pub sigma_u2: f32,
    pub sigma_r: f32,
    pub sigma_b: f32,
    pub new_loglik: f32,
    /// Log-weight factor of an observation that starts a new landmark.
    pub new_weight: f32,
    pub pad2: u32,
    pub pad3: u32,
    pub key_lo: u32,
    pub key_hi: u32,
    pub counter_lo: u32,
    pub counter_hi: u32,
}

/// WGSL `SlamPose`: a particle's pose and (FastSLAM 2.0, between the two entry points) its
/// proposal covariance xx, xy, xt, yy, yt, tt.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SlamPose {
    pub x: f32,
    pub y: f32,
    pub theta: f32,
    pub pad0: f32,
    pub cov: [f32; 6],
    pub pad1: f32,
    pub pad2: f32,
}

/// WGSL `SlamControl`: controls applied for `dt` seconds.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SlamControl {
    pub u1: f32,
    pub u2: f32,
    pub dt: f32,
    pub pad0: f32,
}

/// WGSL `SlamObs`: range and bearing relative to the heading.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SlamObs {
    pub range: f32,
    pub bearing: f32,
    pub pad0: f32,
    pub pad1: f32,
}

/// WGSL `SlamLandmark`: a candidate landmark's mean and covariance, `id` [`EMPTY_SLOT`] when
/// the slot is unused.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct SlamLandmark {
    pub x: f32,
    pub y: f32,
    pub cxx: f32,
    pub cxy: f32,
    pub cyy: f32,
    pub id: u32,
    pub pad0: u32,
    pub pad1: u32,
}

impl Default for SlamLandmark {
    fn default() -> Self {
        SlamLandmark::EMPTY
    }
}

impl SlamLandmark {
    pub const EMPTY: SlamLandmark =
        SlamLandmark { x: 0.0, y: 0.0, cxx: 0.0, cxy: 0.0, cyy: 0.0, id: EMPTY_SLOT, pad0: 0, pad1: 0 };
}

/// WGSL `SlamAssoc`: the decision for one (particle, observation): the landmark id updated (or
/// [`NEW_LANDMARK`]), its candidate slot, the log-likelihood, and the landmark's new estimate.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SlamAssoc {
    pub id: u32,
    pub slot: u32,
    pub loglik: f32,
    pub x: f32,
    pub y: f32,
    pub cxx: f32,
    pub cxy: f32,
    pub cyy: f32,
}

type M<const R: usize, const C: usize> = [[f32; C]; R];

fn mm<const R: usize, const K: usize, const C: usize>(a: M<R, K>, b: M<K, C>) -> M<R, C> {
    let mut out = [[0f32; C]; R];
    for i in 0..R {
        for j in 0..C {
            out[i][j] = (0..K).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

fn tr<const R: usize, const C: usize>(a: M<R, C>) -> M<C, R> {
    let mut out = [[0f32; R]; C];
    for i in 0..R {
        for j in 0..C {
            out[j][i] = a[i][j];
        }
    }
    out
}

fn add<const R: usize, const C: usize>(a: M<R, C>, b: M<R, C>) -> M<R, C> {
    let mut out = a;
    for i in 0..R {
        for j in 0..C {
            out[i][j] += b[i][j];
        }
    }
    out
}

fn sub<const R: usize, const C: usize>(a: M<R, C>, b: M<R, C>) -> M<R, C> {
    let mut out = a;
    for i in 0..R {
        for j in 0..C {
            out[i][j] -= b[i][j];
        }
    }
    out
}

fn mv<const R: usize, const C: usize>(a: M<R, C>, v: [f32; C]) -> [f32; R] {
    let mut out = [0f32; R];
    for i in 0..R {
        out[i] = (0..C).map(|k| a[i][k] * v[k]).sum();
    }
    out
}

fn sym3(c: [f32; 6]) -> M<3, 3> {
    [[c[0], c[1], c[2]], [c[1], c[3], c[4]], [c[2], c[4], c[5]]]
}

fn unsym3(m: M<3, 3>) -> [f32; 6] {
    [m[0][0], 0.5 * (m[0][1] + m[1][0]), 0.5 * (m[0][2] + m[2][0]), m[1][1], 0.5 * (m[1][2] + m[2][1]), m[2][2]]
}

fn sym_of(s: M<2, 2>) -> [f32; 3] {
    [s[0][0], s[0][1], s[1][1]]
}

fn full2(s: [f32; 3]) -> M<2, 2> {
    [[s[0], s[1]], [s[1], s[2]]]
}

fn motion(p: &SlamParams) -> Motion<f32> {
    if p.model == MODEL_VELOCITY {
        Motion::Velocity
    } else {
        Motion::Ackermann(Ackermann { l: p.veh_l, h: p.veh_h, a: p.veh_a, b: p.veh_b })
    }
}

fn meas_noise(p: &SlamParams) -> M<2, 2> {
    [[p.sigma_r * p.sigma_r, 0.0], [0.0, p.sigma_b * p.sigma_b]]
}

/// `ln det R` of the measurement noise.
fn log_det_r(p: &SlamParams) -> f32 {
    (p.sigma_r * p.sigma_r * p.sigma_b * p.sigma_b).ln()
}

fn normals4(p: &SlamParams, t: u32, index: u32) -> [f32; 4] {
    let w = philox::draw([p.key_lo, p.key_hi], p.first_particle + t, [p.counter_lo, p.counter_hi], index);
    let a = philox::box_muller(w[0], w[1]);
    let b = philox::box_muller(w[2], w[3]);
    [a[0], a[1], b[0], b[1]]
}

/// One particle of `predict`.
pub fn predict_particle(p: &SlamParams, t: u32, controls: &[SlamControl], pose: &mut SlamPose) {
    let m = motion(p);
    let mut x = [pose.x, pose.y, pose.theta];
    let mut cov = sym3(pose.cov);
    let q = [p.sigma_u1 * p.sigma_u1, p.sigma_u2 * p.sigma_u2];
    for (i, c) in controls.iter().enumerate().take(p.n_controls as usize) {
        let mut u = [c.u1, c.u2];
        if p.algo == 1 {
            let n = normals4(p, t, p.first_control + i as u32);
            u = [u[0] + p.sigma_u1 * n[0], u[1] + p.sigma_u2 * n[1]];
        }
        let (nx, f, g) = motion_step(&m, x, u, c.dt);
        x = nx;
        if p.algo == 2 {
            let gq = g.map(|r| [r[0] * q[0], r[1] * q[1]]);
            cov = add(mm(mm(f, cov), tr(f)), mm(gq, tr(g)));
        }
    }
    *pose = SlamPose { x: x[0], y: x[1], theta: x[2], cov: unsym3(cov), ..*pose };
}

/// Twin of `predict`: every particle through the scan's controls.
pub fn predict_cpu(p: &SlamParams, controls: &[SlamControl], poses: &mut [SlamPose]) {
    poses[..p.particles as usize]
        .par_iter_mut()
        .enumerate()
        .for_each(|(t, pose)| predict_particle(p, t as u32, controls, pose));
}

/// A particle's view of the observe inputs and outputs.
struct ParticleObs<'a> {
    p: &'a SlamParams,
    obs: &'a [SlamObs],
    cands: &'a [SlamLandmark],
    assoc: &'a mut [SlamAssoc],
}

impl ParticleObs<'_> {
    fn current(&self, o: usize, k: usize) -> SlamLandmark {
        let mut c = self.cands[o * self.p.max_cand as usize + k];
        for a in &self.assoc[..o] {
            if a.id == c.id {
                (c.x, c.y, c.cxx, c.cxy, c.cyy) = (a.x, a.y, a.cxx, a.cxy, a.cyy);
            }
        }
        c
    }

    fn z(&self, o: usize) -> [f32; 2] {
        [self.obs[o].range, self.obs[o].bearing]
    }

    fn update_landmark(&mut self, o: usize, c: SlamLandmark, z: [f32; 2], pose: [f32; 3], loglik: f32, slot: u32) {
        let mut a = SlamAssoc { id: c.id, slot, loglik, x: c.x, y: c.y, cxx: c.cxx, cxy: c.cxy, cyy: c.cyy };
        let sigma = full2([c.cxx, c.cxy, c.cyy]);
        if let Some((h, _, hm)) = range_bearing(pose, [c.x, c.y]) {
            let s = add(mm(mm(hm, sigma), tr(hm)), meas_noise(self.p));
            if let Some((inv, _)) = inverse2(sym_of(s)) {
                let k = mm(mm(sigma, tr(hm)), full2(inv));
                let d = mv(k, innovation(z, h));
                let pm = sub(sigma, mm(mm(k, s), tr(k)));
                (a.x, a.y) = (c.x + d[0], c.y + d[1]);
                (a.cxx, a.cxy, a.cyy) = (pm[0][0], 0.5 * (pm[0][1] + pm[1][0]), pm[1][1]);
            }
        }
        self.assoc[o] = a;
    }

    fn new_landmark(&mut self, o: usize, z: [f32; 2], pose: [f32; 3]) {
        let (m, g) = inverse_range_bearing(pose, z);
        let pm = mm(mm(g, meas_noise(self.p)), tr(g));
        self.assoc[o] = SlamAssoc {
            id: NEW_LANDMARK,
            slot: EMPTY_SLOT,
            loglik: self.p.new_loglik,
            x: m[0],
            y: m[1],
            cxx: pm[0][0],
            cxy: 0.5 * (pm[0][1] + pm[1][0]),
            cyy: pm[1][1],
        };
    }

    /// The maximum-likelihood candidate of observation o at pose `x` with pose covariance
    /// `cov` (zero for FastSLAM 1.0), or `None` when none scores or the best is below the
    /// new-landmark threshold.
    fn best(&self, o: usize, x: [f32; 3], cov: M<3, 3>) -> Option<(usize, f32)> {
        let z = self.z(o);
        let mut best = (EMPTY_SLOT as usize, NEG_BIG, 0f32);
        for k in 0..self.p.max_cand as usize {
            let c = self.current(o, k);
            // Two detections of one sweep are two objects: a landmark an earlier observation of
            // this scan took is not a candidate again.
            if c.id == EMPTY_SLOT || self.assoc[..o].iter().any(|a| a.id == c.id) {
                continue;
            }
            let Some((h, hx, hm)) = range_bearing(x, [c.x, c.y]) else { continue };
            let s =
                add(add(mm(mm(hx, cov), tr(hx)), mm(mm(hm, full2([c.cxx, c.cxy, c.cyy])), tr(hm))), meas_noise(self.p));
            let Some((inv, log_det)) = inverse2(sym_of(s)) else { continue };
            let ll = gauss_loglik2(innovation(z, h), inv, log_det);
            if ll > best.1 {
                best = (k, ll, log_det);
            }
        }
        // "New landmark" when the best candidate is too far in Mahalanobis terms: its density
        // as it would be were the innovation covariance only the measurement noise. On the raw
        // density a large pose or landmark covariance (FastSLAM 2.0 after a stretch without
        // detections, a fresh landmark) lowered every candidate below the threshold, so known
        // landmarks were mapped again and loops did not close.
        let scaled = best.1 + 0.5 * (best.2 - log_det_r(self.p));
        (best.0 != EMPTY_SLOT as usize && scaled >= self.p.new_loglik).then_some((best.0, best.1))
    }
}

fn observe_1(v: &mut ParticleObs<'_>, pose: &mut SlamPose) -> f32 {
    let x = [pose.x, pose.y, pose.theta];
    let mut dlw = 0f32;
    for o in 0..v.p.n_obs as usize {
        let z = v.z(o);
        match v.best(o, x, [[0.0; 3]; 3]) {
            None => {
                v.new_landmark(o, z, x);
                dlw += v.p.new_weight;
            }
            Some((k, ll)) => {
                v.update_landmark(o, v.current(o, k), z, x, ll, k as u32);
                dlw += ll;
            }
        }
    }
    dlw
}

fn observe_2(v: &mut ParticleObs<'_>, t: u32, pose: &mut SlamPose) -> f32 {
    let mut mu = [pose.x, pose.y, pose.theta];
    let mut cov = sym3(pose.cov);
    let mut dlw = 0f32;
    for o in 0..v.p.n_obs as usize {
        let z = v.z(o);
        let Some((k, ll)) = v.best(o, mu, cov) else {
            v.assoc[o] =
                SlamAssoc { id: NEW_LANDMARK, slot: EMPTY_SLOT, loglik: v.p.new_loglik, ..SlamAssoc::default() };
            dlw += v.p.new_weight;
            continue;
        };
        let c = v.current(o, k);
        let (h, hx, hm) = range_bearing(mu, [c.x, c.y]).expect("scored above");
        let s = add(add(mm(mm(hx, cov), tr(hx)), mm(mm(hm, full2([c.cxx, c.cxy, c.cyy])), tr(hm))), meas_noise(v.p));
        let (inv, _) = inverse2(sym_of(s)).expect("scored above");
        let gain = mm(mm(cov, tr(hx)), full2(inv));
        let d = mv(gain, innovation(z, h));
        mu = [mu[0] + d[0], mu[1] + d[1], wrap(mu[2] + d[2])];
        cov = sym3(unsym3(sub(cov, mm(mm(gain, s), tr(gain)))));
        v.assoc[o] =
            SlamAssoc { id: c.id, slot: k as u32, loglik: ll, x: c.x, y: c.y, cxx: c.cxx, cxy: c.cxy, cyy: c.cyy };
        dlw += ll;
    }
    let n = normals4(v.p, t, SAMPLE_DRAW);
    let l00 = cov[0][0].max(0.0).sqrt();
    let (l10, l20) = if l00 > 1e-9 { (cov[1][0] / l00, cov[2][0] / l00) } else { (0.0, 0.0) };
    let l11 = (cov[1][1] - l10 * l10).max(0.0).sqrt();
    let l21 = if l11 > 1e-9 { (cov[2][1] - l20 * l10) / l11 } else { 0.0 };
    let l22 = (cov[2][2] - l20 * l20 - l21 * l21).max(0.0).sqrt();
    let x = [mu[0] + l00 * n[0], mu[1] + l10 * n[0] + l11 * n[1], wrap(mu[2] + l20 * n[0] + l21 * n[1] + l22 * n[2])];
    for o in 0..v.p.n_obs as usize {
        let a = v.assoc[o];
        if a.id == NEW_LANDMARK {
            v.new_landmark(o, v.z(o), x);
        } else {
            v.update_landmark(o, v.current(o, a.slot as usize), v.z(o), x, a.loglik, a.slot);
        }
    }
    *pose = SlamPose { x: x[0], y: x[1], theta: x[2], cov: [0.0; 6], ..*pose };
    dlw
}

/// One particle of `observe`; returns its log-weight increment.
pub fn observe_particle(
    p: &SlamParams,
    t: u32,
    obs: &[SlamObs],
    cands: &[SlamLandmark],
    pose: &mut SlamPose,
    assoc: &mut [SlamAssoc],
) -> f32 {
    let mut v = ParticleObs { p, obs, cands, assoc };
    if p.algo == 1 { observe_1(&mut v, pose) } else { observe_2(&mut v, t, pose) }
}

/// Twin of `observe`: `cands` holds n_obs * max_cand slots per particle, `assoc` n_obs per
/// particle.
pub fn observe_cpu(
    p: &SlamParams,
    obs: &[SlamObs],
    cands: &[SlamLandmark],
    poses: &mut [SlamPose],
    assoc: &mut [SlamAssoc],
    dlogw: &mut [f32],
) {
    let (no, k) = (p.n_obs as usize, p.max_cand as usize);
    let np = p.particles as usize;
    poses[..np]
        .par_iter_mut()
        .zip(dlogw[..np].par_iter_mut())
        .zip(assoc.par_chunks_mut(no.max(1)).take(np))
        .enumerate()
        .for_each(|(t, ((pose, dw), a))| {
            *dw = observe_particle(p, t as u32, obs, &cands[t * no * k..(t + 1) * no * k], pose, a);
        });
}

//! FastSLAM 1.0 and 2.0 (Montemerlo, Thrun, Koller, Wegbreit 2002, 2003) with unknown data
//! association decided per particle, landmark existence counting, and resampling when the
//! effective sample size falls below a threshold.
//!
//! Per scan: the `predict` kernel moves every particle through the scan's controls; the host
//! gathers each particle's gated candidates (the `max_candidates` nearest landmarks within
//! `gate_radius` of each observation projected from the particle's pose, from its persistent
//! map); the `observe` kernel scores, associates and updates; the host writes the results back
//! into the maps, counts existence and resamples with the foundation's kernels.

use std::sync::Arc;

use bel_kernels::fastslam::{NEW_LANDMARK, SlamAssoc, SlamControl, SlamLandmark, SlamObs, SlamParams, SlamPose};
use bel_kernels::philox;
use bel_kernels::slam_model::{MODEL_ACKERMANN, MODEL_VELOCITY, Motion};
use rayon::prelude::*;

use super::data::Observation;
use super::filter::{Existence, LandmarkEstimate, Setup, SlamFilter};
use super::map::{Key, Landmark, LandmarkMap};
use crate::ops::Scheme;
use crate::runtime::{Engine, Result, invalid, limits};

/// FastSLAM 1.0 (pose sampled from the motion model) or 2.0 (pose sampled from a proposal that
/// includes the scan's observations).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Version {
    One,
    Two,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FastSlamConfig {
    pub version: Version,
    pub particles: usize,
    pub seed: u64,
    /// Candidate landmarks scored per observation.
    pub max_candidates: usize,
    /// Radius (m) around an observation's projected point within which landmarks are candidates.
    pub gate_radius: f64,
    /// An observation whose best candidate, scored as its density were the innovation
    /// covariance only the measurement noise, is below this starts a new landmark.
    pub new_landmark_loglik: f64,
    /// The log-weight factor such an observation contributes: the log density of an
    /// observation of a landmark not yet mapped.
    pub new_landmark_weight: f64,
    /// Resample when the effective sample size falls below this fraction of the particles.
    pub resample_below: f64,
    /// Factor on the measurement noise std. FastSLAM 1.0 samples poses from the motion model
    /// alone, so each particle's innovation covariance lacks the pose uncertainty that the
    /// observation would have reduced; inflating R is the usual remedy ([`Self::for_version`]
    /// uses 1.2 for 1.0, measured on Victoria Park, and 1.0 for 2.0).
    pub measurement_inflation: f64,
    /// The power on each scan's likelihood in the weights; `None` is the default of
    /// [`Self::power`].
    pub likelihood_power: Option<f64>,
    pub existence: Existence,
}

impl Default for FastSlamConfig {
    fn default() -> Self {
        FastSlamConfig {
            version: Version::Two,
            particles: 100,
            seed: 1,
            max_candidates: 8,
            gate_radius: 6.0,
            new_landmark_loglik: -9.0,
            new_landmark_weight: -9.0,
            resample_below: 0.5,
            measurement_inflation: 1.0,
            likelihood_power: None,
            existence: Existence::default(),
        }
    }
}

impl FastSlamConfig {
    /// The defaults for `version`. FastSLAM 1.0 inflates the measurement noise by 1.2 and
    /// resamples below an ESS of 30%: on Victoria Park with 100 particles that gives 1.6-1.9 m
    /// RMS against GPS over seeds 1-3, against 3.4-5.5 m with 2.0's settings.
    pub fn for_version(version: Version) -> FastSlamConfig {
        match version {
            Version::One => {
                FastSlamConfig { version, measurement_inflation: 1.2, resample_below: 0.3, ..FastSlamConfig::default() }
            }
            Version::Two => FastSlamConfig { version, ..FastSlamConfig::default() },
        }
    }

    /// The likelihood power in force on `setup`'s data: [`Self::likelihood_power`] when set;
    /// else the data set's ([`Setup::likelihood_power`]) for FastSLAM 2.0, and 1 for FastSLAM
    /// 1.0. FastSLAM 1.0's proposal is the motion model, so its weights do all the work of
    /// holding the particles to the map: on Victoria Park with 10 particles and the data set's
    /// power of 0.1 it lost the track (13.7 m mean RMS over seeds 1-8, 2.37 m untempered), and
    /// with 100 it gained little (2.11 against 2.26 m).
    pub fn power(&self, setup: &Setup) -> f64 {
        self.likelihood_power.unwrap_or(match self.version {
            Version::One => 1.0,
            Version::Two => setup.likelihood_power,
        })
    }
}

/// A particle's history, shared between descendants after resampling.
struct PathNode {
    t: f64,
    pose: [f32; 3],
    prev: Option<Arc<PathNode>>,
}

#[derive(Clone)]
struct Particle {
    pose: SlamPose,
    map: LandmarkMap,
    path: Option<Arc<PathNode>>,
}

#[derive(Clone)]
pub struct FastSlam {
    engine: Engine,
    setup: Setup,
    cfg: FastSlamConfig,
    params: SlamParams,
    particles: Vec<Particle>,
    logw: Vec<f32>,
    controls: Vec<SlamControl>,
    scans: u64,
    resamples: u64,
    digest: u64,
}

fn to_f32(v: [f64; 3]) -> [f32; 3] {
    v.map(|x| x as f32)
}

impl FastSlam {
    pub fn new(engine: Engine, setup: Setup, cfg: FastSlamConfig) -> Result<FastSlam> {
        if cfg.particles == 0 {
            return Err(invalid("FastSLAM needs at least one particle"));
        }
        limits::PARTICLES.check_usize(cfg.particles, "FastSLAM")?;
        if cfg.particles > u32::MAX as usize / 2 {
            return Err(invalid(format!("FastSLAM indexes particles in 31 bits: {} are too many", cfg.particles)));
        }
        let power = cfg.power(&setup);
        if !(power > 0.0 && power <= 1.0) {
            return Err(invalid(format!("FastSLAM's likelihood power is a number in (0, 1], got {power}")));
        }
        if !cfg.measurement_inflation.is_finite() || cfg.measurement_inflation <= 0.0 {
            return Err(invalid("FastSLAM's measurement_inflation must be positive"));
        }
        if !(0.0..=1.0).contains(&cfg.resample_below) {
            return Err(invalid(format!(
                "FastSLAM's resample_below is a fraction of the particles in [0, 1], got {}",
                cfg.resample_below
            )));
        }
        if cfg.max_candidates == 0
            || !cfg.gate_radius.is_finite()
            || cfg.gate_radius <= 0.0
            || !cfg.new_landmark_loglik.is_finite()
            || !cfg.new_landmark_weight.is_finite()
        {
            return Err(invalid(
                "FastSLAM needs max_candidates >= 1, gate_radius > 0 and a finite new-landmark threshold",
            ));
        }
        let (model, veh) = match setup.motion {
            Motion::Ackermann(a) => (MODEL_ACKERMANN, [a.l, a.h, a.a, a.b].map(|v| v as f32)),
            Motion::Velocity => (MODEL_VELOCITY, [1.0; 4]),
        };
        let [key_lo, key_hi] = philox::key(cfg.seed);
        let params = SlamParams {
            particles: cfg.particles as u32,
            max_cand: cfg.max_candidates as u32,
            model,
            algo: if cfg.version == Version::One { 1 } else { 2 },
            veh_l: veh[0],
            veh_h: veh[1],
            veh_a: veh[2],
            veh_b: veh[3],
            sigma_u1: setup.control_noise[0] as f32,
            sigma_u2: setup.control_noise[1] as f32,
            sigma_r: (setup.measurement_noise[0] * cfg.measurement_inflation) as f32,
            sigma_b: (setup.measurement_noise[1] * cfg.measurement_inflation) as f32,
            new_loglik: cfg.new_landmark_loglik as f32,
            new_weight: cfg.new_landmark_weight as f32,
            key_lo,
            key_hi,
            ..SlamParams::default()
        };
        let [x, y, theta] = to_f32(setup.start_pose);
        let p = Particle {
            pose: SlamPose { x, y, theta, ..SlamPose::default() },
            map: LandmarkMap::new(cfg.gate_radius as f32),
            path: None,
        };
        Ok(FastSlam {
            engine,
            setup,
            cfg,
            params,
            particles: vec![p; cfg.particles],
            logw: vec![0.0; cfg.particles],
            controls: Vec::new(),
            scans: 0,
            resamples: 0,
            digest: 0xcbf2_9ce4_8422_2325,
        })
    }

    /// Starts every particle from the same known landmarks (localisation against a prior map,
    /// and benchmarks that need a large map without mapping it first). The particles share one
    /// map until their updates diverge.
    pub fn seed_map(&mut self, landmarks: &[LandmarkEstimate]) {
        let mut map = self.particles[0].map.clone();
        for l in landmarks {
            map.insert_new(l.xy[0] as f32, l.xy[1] as f32, l.cov.map(|v| v as f32), self.cfg.existence.cap);
        }
        for p in &mut self.particles {
            p.map = map.clone();
        }
    }

    pub fn resamples(&self) -> u64 {
        self.resamples
    }

    /// An FNV-1a digest of every association decision so far (landmark id and candidate slot
    /// of each particle's observations) and of every resampling's ancestors: two runs made the
    /// same decisions exactly when their digests agree.
    pub fn decision_digest(&self) -> u64 {
        self.digest
    }

    fn fold_digest(&mut self, words: impl Iterator<Item = u32>) {
        for w in words {
            self.digest = (self.digest ^ u64::from(w)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    fn best_index(&self) -> usize {
        (0..self.logw.len()).max_by(|&a, &b| self.logw[a].total_cmp(&self.logw[b])).unwrap_or(0)
    }

    /// Landmark count of the best particle.
    pub fn landmark_count(&self) -> usize {
        self.particles[self.best_index()].map.len()
    }

    /// The candidate slots of every (particle, observation) and the map keys behind them.
    fn gather(&self, obs: &[SlamObs]) -> (Vec<SlamLandmark>, Vec<Key>) {
        let k = self.cfg.max_candidates;
        let per = obs.len() * k;
        let r = self.cfg.gate_radius as f32;
        let mut cands = vec![SlamLandmark::EMPTY; self.particles.len() * per];
        let mut keys = vec![(0, 0, 0); self.particles.len() * per];
        cands.par_chunks_mut(per.max(1)).zip(keys.par_chunks_mut(per.max(1))).zip(&self.particles).for_each(
            |((c, kk), p)| {
                for (o, ob) in obs.iter().enumerate() {
                    let a = p.pose.theta + ob.bearing;
                    let (qx, qy) = (p.pose.x + ob.range * a.cos(), p.pose.y + ob.range * a.sin());
                    let mut near: Vec<(f32, Key, SlamLandmark)> = p
                        .map
                        .near(qx, qy, r)
                        .map(|(key, l)| {
                            let d = (l.x - qx).powi(2) + (l.y - qy).powi(2);
                            let s = SlamLandmark {
                                x: l.x,
                                y: l.y,
                                cxx: l.cov[0],
                                cxy: l.cov[1],
                                cyy: l.cov[2],
                                id: l.id,
                                pad0: 0,
                                pad1: 0,
                            };
                            (d, key, s)
                        })
                        .collect();
                    near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                    for (slot, (_, key, s)) in near.into_iter().take(k).enumerate() {
                        c[o * k + slot] = s;
                        kk[o * k + slot] = key;
                    }
                }
            },
        );
        (cands, keys)
    }

    /// Writes the kernel's decisions into the maps and counts existence.
    fn apply(&mut self, t: f64, obs: &[SlamObs], assoc: &[SlamAssoc], keys: &[Key]) {
        let (no, k) = (obs.len(), self.cfg.max_candidates);
        let ex = self.cfg.existence;
        let setup = self.setup;
        self.particles.par_iter_mut().enumerate().for_each(|(i, p)| {
            // (id, current key) of every landmark this scan touched: a landmark updated twice
            // in one scan is found under the key of its first update.
            let mut touched: Vec<(u32, Key)> = Vec::with_capacity(no);
            for (o, a) in assoc[i * no..(i + 1) * no].iter().enumerate() {
                let cov = [a.cxx, a.cxy, a.cyy];
                if a.id == NEW_LANDMARK {
                    let id = p.map.insert_new(a.x, a.y, cov, ex.initial);
                    touched.push((id, p.map.key_of(&Landmark { id, x: a.x, y: a.y, cov, count: 0 })));
                    continue;
                }
                let seen = touched.iter().position(|(id, _)| *id == a.id);
                let key = seen.map_or(keys[(i * no + o) * k + a.slot as usize], |j| touched[j].1);
                let count = ex.hit(p.map.get(&key).map_or(ex.initial, |l| l.count));
                let lm = Landmark { id: a.id, x: a.x, y: a.y, cov, count };
                p.map.update(key, lm);
                let new_key = p.map.key_of(&lm);
                match seen {
                    Some(j) => touched[j].1 = new_key,
                    None => touched.push((a.id, new_key)),
                }
            }
            let (x, y, th) = (p.pose.x as f64, p.pose.y as f64, p.pose.theta as f64);
            let unseen: Vec<(Key, Landmark, i32)> = p
                .map
                .near(x as f32, y as f32, ex.visible_range.min(setup.max_range) as f32)
                .filter(|(_, l)| !touched.iter().any(|(id, _)| *id == l.id))
                .filter_map(|(kk, l)| {
                    let (dx, dy) = (l.x as f64 - x, l.y as f64 - y);
                    let count = ex.unseen(&setup, dx.hypot(dy), bel_geometry::angle::wrap(dy.atan2(dx) - th), l.count);
                    (count != l.count).then_some((kk, *l, count))
                })
                .collect();
            for (key, l, count) in unseen {
                if count < 0 { p.map.remove(&key) } else { p.map.update(key, Landmark { count, ..l }) }
            }
            p.path = Some(Arc::new(PathNode { t, pose: [p.pose.x, p.pose.y, p.pose.theta], prev: p.path.take() }));
        });
    }

    /// Normalises the weights and resamples when the effective sample size is low.
    fn reweight(&mut self, dlogw: &[f32]) -> Result<()> {
        // The likelihood power tempers each scan's evidence (see `Setup::likelihood_power`);
        // 1 on data whose errors are independent as modelled.
        let power = self.cfg.power(&self.setup) as f32;
        for (l, d) in self.logw.iter_mut().zip(dlogw) {
            *l += power * d;
        }
        let n = self.engine.normalize_log_weights(&self.logw)?;
        if f64::from(n.ess) < self.cfg.resample_below * self.particles.len() as f64 {
            let anc = self.engine.resample(&n.weights, Scheme::Systematic, self.cfg.seed, u32::MAX, self.scans)?;
            self.particles = anc.iter().map(|&a| self.particles[a as usize].clone()).collect();
            self.fold_digest(anc.iter().copied());
            self.logw.fill(0.0);
            self.resamples += 1;
        } else {
            for l in &mut self.logw {
                *l -= n.log_total;
            }
        }
        Ok(())
    }
}

impl SlamFilter for FastSlam {
    fn odometry(&mut self, u: [f64; 2], dt: f64) -> Result<()> {
        if !(u.iter().all(|v| v.is_finite()) && dt.is_finite() && dt >= 0.0) {
            return Err(invalid(format!("odometry u = {u:?}, dt = {dt} is not finite")));
        }
        self.controls.push(SlamControl { u1: u[0] as f32, u2: u[1] as f32, dt: dt as f32, pad0: 0.0 });
        Ok(())
    }

    fn scan(&mut self, t: f64, obs: &[Observation]) -> Result<()> {
        if let Some(o) = obs.iter().find(|o| !(o.range.is_finite() && o.bearing.is_finite() && o.range > 0.0)) {
            return Err(invalid(format!("observation {o:?} at t = {t} is not a finite positive range and bearing")));
        }
        let [counter_lo, counter_hi] = philox::counter_words(self.scans);
        let obs: Vec<SlamObs> = obs
            .iter()
            .map(|o| SlamObs { range: o.range as f32, bearing: o.bearing as f32, pad0: 0.0, pad1: 0.0 })
            .collect();
        let mut params = SlamParams {
            n_controls: self.controls.len() as u32,
            n_obs: obs.len() as u32,
            counter_lo,
            counter_hi,
            ..self.params
        };
        let mut poses: Vec<SlamPose> = self.particles.iter().map(|p| p.pose).collect();
        self.engine.fastslam_predict(&params, &self.controls, &mut poses)?;
        self.controls.clear();
        for (p, pose) in self.particles.iter_mut().zip(&poses) {
            p.pose = *pose;
        }
        let m = self.particles.len();
        let mut dlogw = vec![0f32; m];
        let mut assoc = vec![SlamAssoc::default(); m * obs.len()];
        let (cands, keys) = self.gather(&obs);
        if !obs.is_empty() || self.cfg.version == Version::Two {
            params.particles = m as u32;
            self.engine.fastslam_observe(&params, &obs, &cands, &mut poses, &mut assoc, &mut dlogw)?;
            for (p, pose) in self.particles.iter_mut().zip(&poses) {
                p.pose = *pose;
            }
        }
        self.fold_digest(assoc.iter().flat_map(|a| [a.id, a.slot]));
        self.apply(t, &obs, &assoc, &keys);
        if !obs.is_empty() {
            self.reweight(&dlogw)?;
        }
        self.scans += 1;
        Ok(())
    }

    fn pose(&self) -> ([f64; 3], [[f64; 3]; 3]) {
        let n = self
            .engine
            .normalize_log_weights(&self.logw)
            .map(|n| n.weights)
            .unwrap_or_else(|_| vec![1.0 / self.logw.len() as f32; self.logw.len()]);
        let (mut mx, mut my, mut ms, mut mc) = (0.0, 0.0, 0.0, 0.0);
        for (p, &w) in self.particles.iter().zip(&n) {
            let w = f64::from(w);
            mx += w * f64::from(p.pose.x);
            my += w * f64::from(p.pose.y);
            ms += w * f64::from(p.pose.theta).sin();
            mc += w * f64::from(p.pose.theta).cos();
        }
        let mean = [mx, my, ms.atan2(mc)];
        let mut cov = [[0.0; 3]; 3];
        for (p, &w) in self.particles.iter().zip(&n) {
            let d = [
                f64::from(p.pose.x) - mean[0],
                f64::from(p.pose.y) - mean[1],
                bel_geometry::angle::wrap(f64::from(p.pose.theta) - mean[2]),
            ];
            for i in 0..3 {
                for j in 0..3 {
                    cov[i][j] += f64::from(w) * d[i] * d[j];
                }
            }
        }
        (mean, cov)
    }

    fn trajectory(&self) -> Vec<(f64, [f64; 3])> {
        let mut out = Vec::new();
        let mut node = self.particles[self.best_index()].path.as_deref();
        while let Some(n) = node {
            out.push((n.t, n.pose.map(f64::from)));
            node = n.prev.as_deref();
        }
        out.reverse();
        out
    }

    fn diagnostics(&self) -> Vec<(&'static str, f64)> {
        vec![("fastslam_likelihood_power", self.cfg.power(&self.setup)), ("fastslam_resamples", self.resamples as f64)]
    }

    fn landmarks(&self) -> Vec<LandmarkEstimate> {
        self.particles[self.best_index()]
            .map
            .iter()
            .map(|l| LandmarkEstimate { xy: [l.x, l.y].map(f64::from), cov: l.cov.map(f64::from) })
            .collect()
    }
}

//! Vehicle and sensor models of planar SLAM: the CPU twin of `wgsl/slam_model.wgsl`, generic
//! over the float type so the f64 EKF baseline and the f32 FastSLAM twin share one arithmetic.
//!
//! Poses are (x, y, theta) of the sensor; controls are two numbers whose meaning depends on the
//! model: Ackermann (encoder speed v_e, steering angle alpha) or velocity (v, omega).
//! Jacobians are analytic (checked against central differences in the tests).

use num_traits::Float;

/// Motion model selector shared with the WGSL (`SlamParams.model`).
pub const MODEL_ACKERMANN: u32 = 0;
pub const MODEL_VELOCITY: u32 = 1;

/// Ackermann vehicle with the sensor offset: wheelbase `l`, encoder lateral offset `h`, sensor
/// at (a forward, b lateral) from the rear axle centre (ACFR "Ute" model).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ackermann<T> {
    pub l: T,
    pub h: T,
    pub a: T,
    pub b: T,
}

/// Which motion model and its parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Motion<T> {
    Ackermann(Ackermann<T>),
    /// Unicycle: x += v cos(theta) dt, y += v sin(theta) dt, theta += omega dt.
    Velocity,
}

fn c<T: Float>(v: f64) -> T {
    T::from(v).expect("float constant")
}

/// theta wrapped to [-pi, pi): a - 2 pi floor((a + pi) / 2 pi), as the WGSL does.
pub fn wrap<T: Float>(a: T) -> T {
    let pi = c::<T>(std::f64::consts::PI);
    let tau = c::<T>(std::f64::consts::TAU);
    a - tau * ((a + pi) / tau).floor()
}

/// One motion step: the new pose, dpose/dpose (3x3, row-major) and dpose/dcontrol (3x2).
pub fn motion_step<T: Float>(m: &Motion<T>, pose: [T; 3], u: [T; 2], dt: T) -> ([T; 3], [[T; 3]; 3], [[T; 2]; 3]) {
    let [x, y, th] = pose;
    let (s, co) = th.sin_cos();
    let (one, zero) = (T::one(), T::zero());
    match *m {
        Motion::Velocity => {
            let [v, w] = u;
            let p = [x + dt * v * co, y + dt * v * s, wrap(th + dt * w)];
            let f = [[one, zero, -dt * v * s], [zero, one, dt * v * co], [zero, zero, one]];
            let g = [[dt * co, zero], [dt * s, zero], [zero, dt]];
            (p, f, g)
        }
        Motion::Ackermann(Ackermann { l, h, a, b }) => {
            let [ve, alpha] = u;
            let t = alpha.tan();
            let denom = one - t * h / l;
            let cv = one / denom;
            let vc = ve * cv;
            let k = vc / l * t;
            let fwd = a * s + b * co;
            let side = a * co - b * s;
            let p = [x + dt * (vc * co - k * fwd), y + dt * (vc * s + k * side), wrap(th + dt * k)];
            let f = [[one, zero, dt * (-vc * s - k * side)], [zero, one, dt * (vc * co - k * fwd)], [zero, zero, one]];
            let dt2 = one + t * t;
            let dvc = ve * (h / l) * dt2 / (denom * denom);
            let dk = (dvc * t + vc * dt2) / l;
            let dkv = cv * t / l;
            let g = [
                [dt * cv * (co - t / l * fwd), dt * (dvc * co - dk * fwd)],
                [dt * cv * (s + t / l * side), dt * (dvc * s + dk * side)],
                [dt * dkv, dt * dk],
            ];
            (p, f, g)
        }
    }
}

/// Predicted range and bearing of landmark `m` from `pose`, with d z / d pose (2x3) and
/// d z / d m (2x2). `None` when the landmark sits on the sensor (range below 1e-6).
#[allow(clippy::type_complexity)]
pub fn range_bearing<T: Float>(pose: [T; 3], m: [T; 2]) -> Option<([T; 2], [[T; 3]; 2], [[T; 2]; 2])> {
    let dx = m[0] - pose[0];
    let dy = m[1] - pose[1];
    let q = dx * dx + dy * dy;
    let r = q.sqrt();
    if r.is_nan() || r < c(1e-6) {
        return None;
    }
    let z = [r, wrap(dy.atan2(dx) - pose[2])];
    let zero = T::zero();
    let hx = [[-dx / r, -dy / r, zero], [dy / q, -dx / q, -T::one()]];
    let hm = [[dx / r, dy / r], [-dy / q, dx / q]];
    Some((z, hx, hm))
}

/// The landmark seen at range-bearing `z` from `pose`, and d m / d z (2x2).
pub fn inverse_range_bearing<T: Float>(pose: [T; 3], z: [T; 2]) -> ([T; 2], [[T; 2]; 2]) {
    let (s, co) = (pose[2] + z[1]).sin_cos();
    let m = [pose[0] + z[0] * co, pose[1] + z[0] * s];
    (m, [[co, -z[0] * s], [s, z[0] * co]])
}

/// Innovation z - h with the bearing wrapped.
pub fn innovation<T: Float>(z: [T; 2], h: [T; 2]) -> [T; 2] {
    [z[0] - h[0], wrap(z[1] - h[1])]
}

/// A symmetric 2x2 matrix (xx, xy, yy).
pub type Sym2<T> = [T; 3];

/// A S A^T + add for a 2x2 A and symmetric S.
pub fn sandwich2<T: Float>(a: [[T; 2]; 2], s: Sym2<T>, add: Sym2<T>) -> Sym2<T> {
    let [sxx, sxy, syy] = s;
    let r0 = [a[0][0] * sxx + a[0][1] * sxy, a[0][0] * sxy + a[0][1] * syy];
    let r1 = [a[1][0] * sxx + a[1][1] * sxy, a[1][0] * sxy + a[1][1] * syy];
    [
        r0[0] * a[0][0] + r0[1] * a[0][1] + add[0],
        r0[0] * a[1][0] + r0[1] * a[1][1] + add[1],
        r1[0] * a[1][0] + r1[1] * a[1][1] + add[2],
    ]
}

/// Inverse and log-determinant of a symmetric 2x2; `None` unless positive definite.
pub fn inverse2<T: Float>(s: Sym2<T>) -> Option<(Sym2<T>, T)> {
    let det = s[0] * s[2] - s[1] * s[1];
    if !(det > T::zero() && s[0] > T::zero()) {
        return None;
    }
    Some(([s[2] / det, -s[1] / det, s[0] / det], det.ln()))
}

/// log N(v; 0, S) given S^-1 and ln det S.
pub fn gauss_loglik2<T: Float>(v: [T; 2], s_inv: Sym2<T>, log_det: T) -> T {
    let maha = v[0] * (s_inv[0] * v[0] + s_inv[1] * v[1]) + v[1] * (s_inv[1] * v[0] + s_inv[2] * v[1]);
    c::<T>(-0.5) * (maha + log_det) - c(1.8378770664093453)
}

#[cfg(test)]
mod tests {
    use super::*;

    const VP: Motion<f64> = Motion::Ackermann(Ackermann { l: 2.83, h: 0.76, a: 3.78, b: 0.5 });

    fn numeric_jacobians(m: &Motion<f64>, p: [f64; 3], u: [f64; 2], dt: f64) -> ([[f64; 3]; 3], [[f64; 2]; 3]) {
        let e = 1e-6;
        let mut f = [[0.0; 3]; 3];
        let mut g = [[0.0; 2]; 3];
        for j in 0..3 {
            let (mut a, mut b) = (p, p);
            a[j] += e;
            b[j] -= e;
            let (pa, pb) = (motion_step(m, a, u, dt).0, motion_step(m, b, u, dt).0);
            for i in 0..3 {
                f[i][j] = wrap(pa[i] - pb[i]) / (2.0 * e);
            }
        }
        for j in 0..2 {
            let (mut a, mut b) = (u, u);
            a[j] += e;
            b[j] -= e;
            let (pa, pb) = (motion_step(m, p, a, dt).0, motion_step(m, p, b, dt).0);
            for i in 0..3 {
                g[i][j] = wrap(pa[i] - pb[i]) / (2.0 * e);
            }
        }
        (f, g)
    }

    #[test]
    fn motion_jacobians_match_central_differences() {
        for m in [VP, Motion::Velocity] {
            for (p, u) in [([1.0, -2.0, 0.7], [3.0, 0.2]), ([-5.0, 4.0, -2.9], [1.5, -0.4])] {
                let (_, f, g) = motion_step(&m, p, u, 0.025);
                let (nf, ng) = numeric_jacobians(&m, p, u, 0.025);
                for i in 0..3 {
                    for j in 0..3 {
                        assert!((f[i][j] - nf[i][j]).abs() < 1e-7, "{m:?} F[{i}][{j}] {} vs {}", f[i][j], nf[i][j]);
                    }
                    for j in 0..2 {
                        assert!((g[i][j] - ng[i][j]).abs() < 1e-7, "{m:?} G[{i}][{j}] {} vs {}", g[i][j], ng[i][j]);
                    }
                }
            }
        }
    }

    #[test]
    fn straight_ackermann_motion_moves_along_the_heading() {
        // Zero steering: the sensor moves at the encoder speed along theta.
        let (p, _, _) = motion_step(&VP, [0.0, 0.0, 0.5], [2.0, 0.0], 0.5);
        assert!((p[0] - 0.5f64.cos()).abs() < 1e-12 && (p[1] - 0.5f64.sin()).abs() < 1e-12);
    }

    #[test]
    fn measurement_jacobians_and_inverse_are_consistent() {
        let pose = [2.0, -1.0, 0.3];
        let m = [10.0, 5.0];
        let (z, hx, hm) = range_bearing(pose, m).unwrap();
        let (back, _) = inverse_range_bearing(pose, z);
        assert!((back[0] - m[0]).abs() < 1e-12 && (back[1] - m[1]).abs() < 1e-12);
        let e = 1e-6;
        for j in 0..3 {
            let (mut a, mut b) = (pose, pose);
            a[j] += e;
            b[j] -= e;
            let d = innovation(range_bearing(a, m).unwrap().0, range_bearing(b, m).unwrap().0);
            assert!((hx[0][j] - d[0] / (2.0 * e)).abs() < 1e-7 && (hx[1][j] - d[1] / (2.0 * e)).abs() < 1e-7);
        }
        for j in 0..2 {
            let (mut a, mut b) = (m, m);
            a[j] += e;
            b[j] -= e;
            let d = innovation(range_bearing(pose, a).unwrap().0, range_bearing(pose, b).unwrap().0);
            assert!((hm[0][j] - d[0] / (2.0 * e)).abs() < 1e-7 && (hm[1][j] - d[1] / (2.0 * e)).abs() < 1e-7);
        }
        assert!(range_bearing(pose, [2.0, -1.0]).is_none());
    }

    #[test]
    fn small_matrix_helpers() {
        let s = sandwich2([[1.0, 2.0], [0.0, 1.0]], [2.0, 0.5, 1.0], [0.1, 0.0, 0.1]);
        // A S A^T with A = [[1,2],[0,1]], S = [[2,.5],[.5,1]]: [[8, 2.5], [2.5, 1]].
        assert_eq!(s, [8.1, 2.5, 1.1]);
        let (inv, ld) = inverse2([4.0, 1.0, 2.0]).unwrap();
        assert!((inv[0] - 2.0 / 7.0).abs() < 1e-12 && (ld - 7f64.ln()).abs() < 1e-12);
        assert!(inverse2([1.0, 2.0, 1.0]).is_none());
        assert!((wrap(3.5f64) - (3.5 - std::f64::consts::TAU)).abs() < 1e-12);
    }
}

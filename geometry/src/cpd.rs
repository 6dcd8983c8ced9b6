//! Coherent Point Drift (Myronenko & Song, "Point Set Registration: Coherent Point Drift", TPAMI
//! 2010): registration of a moving point set Y (M points, the GMM centroids) onto a target point
//! set X (N points, the data) by EM on a Gaussian mixture with a uniform outlier component.
//!
//! * [`rigid`]: similarity transform `T(y) = s R y + t` (rotation, translation, optional scale),
//!   the paper's Fig. 2, generic over the dimension `D`.
//! * [`nonrigid`]: displacement field `T(Y) = Y + G W` with the Gaussian kernel
//!   `G_ij = exp(-|y_i - y_j|^2 / (2 beta^2))` and motion-coherence weight `lambda`, Fig. 4; the
//!   M-step solves `(d(P1) G + lambda sigma^2 I) W = P X - d(P1) Y` by LU, or, with
//!   [`NonRigidParams::low_rank`], by the Woodbury identity on the `K` leading eigenpairs of `G`
//!   (Sec. 4.4), which turns the `M x M` solve into a `K x K` Cholesky solve.
//!
//! Defaults, the initial variance and the stopping rules follow `pycpd` (w = 0, beta = 2,
//! lambda = 2, tolerance 1e-3, 100 iterations; rigid stops on the change of the objective Q,
//! non-rigid on the change of sigma^2) so the two can be compared number for number. Points are
//! not normalised: beta and sigma^2 are in the units of the input.
//!
//! Two numerical choices differ from the plain formulas, and only where those would break:
//! * E-step: each column of P (one target point) is normalised in the log domain, shifted by its
//!   largest exponent, so a target far from every centroid relative to sigma gets a well-defined
//!   posterior (all mass to the nearest centroids, or to the outlier term when `w > 0`) instead of
//!   the 0/0 that `pycpd` patches with machine epsilon.
//! * sigma^2 is floored at `1e-20` times its initial value. An exact fit drives it to zero (or
//!   below, by rounding), after which the E-step is undefined; reaching the floor ends the
//!   iteration as converged.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use rayon::prelude::*;

use crate::error::{GeometryError, Result};
use crate::mesh::TriMesh;
use crate::procrustes;

/// The floor of sigma^2 relative to its initial value (see the module docs).
const SIGMA2_FLOOR: f64 = 1e-20;

/// Target points per rayon task in the E-step's P 1 / P X sums: large enough to amortise one
/// M x (D + 1) accumulator per task, fixed so the summation order is the same on every machine.
const E_STEP_BLOCK: usize = 64;

/// The least E-step work (moving x target pairs) worth a rayon task of its own.
const MIN_PAIRS_PER_TASK: usize = 1 << 15;

/// Parameters of rigid CPD; `Default` gives pycpd's defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct RigidParams {
    /// Weight of the uniform outlier component, in [0, 1).
    pub w: f64,
    /// Initial variance; `None`: the mean squared distance over all pairs divided by D.
    pub sigma2: Option<f64>,
    /// Stop when the objective Q changes by less than this between iterations.
    pub tolerance: f64,
    pub max_iterations: usize,
    /// Estimate the scale s; `false` keeps s = 1 (a rigid motion proper).
    pub estimate_scale: bool,
}

impl Default for RigidParams {
    fn default() -> Self {
        RigidParams { w: 0.0, sigma2: None, tolerance: 1e-3, max_iterations: 100, estimate_scale: true }
    }
}

/// Parameters of non-rigid CPD; `Default` gives the paper's and pycpd's defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct NonRigidParams {
    /// Weight of the uniform outlier component, in [0, 1).
    pub w: f64,
    /// Width of the Gaussian kernel G: how far a point's motion drags its neighbours along.
    pub beta: f64,
    /// Regularisation weight lambda (pycpd's `alpha`): larger means smoother, more rigid motion.
    pub lambda: f64,
    /// Initial variance; `None`: the mean squared distance over all pairs divided by D.
    pub sigma2: Option<f64>,
    /// Stop when sigma^2 changes by less than this between iterations.
    pub tolerance: f64,
    pub max_iterations: usize,
    /// Use only the `K` largest eigenpairs of G (the paper's fast low-rank variant); `None`:
    /// the full `M x M` solve.
    pub low_rank: Option<usize>,
}

impl Default for NonRigidParams {
    fn default() -> Self {
        NonRigidParams {
            w: 0.0,
            beta: 2.0,
            lambda: 2.0,
            sigma2: None,
            tolerance: 1e-3,
            max_iterations: 100,
            low_rank: None,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct RigidResult<const D: usize> {
    /// The moving points after the transform, `s R y + t`, in input order.
    pub points: Vec<[f64; D]>,
    /// Row-major rotation: `rotation[i][j]` is `R_ij`, a proper rotation (det +1).
    pub rotation: [[f64; D]; D],
    pub translation: [f64; D],
    pub scale: f64,
    /// For each moving point, the target point with the largest posterior `P[m, n]`, from an
    /// E-step at the final transform and sigma^2.
    pub correspondence: Vec<usize>,
    /// EM iterations run (E-step plus M-step, as pycpd counts them).
    pub iterations: usize,
    pub sigma2: f64,
    /// Whether a stopping rule (tolerance or sigma^2 floor) ended the run before the iteration cap.
    pub converged: bool,
}

impl<const D: usize> RigidResult<D> {
    /// `s R p + t`: the fitted transform applied to any point.
    pub fn apply(&self, p: [f64; D]) -> [f64; D] {
        transform(&self.rotation, self.scale, &self.translation, &p)
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct NonRigidResult<const D: usize> {
    /// The moving points after the warp, `Y + G W`, in input order.
    pub points: Vec<[f64; D]>,
    /// The kernel coefficients W (one row per moving point).
    pub coefficients: Vec<[f64; D]>,
    /// For each moving point, the target point with the largest posterior `P[m, n]`, from an
    /// E-step at the final warp and sigma^2.
    pub correspondence: Vec<usize>,
    pub iterations: usize,
    pub sigma2: f64,
    pub converged: bool,
}

/// The vertices of a mesh as f64 points, the form [`rigid`] and [`nonrigid`] take.
pub fn mesh_points(mesh: &TriMesh) -> Vec<[f64; 3]> {
    mesh.vertices.iter().map(|v| v.as_dvec3().to_array()).collect()
}

/// Rigid CPD of a mesh's vertices onto another mesh's vertices (connectivity is not used).
pub fn rigid_mesh(moving: &TriMesh, target: &TriMesh, params: &RigidParams) -> Result<RigidResult<3>> {
    rigid(&mesh_points(moving), &mesh_points(target), params)
}

/// Non-rigid CPD of a mesh's vertices onto another mesh's vertices (connectivity is not used).
pub fn nonrigid_mesh(moving: &TriMesh, target: &TriMesh, params: &NonRigidParams) -> Result<NonRigidResult<3>> {
    nonrigid(&mesh_points(moving), &mesh_points(target), params)
}

/// Rigid (similarity) CPD: the `s`, `R`, `t` that carry `moving` (Y) onto `target` (X).
pub fn rigid<const D: usize>(moving: &[[f64; D]], target: &[[f64; D]], params: &RigidParams) -> Result<RigidResult<D>> {
    check_sets(moving, target)?;
    check_common(params.w, params.sigma2, params.tolerance)?;
    let (m, n) = (moving.len(), target.len());
    let sigma2_0 = initial_sigma2(moving, target, params.sigma2)?;
    let floor = SIGMA2_FLOOR * sigma2_0;
    let mut sigma2 = sigma2_0;
    let mut rot = identity::<D>();
    let mut scale = 1.0;
    let mut trans = [0.0; D];
    let mut ty = moving.to_vec();
    let mut pt = vec![0.0; m * n];
    let mut q = f64::INFINITY;
    let mut iterations = 0;
    let mut converged = false;
    while iterations < params.max_iterations {
        let post = e_step(target, &ty, sigma2, params.w, &mut pt, iterations)?;
        iterations += 1;
        let np = post.np;
        let mu_x = weighted_mean(target, &post.pt1, np);
        let mu_y = weighted_mean(moving, &post.p1, np);
        // A = X^T P^T Y (centred) = sum_m (PX_m - P1_m mu_x) (y_m - mu_y)^T, so P itself is not needed.
        let mut a = [[0.0; D]; D];
        let mut ypy = 0.0;
        for ((y, px), &p1) in moving.iter().zip(&post.px).zip(&post.p1) {
            let yh = sub(y, &mu_y);
            for i in 0..D {
                let xi = px[i] - p1 * mu_x[i];
                for j in 0..D {
                    a[i][j] += xi * yh[j];
                }
            }
            ypy += p1 * dot(&yh, &yh);
        }
        let xpx: f64 = target.iter().zip(&post.pt1).map(|(x, &p)| p * norm2(&sub(x, &mu_x))).sum();
        rot = procrustes::rotation(&a)?;
        let tr_ar: f64 = (0..D).map(|i| (0..D).map(|j| a[i][j] * rot[i][j]).sum::<f64>()).sum();
        scale = if params.estimate_scale {
            if ypy <= 0.0 {
                return Err(GeometryError::Degenerate(
                    "the weighted moving points all coincide, so the scale is undefined".into(),
                ));
            }
            tr_ar / ypy
        } else {
            1.0
        };
        let r_mu = mat_vec(&rot, &mu_y);
        for i in 0..D {
            trans[i] = mu_x[i] - scale * r_mu[i];
        }
        for (t, y) in ty.iter_mut().zip(moving) {
            *t = transform(&rot, scale, &trans, y);
        }
        let residual = xpx - 2.0 * scale * tr_ar + scale * scale * ypy;
        let q_prev = q;
        q = residual / (2.0 * sigma2) + D as f64 * np / 2.0 * sigma2.ln();
        let next = residual / (np * D as f64);
        if !next.is_finite() || !q.is_finite() {
            return Err(GeometryError::Diverged {
                iteration: iterations,
                what: format!("sigma^2 = {next}, objective = {q}"),
            });
        }
        if next <= floor {
            sigma2 = floor;
            converged = true;
            break;
        }
        sigma2 = next;
        if (q - q_prev).abs() <= params.tolerance {
            converged = true;
            break;
        }
    }
    check_finite(&ty, iterations)?;
    let correspondence = correspond(target, &ty, sigma2, params.w, &mut pt, iterations)?;
    Ok(RigidResult {
        points: ty,
        rotation: rot,
        translation: trans,
        scale,
        correspondence,
        iterations,
        sigma2,
        converged,
    })
}

/// Non-rigid CPD: the coherent displacement field `G W` that carries `moving` (Y) onto `target` (X).
pub fn nonrigid<const D: usize>(
    moving: &[[f64; D]],
    target: &[[f64; D]],
    params: &NonRigidParams,
) -> Result<NonRigidResult<D>> {
    check_sets(moving, target)?;
    check_common(params.w, params.sigma2, params.tolerance)?;
    positive("beta", params.beta)?;
    positive("lambda", params.lambda)?;
    let (m, n) = (moving.len(), target.len());
    if params.low_rank == Some(0) {
        return Err(GeometryError::Parameter { name: "low_rank", value: 0.0, why: "the rank must be at least 1" });
    }
    let sigma2_0 = initial_sigma2(moving, target, params.sigma2)?;
    let floor = SIGMA2_FLOOR * sigma2_0;
    let g = gaussian_kernel(moving, params.beta);
    let low_rank = match params.low_rank {
        Some(k) if k < m => Some(leading_eigenpairs(&g, k)?),
        _ => None,
    };
    // Centre the sigma^2 sums on the target's mean: the formula is shift-invariant, and small
    // coordinates keep xPx - 2 tr(PXY) + yPy from cancelling catastrophically.
    let centre = mean(target);
    let mut sigma2 = sigma2_0;
    let mut ty = moving.to_vec();
    let mut w = Mat::<f64>::zeros(m, D);
    let mut pt = vec![0.0; m * n];
    let mut iterations = 0;
    let mut converged = false;
    while iterations < params.max_iterations {
        let post = e_step(target, &ty, sigma2, params.w, &mut pt, iterations)?;
        iterations += 1;
        let ls = params.lambda * sigma2;
        // F = P X - d(P1) Y
        let f = Mat::<f64>::from_fn(m, D, |i, d| post.px[i][d] - post.p1[i] * moving[i][d]);
        let gw = match &low_rank {
            None => {
                let a = Mat::<f64>::from_fn(m, m, |i, j| post.p1[i] * g[(i, j)] + if i == j { ls } else { 0.0 });
                w = a.partial_piv_lu().solve(&f);
                &g * &w
            }
            Some((q, lam)) => {
                // (ls I + d(P1) Q L Q^T)^{-1} F = (F - d(P1) Q (ls L^{-1} + Q^T d(P1) Q)^{-1} Q^T F) / ls
                let k = lam.len();
                let dpq = Mat::<f64>::from_fn(m, k, |i, j| post.p1[i] * q[(i, j)]);
                let mut inner = q.transpose() * &dpq;
                for (j, l) in lam.iter().enumerate() {
                    inner[(j, j)] += ls / l;
                }
                let llt = inner.llt(Side::Lower).map_err(|e| GeometryError::Dense {
                    which: "Cholesky factorisation of the low-rank CPD system",
                    why: format!("{e:?}"),
                })?;
                let qtf = q.transpose() * &f;
                let inner_sol = llt.solve(&qtf);
                let corr = &dpq * &inner_sol;
                w = Mat::<f64>::from_fn(m, D, |i, d| (f[(i, d)] - corr[(i, d)]) / ls);
                let mut qtw = q.transpose() * &w;
                for (j, l) in lam.iter().enumerate() {
                    for d in 0..D {
                        qtw[(j, d)] *= l;
                    }
                }
                q * &qtw
            }
        };
        for (i, t) in ty.iter_mut().enumerate() {
            for d in 0..D {
                t[d] = moving[i][d] + gw[(i, d)];
            }
        }
        let xpx: f64 = target.iter().zip(&post.pt1).map(|(x, &p)| p * norm2(&sub(x, &centre))).sum();
        let mut ypy = 0.0;
        let mut tr_pxy = 0.0;
        for ((t, px), &p1) in ty.iter().zip(&post.px).zip(&post.p1) {
            let tc = sub(t, &centre);
            ypy += p1 * norm2(&tc);
            for d in 0..D {
                tr_pxy += tc[d] * (px[d] - p1 * centre[d]);
            }
        }
        let next = (xpx - 2.0 * tr_pxy + ypy) / (post.np * D as f64);
        if !next.is_finite() {
            return Err(GeometryError::Diverged { iteration: iterations, what: format!("sigma^2 = {next}") });
        }
        let prev = sigma2;
        if next <= floor {
            sigma2 = floor;
            converged = true;
            break;
        }
        sigma2 = next;
        if (sigma2 - prev).abs() <= params.tolerance {
            converged = true;
            break;
        }
    }
    check_finite(&ty, iterations)?;
    let correspondence = correspond(target, &ty, sigma2, params.w, &mut pt, iterations)?;
    let coefficients = (0..m).map(|i| std::array::from_fn(|d| w[(i, d)])).collect();
    Ok(NonRigidResult { points: ty, coefficients, correspondence, iterations, sigma2, converged })
}

/// The sums over P that the M-steps need; P itself stays in the caller's buffer.
struct Posterior<const D: usize> {
    /// `P 1`: expected number of target points each centroid explains (M).
    p1: Vec<f64>,
    /// `P^T 1`: share of each target point not explained by the outlier term (N).
    pt1: Vec<f64>,
    /// `P X` (M rows).
    px: Vec<[f64; D]>,
    np: f64,
}

/// `exp(x)` for `x <= 0`, with 0 below -708 (where f64's exp leaves the normal range): libm's
/// exp takes a slow underflow path there, and late in a run nearly every pair is that far out,
/// so the E-step spent most of its time in it. The values lost are below 1e-307 of the largest
/// term of their column, so no result changes.
#[inline]
fn underflow_safe_exp(x: f64) -> f64 {
    if x < -708.0 { 0.0 } else { x.exp() }
}

/// The E-step. `pt` holds P transposed (target-major, `pt[n * M + m] = P[m, n]`) so that each
/// target point's column is contiguous: the columns are what gets normalised, one rayon task each.
fn e_step<const D: usize>(
    x: &[[f64; D]],
    ty: &[[f64; D]],
    sigma2: f64,
    w: f64,
    pt: &mut [f64],
    iteration: usize,
) -> Result<Posterior<D>> {
    // The E-step is SSE code, and the rigid and non-rigid M-steps run faer's AVX kernels just
    // before it: clear the vector state they leave, once per iteration.
    crate::vector_state::clear_upper_vector_state();
    let (n, m) = (x.len(), ty.len());
    let inv = 1.0 / (2.0 * sigma2);
    // ln of the outlier term (2 pi sigma^2)^{D/2} w/(1-w) M/N; -inf (term 0) for w = 0.
    let ln_c = if w > 0.0 {
        0.5 * D as f64 * (2.0 * std::f64::consts::PI * sigma2).ln() + (w / (1.0 - w)).ln() + (m as f64 / n as f64).ln()
    } else {
        f64::NEG_INFINITY
    };
    // At least MIN_PAIRS_PER_TASK pair evaluations per rayon task: below that, task overhead
    // outweighs the work (the 91-point fish runs faster on one thread otherwise).
    let min_cols = MIN_PAIRS_PER_TASK.div_ceil(m).max(1);
    let pt1: Vec<f64> = pt
        .par_chunks_mut(m)
        .zip(x.par_iter())
        .with_min_len(min_cols)
        .map(|(col, xn)| {
            let mut amax = f64::NEG_INFINITY;
            for (c, y) in col.iter_mut().zip(ty) {
                *c = -norm2(&sub(xn, y)) * inv;
                amax = amax.max(*c);
            }
            if !amax.is_finite() {
                return Err(GeometryError::Diverged {
                    iteration,
                    what: format!("sigma^2 = {sigma2:e} is too small for the E-step exponents"),
                });
            }
            let mut s = 0.0;
            for c in col.iter_mut() {
                *c = underflow_safe_exp(*c - amax);
                s += *c;
            }
            // An infinite outlier term (a target hopelessly far from every centroid) gives 0, not NaN.
            let den = s + (ln_c - amax).exp();
            let scale = 1.0 / den;
            for c in col.iter_mut() {
                *c *= scale;
            }
            Ok(s * scale)
        })
        .collect::<Result<_>>()?;
    // P 1 and P X sum over targets: each rayon task folds a fixed-size block of columns into its
    // own accumulator, then the blocks are added in order, so the result depends neither on
    // scheduling nor on the number of threads.
    let block = E_STEP_BLOCK;
    let partial: Vec<Vec<f64>> = pt
        .par_chunks(m * block)
        .zip(x.par_chunks(block))
        .with_min_len(min_cols.div_ceil(block))
        .map(|(cols, xs)| {
            let mut acc = vec![0.0; m * (D + 1)];
            for (col, xn) in cols.chunks(m).zip(xs) {
                for (a, &p) in acc.chunks_mut(D + 1).zip(col) {
                    a[0] += p;
                    for d in 0..D {
                        a[1 + d] += p * xn[d];
                    }
                }
            }
            acc
        })
        .collect();
    let mut acc = vec![0.0; m * (D + 1)];
    for part in partial {
        for (a, b) in acc.iter_mut().zip(part) {
            *a += b;
        }
    }
    let p1: Vec<f64> = acc.chunks(D + 1).map(|a| a[0]).collect();
    let px = acc.chunks(D + 1).map(|a| std::array::from_fn(|d| a[1 + d])).collect();
    let np: f64 = p1.iter().sum();
    if !(np > 0.0 && np.is_finite()) {
        return Err(GeometryError::Degenerate(format!(
            "at iteration {iteration} every target point is explained by the outlier term (N_P = {np})"
        )));
    }
    Ok(Posterior { p1, pt1, px, np })
}

/// A final E-step at the fitted transform, then each moving point's max-posterior target (ties go
/// to the lowest target index).
fn correspond<const D: usize>(
    x: &[[f64; D]],
    ty: &[[f64; D]],
    sigma2: f64,
    w: f64,
    pt: &mut [f64],
    iteration: usize,
) -> Result<Vec<usize>> {
    e_step(x, ty, sigma2, w, pt, iteration)?;
    let m = ty.len();
    let pt = &*pt;
    Ok((0..m)
        .into_par_iter()
        .with_min_len(MIN_PAIRS_PER_TASK.div_ceil(x.len()).max(1))
        .map(|i| {
            let mut best = (0, f64::NEG_INFINITY);
            for (j, col) in pt.chunks(m).enumerate() {
                if col[i] > best.1 {
                    best = (j, col[i]);
                }
            }
            best.0
        })
        .collect())
}

fn check_sets<const D: usize>(moving: &[[f64; D]], target: &[[f64; D]]) -> Result<()> {
    if D == 0 {
        return Err(GeometryError::Invalid("CPD needs points with at least one coordinate".into()));
    }
    for (set, pts) in [("moving", moving), ("target", target)] {
        if pts.is_empty() {
            return Err(GeometryError::EmptyPoints(set));
        }
        if let Some(index) = pts.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
            return Err(GeometryError::NonFinitePoint { set, index });
        }
    }
    moving.len().checked_mul(target.len()).and_then(|mn| mn.checked_mul(8)).ok_or_else(|| {
        GeometryError::Invalid(format!("{} x {} posterior matrix does not fit in memory", moving.len(), target.len()))
    })?;
    Ok(())
}

fn check_common(w: f64, sigma2: Option<f64>, tolerance: f64) -> Result<()> {
    if !(0.0..1.0).contains(&w) {
        return Err(GeometryError::Parameter { name: "w", value: w, why: "the outlier weight must lie in [0, 1)" });
    }
    if let Some(s) = sigma2 {
        positive("sigma2", s)?;
    }
    if !(tolerance >= 0.0 && tolerance.is_finite()) {
        return Err(GeometryError::Parameter {
            name: "tolerance",
            value: tolerance,
            why: "must be finite and non-negative",
        });
    }
    Ok(())
}

fn positive(name: &'static str, value: f64) -> Result<()> {
    if value > 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(GeometryError::Parameter { name, value, why: "must be finite and positive" })
    }
}

fn check_finite<const D: usize>(ty: &[[f64; D]], iteration: usize) -> Result<()> {
    match ty.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
        Some(i) => Err(GeometryError::Diverged { iteration, what: format!("moving point {i} became non-finite") }),
        None => Ok(()),
    }
}

/// pycpd's initial variance, `sum_{m,n} |x_n - y_m|^2 / (D M N)`, in its O(M + N) centred form
/// `(var X + var Y + |mean X - mean Y|^2) / D`.
fn initial_sigma2<const D: usize>(y: &[[f64; D]], x: &[[f64; D]], given: Option<f64>) -> Result<f64> {
    if let Some(s) = given {
        return Ok(s);
    }
    let (mx, my) = (mean(x), mean(y));
    let var = |p: &[[f64; D]], mu: &[f64; D]| p.iter().map(|q| norm2(&sub(q, mu))).sum::<f64>() / p.len() as f64;
    let s = (var(x, &mx) + var(y, &my) + norm2(&sub(&mx, &my))) / D as f64;
    if s > 0.0 && s.is_finite() {
        Ok(s)
    } else {
        Err(GeometryError::Degenerate(format!(
            "initial sigma^2 is {s}: all moving and target points coincide, so there is nothing to register"
        )))
    }
}

fn gaussian_kernel<const D: usize>(y: &[[f64; D]], beta: f64) -> Mat<f64> {
    let inv = 1.0 / (2.0 * beta * beta);
    Mat::from_fn(y.len(), y.len(), |i, j| (-norm2(&sub(&y[i], &y[j])) * inv).exp())
}

/// The `k` largest eigenpairs of the (symmetric, positive semi-definite) kernel matrix; pairs
/// whose eigenvalue rounding made non-positive are dropped, since the Woodbury step divides by it.
fn leading_eigenpairs(g: &Mat<f64>, k: usize) -> Result<(Mat<f64>, Vec<f64>)> {
    let evd = g.self_adjoint_eigen(Side::Lower).map_err(|e| GeometryError::Dense {
        which: "eigendecomposition of the CPD kernel matrix",
        why: format!("{e:?}"),
    })?;
    let m = g.nrows();
    let s = evd.S().column_vector();
    let u = evd.U();
    // Eigenvalues come in nondecreasing order: take them from the end.
    let cols: Vec<usize> = (0..m).rev().take(k).filter(|&j| s[j] > 0.0).collect();
    if cols.is_empty() {
        return Err(GeometryError::Degenerate("the CPD kernel matrix has no positive eigenvalue".into()));
    }
    let q = Mat::from_fn(m, cols.len(), |i, j| u[(i, cols[j])]);
    Ok((q, cols.iter().map(|&j| s[j]).collect()))
}

fn identity<const D: usize>() -> [[f64; D]; D] {
    std::array::from_fn(|i| std::array::from_fn(|j| if i == j { 1.0 } else { 0.0 }))
}

fn transform<const D: usize>(r: &[[f64; D]; D], s: f64, t: &[f64; D], p: &[f64; D]) -> [f64; D] {
    let rp = mat_vec(r, p);
    std::array::from_fn(|i| s * rp[i] + t[i])
}

fn mat_vec<const D: usize>(r: &[[f64; D]; D], p: &[f64; D]) -> [f64; D] {
    std::array::from_fn(|i| dot(&r[i], p))
}

fn weighted_mean<const D: usize>(p: &[[f64; D]], w: &[f64], total: f64) -> [f64; D] {
    let mut acc = [0.0; D];
    for (q, &wi) in p.iter().zip(w) {
        for d in 0..D {
            acc[d] += wi * q[d];
        }
    }
    acc.map(|a| a / total)
}

fn mean<const D: usize>(p: &[[f64; D]]) -> [f64; D] {
    weighted_mean(p, &vec![1.0; p.len()], p.len() as f64)
}

fn sub<const D: usize>(a: &[f64; D], b: &[f64; D]) -> [f64; D] {
    std::array::from_fn(|i| a[i] - b[i])
}

fn dot<const D: usize>(a: &[f64; D], b: &[f64; D]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm2<const D: usize>(a: &[f64; D]) -> f64 {
    dot(a, a)
}

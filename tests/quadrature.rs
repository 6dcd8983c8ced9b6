//! Softmax-tilted moments (`moments` kernel): CPU twin = GPU, both against a brute-force f64
//! dense-grid integration in 1-D and 2-D and against the f64 moment matching with the same rule;
//! windowing past a binding; statuses and typed errors for bad input.

mod common;

use bel::{BelError, Engine};
use bel_host::ops::{MomentsComponent, SoftmaxBatch, TiltedBatch};
use bel_host::quadrature::{Gaussian, Rule, softmax_log_prob, tilt_log};

/// Owned inputs of a batch.
struct Batch {
    dim: usize,
    classes: usize,
    means: Vec<f32>,
    chols: Vec<f32>,
    components: Vec<MomentsComponent>,
    families: Vec<f32>,
}

impl Batch {
    fn view(&self) -> SoftmaxBatch<'_> {
        SoftmaxBatch {
            dim: self.dim,
            classes: self.classes,
            means: &self.means,
            chols: &self.chols,
            components: &self.components,
            families: &self.families,
        }
    }

    /// Component c as f64: the Gaussian and its log-factor.
    fn gaussian(&self, c: usize) -> Gaussian {
        let d = self.dim;
        let tri = d * (d + 1) / 2;
        let mean = self.means[c * d..][..d].iter().map(|&v| f64::from(v)).collect();
        let p = &self.chols[c * tri..][..tri];
        let mut l = vec![0.0; d * d];
        for i in 0..d {
            for j in 0..=i {
                l[i * d + j] = f64::from(p[i * (i + 1) / 2 + j]);
            }
        }
        Gaussian::from_cholesky(mean, l).unwrap()
    }

    fn log_factor(&self, c: usize) -> impl Fn(&[f64]) -> f64 + '_ {
        let (d, k) = (self.dim, self.classes);
        let comp = self.components[c];
        let fam: Vec<f64> =
            self.families[comp.family as usize * k * (d + 1)..][..k * (d + 1)].iter().map(|&v| f64::from(v)).collect();
        move |x: &[f64]| softmax_log_prob(&fam[..k * d], &fam[k * d..], comp.observed as usize, x)
    }
}

/// n random components over `families` random softmax families: means in [-2, 2], Cholesky
/// diagonals in [0.3, 1.3] and off-diagonals in [-0.5, 0.5], W in [-2, 2], b in [-1, 1].
fn batch(dim: usize, classes: usize, n: usize, families: usize, seed: u64) -> Batch {
    let tri = dim * (dim + 1) / 2;
    let fl = classes * (dim + 1);
    let u = common::uniforms(seed, n * (dim + tri + 2) + families * fl);
    let (per, fam_u) = u.split_at(n * (dim + tri + 2));
    let mut b = Batch { dim, classes, means: vec![], chols: vec![], components: vec![], families: vec![] };
    for item in per.chunks(dim + tri + 2) {
        b.means.extend(item[..dim].iter().map(|x| 4.0 * x - 2.0));
        for i in 0..dim {
            for j in 0..=i {
                let v = item[dim + i * (i + 1) / 2 + j];
                b.chols.push(if i == j { 0.3 + v } else { v - 0.5 });
            }
        }
        let family = ((item[dim + tri] * families as f32) as u32).min(families as u32 - 1);
        let observed = ((item[dim + tri + 1] * classes as f32) as u32).min(classes as u32 - 1);
        b.components.push(MomentsComponent { family, observed });
    }
    for f in fam_u.chunks(fl) {
        b.families.extend(f[..classes * dim].iter().map(|x| 4.0 * x - 2.0));
        b.families.extend(f[classes * dim..].iter().map(|x| 2.0 * x - 1.0));
    }
    b
}

/// Largest error of `got` against `want` in the kernel's documented scales: log Z relative to
/// 1 + |log Z|, means to 1 + |mean| + the largest tilted standard deviation, covariances to
/// the largest tilted variance. Returns (log Z, mean, covariance) errors.
fn errors(want: &TiltedBatch, got: &TiltedBatch, c: usize) -> (f64, f64, f64) {
    let d = want.dim;
    let wc = want.cov(c);
    let var = (0..d).map(|i| f64::from(wc[i * d + i])).fold(0.0, f64::max);
    let lz = f64::from((want.log_z[c] - got.log_z[c]).abs()) / (1.0 + f64::from(want.log_z[c].abs()));
    let mean = (0..d)
        .map(|i| {
            let (a, b) = (f64::from(want.mean(c)[i]), f64::from(got.mean(c)[i]));
            (a - b).abs() / (1.0 + a.abs() + var.sqrt())
        })
        .fold(0.0, f64::max);
    let gc = got.cov(c);
    let cov = wc.iter().zip(&gc).map(|(a, b)| f64::from((a - b).abs()) / var).fold(0.0, f64::max);
    (lz, mean, cov)
}

/// The f64 moment matching of component c with `rule`, in the kernel's output form.
fn reference(b: &Batch, rule: &Rule, cs: impl Iterator<Item = usize>) -> TiltedBatch {
    let d = b.dim;
    let mut out = TiltedBatch { dim: d, ..TiltedBatch::default() };
    for c in cs {
        let t = tilt_log(&b.gaussian(c), rule, b.log_factor(c)).unwrap();
        out.log_z.push(t.log_z as f32);
        out.status.push(0);
        out.means.extend(t.mean.iter().map(|&v| v as f32));
        for i in 0..d {
            for j in 0..=i {
                out.covs.push(t.cov[i * d + j] as f32);
            }
        }
    }
    out
}

fn subset(b: &TiltedBatch, cs: &[usize]) -> TiltedBatch {
    let (d, tri) = (b.dim, b.dim * (b.dim + 1) / 2);
    TiltedBatch {
        dim: d,
        log_z: cs.iter().map(|&c| b.log_z[c]).collect(),
        status: cs.iter().map(|&c| b.status[c]).collect(),
        means: cs.iter().flat_map(|&c| b.mean(c).to_vec()).collect(),
        covs: cs.iter().flat_map(|&c| b.covs[c * tri..][..tri].to_vec()).collect(),
    }
}

/// Condition number of the rule's sums: the largest of sum |t_p| / |sum t_p| over the terms
/// t_p = w_p g(x_p) of Z and t_p = w_p g(x_p) (delta_i - m_i)^2 of each tilted variance, in f64
/// (1 for rules with positive weights; large where the negative weights of [`Rule::Stroud5`] in
/// d > 4 nearly cancel, which is where f32 sums lose digits). Tolerances are scaled by it.
fn cancellation(b: &Batch, c: usize, rule: &Rule) -> f64 {
    let g = b.gaussian(c);
    let log_g = b.log_factor(c);
    let d = b.dim;
    let (points, weights) = rule.points_and_weights(d).unwrap();
    let deltas: Vec<Vec<f64>> = points
        .iter()
        .map(|z| (0..d).map(|i| (0..=i).map(|k| g.chol()[i * d + k] * z[k]).sum::<f64>()).collect())
        .collect();
    let logs: Vec<f64> =
        deltas.iter().map(|delta| log_g(&(0..d).map(|i| g.mean()[i] + delta[i]).collect::<Vec<f64>>())).collect();
    let top = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = logs.iter().zip(&weights).map(|(l, w)| w * (l - top).exp()).collect();
    let ratio = |terms: &mut dyn Iterator<Item = f64>| {
        let (abs, sum) = terms.fold((0.0, 0.0), |(a, s), t| (a + t.abs(), s + t));
        if sum > 0.0 { abs / sum } else { f64::INFINITY }
    };
    let mut kappa = ratio(&mut e.iter().copied());
    let s0: f64 = e.iter().sum();
    for i in 0..d {
        let m = e.iter().zip(&deltas).map(|(e, dl)| e * dl[i]).sum::<f64>() / s0;
        kappa = kappa.max(ratio(&mut e.iter().zip(&deltas).map(|(e, dl)| e * (dl[i] - m).powi(2))));
    }
    kappa
}

/// Components whose cancellation passes this are ill-posed for f32 and not compared.
const ILL_POSED: f64 = 1e3;

/// (dim, classes, rule) cases: tensor Gauss-Hermite in low dimension (up to the 4096-point
/// limit), the degree-3 and degree-5 rules up to dimension 8, and a degree-11 sparse grid in
/// 2-D (in 5-D a degree-5 grid's large negative weights leave about 20% of these strongly tilted
/// components ill-posed for f32, so it is not a CPU = GPU case).
const CASES: &[(usize, usize, Rule)] = &[
    (1, 2, Rule::GaussHermite { n: 20 }),
    (2, 3, Rule::GaussHermite { n: 64 }),
    (3, 4, Rule::GaussHermite { n: 8 }),
    (4, 16, Rule::Stroud5),
    (8, 5, Rule::Stroud5),
    (8, 16, Rule::Unscented3),
    (2, 3, Rule::Smolyak { level: 5 }),
];

/// Documented CPU-vs-GPU tolerance (see bel_kernels::moments).
const CPU_GPU_LOGZ: f64 = 1e-5;
const CPU_GPU_MOMENTS: f64 = 1e-4;

#[test]
fn cpu_and_gpu_agree_for_1_100_and_10000_components() {
    let cpu = Engine::cpu();
    let gpu = common::gpu();
    for (case, &(dim, classes, rule)) in CASES.iter().enumerate() {
        for n in [1, 100, 10_000] {
            let b = batch(dim, classes, n, n.min(50), 10 + case as u64);
            let c = cpu.softmax_moments(&b.view(), &rule).unwrap();
            let g = gpu.softmax_moments(&b.view(), &rule).unwrap();
            let mut worst = (0f64, 0f64, 0f64);
            let mut skipped = 0;
            for i in 0..n {
                let kappa = cancellation(&b, i, &rule);
                if kappa > ILL_POSED {
                    skipped += 1;
                    continue;
                }
                assert_eq!((c.status[i], g.status[i]), (0, 0), "{rule:?} dim {dim} n {n} item {i}");
                let e = errors(&c, &g, i);
                worst = (worst.0.max(e.0 / kappa), worst.1.max(e.1 / kappa), worst.2.max(e.2 / kappa));
            }
            // Positive-weight rules are never ill-posed; Stroud5 in 8 dimensions is for about 6.5%
            // of these strongly tilted random components (|logits| up to ~20).
            assert!(skipped * 10 <= n, "{rule:?} dim {dim}: {skipped} of {n} ill-posed");
            println!(
                "cpu vs gpu {rule:?} dim {dim} K {classes} n {n}: worst (logZ, mean, cov) / cancellation \
                 ({:.1e}, {:.1e}, {:.1e}), {skipped} ill-posed skipped",
                worst.0, worst.1, worst.2
            );
            assert!(worst.0 <= CPU_GPU_LOGZ && worst.1 <= CPU_GPU_MOMENTS && worst.2 <= CPU_GPU_MOMENTS, "{worst:?}");
        }
    }
}

#[test]
fn windows_past_one_binding_give_the_same_result() {
    // 64 KiB bindings hold 341 outputs: 3000 components take 12 windows of 256.
    let cpu = Engine::cpu();
    let gpu = common::gpu_constrained();
    let rule = Rule::GaussHermite { n: 6 };
    let b = batch(3, 4, 3000, 7, 77);
    let c = cpu.softmax_moments(&b.view(), &rule).unwrap();
    let g = gpu.softmax_moments(&b.view(), &rule).unwrap();
    for i in 0..3000 {
        let e = errors(&c, &g, i);
        assert!(e.0 <= CPU_GPU_LOGZ && e.1 <= CPU_GPU_MOMENTS && e.2 <= CPU_GPU_MOMENTS, "item {i}: {e:?}");
    }
    // A rule larger than a binding is a typed error, not a silent truncation.
    // 4096 points of dimension 8 are 128 KiB, twice the constrained binding.
    let b8 = batch(8, 2, 4, 2, 78);
    let (p, w) = Rule::GaussHermite { n: 2 }.points_and_weights_f32(8).unwrap();
    let many_p: Vec<f32> = p.iter().cycle().take(16 * p.len()).copied().collect();
    let many_w: Vec<f32> = w.iter().cycle().take(16 * w.len()).map(|v| v / 16.0).collect();
    assert!(matches!(gpu.softmax_moments_with(&b8.view(), &many_p, &many_w), Err(BelError::TooLarge { .. })));
}

/// Brute-force f64 moments on a dense grid in z (trapezoid over [-9, 9]^d against phi(z)).
fn dense_grid(b: &Batch, c: usize) -> (f64, Vec<f64>, Vec<f64>) {
    let d = b.dim;
    let g = b.gaussian(c);
    let log_g = b.log_factor(c);
    let m: usize = if d == 1 { 4001 } else { 601 };
    let h = 18.0 / (m - 1) as f64;
    let phi = |z: f64| (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt();
    let (mut s0, mut s1, mut s2) = (0.0, vec![0.0; d], vec![0.0; d * d]);
    let total = m.pow(d as u32);
    let mut x = vec![0.0; d];
    for idx in 0..total {
        let mut rest = idx;
        let mut z = vec![0.0; d];
        let mut w = 1.0;
        for zk in z.iter_mut() {
            let i = rest % m;
            rest /= m;
            *zk = -9.0 + h * i as f64;
            w *= phi(*zk) * h * if i == 0 || i == m - 1 { 0.5 } else { 1.0 };
        }
        for (i, xi) in x.iter_mut().enumerate() {
            *xi = g.mean()[i] + (0..=i).map(|k| g.chol()[i * d + k] * z[k]).sum::<f64>();
        }
        let e = w * log_g(&x).exp();
        s0 += e;
        for i in 0..d {
            s1[i] += e * x[i];
            for j in 0..d {
                s2[i * d + j] += e * x[i] * x[j];
            }
        }
    }
    let mean: Vec<f64> = s1.iter().map(|v| v / s0).collect();
    let cov = (0..d * d).map(|k| s2[k] / s0 - mean[k / d] * mean[k % d]).collect();
    (s0.ln(), mean, cov)
}

#[test]
fn moments_match_a_dense_grid_in_1d_and_2d() {
    let gpu = common::gpu();
    for (dim, rule) in [(1, Rule::GaussHermite { n: 40 }), (2, Rule::GaussHermite { n: 40 })] {
        let b = batch(dim, 3, 20, 5, 200 + dim as u64);
        let t = gpu.softmax_moments(&b.view(), &rule).unwrap();
        let mut worst = 0f64;
        for c in 0..20 {
            let (lz, mean, cov) = dense_grid(&b, c);
            let f64_rule = tilt_log(&b.gaussian(c), &rule, b.log_factor(c)).unwrap();
            let var = (0..dim).map(|i| cov[i * dim + i]).fold(0.0, f64::max);
            let tc = t.cov(c);
            let errs =
                [(f64::from(t.log_z[c]) - lz).abs() / (1.0 + lz.abs()), (f64_rule.log_z - lz).abs() / (1.0 + lz.abs())]
                    .into_iter()
                    .chain((0..dim).flat_map(|i| {
                        let s = 1.0 + mean[i].abs() + var.sqrt();
                        [(f64::from(t.mean(c)[i]) - mean[i]).abs() / s, (f64_rule.mean[i] - mean[i]).abs() / s]
                    }))
                    .chain(
                        tc.iter()
                            .zip(&f64_rule.cov)
                            .zip(&cov)
                            .flat_map(|((a, r), w)| [(f64::from(*a) - w).abs() / var, (r - w).abs() / var]),
                    );
            for e in errs {
                worst = worst.max(e);
            }
        }
        println!("dense grid vs {rule:?} dim {dim} (gpu f32 and f64 rule): worst {worst:.1e}");
        assert!(worst <= 1e-3, "dim {dim}: {worst}");
    }
}

#[test]
fn the_f32_twin_matches_the_f64_moment_matching() {
    let cpu = Engine::cpu();
    for (case, &(dim, classes, rule)) in CASES.iter().enumerate() {
        let b = batch(dim, classes, 200, 10, 300 + case as u64);
        let got = cpu.softmax_moments(&b.view(), &rule).unwrap();
        let kappas: Vec<f64> = (0..200).map(|c| cancellation(&b, c, &rule)).collect();
        let cs: Vec<usize> = (0..200).filter(|&c| kappas[c] <= ILL_POSED).collect();
        assert!(cs.len() >= 180, "{rule:?} dim {dim}: {} of 200 ill-posed", 200 - cs.len());
        let want = reference(&b, &rule, cs.iter().copied());
        let got = subset(&got, &cs);
        let mut worst = (0f64, 0f64, 0f64);
        for (i, &c) in cs.iter().enumerate() {
            assert_eq!(got.status[i], 0, "{rule:?} dim {dim} item {c}");
            let e = errors(&want, &got, i);
            let k = kappas[c];
            worst = (worst.0.max(e.0 / k), worst.1.max(e.1 / k), worst.2.max(e.2 / k));
        }
        println!(
            "f32 twin vs f64 {rule:?} dim {dim} K {classes}: worst (logZ, mean, cov) / cancellation \
             ({:.1e}, {:.1e}, {:.1e}), {} ill-posed skipped",
            worst.0,
            worst.1,
            worst.2,
            200 - cs.len()
        );
        assert!(worst.0 <= 2e-4 && worst.1 <= 2e-4 && worst.2 <= 2e-4, "{rule:?} dim {dim}: {worst:?}");
    }
}

#[test]
fn bad_components_get_a_status_and_bad_input_a_typed_error() {
    let rule = Rule::GaussHermite { n: 5 };
    for engine in [Engine::cpu(), common::gpu().clone()] {
        // Item 1's family overflows f32 logits (3e38 x 2); items 0 and 2 are unaffected.
        let mut b = batch(2, 2, 3, 2, 400);
        b.components[1].family = 1;
        b.components[0].family = 0;
        b.components[2].family = 0;
        b.families[6..10].copy_from_slice(&[3e38, 3e38, -3e38, -3e38]);
        let good = Engine::cpu().softmax_moments(&b.view(), &rule).unwrap();
        let t = engine.softmax_moments(&b.view(), &rule).unwrap();
        assert_eq!(t.status, vec![0, 1, 0], "{}", engine.describe());
        assert!(t.log_z.iter().chain(&t.means).chain(&t.covs).all(|v| v.is_finite()));
        assert_eq!(t.failure(1), Some(bel_host::ops::MomentsFailure::NonFinite));
        for c in [0, 2] {
            let e = errors(&good, &t, c);
            assert!(e.0 <= CPU_GPU_LOGZ && e.1 <= CPU_GPU_MOMENTS && e.2 <= CPU_GPU_MOMENTS);
        }
        // A negative total weight makes Z negative: a status, not a NaN log.
        let t = engine.softmax_moments_with(&b.view(), &[0.0, 0.0], &[-1.0]).unwrap();
        assert_eq!(t.status[0], 2);

        let v = b.view();
        let mut nan = b.means.clone();
        nan[0] = f32::NAN;
        let errs = [
            engine.softmax_moments(&SoftmaxBatch { dim: 9, ..v }, &rule).err(),
            engine.softmax_moments(&SoftmaxBatch { classes: 17, ..v }, &rule).err(),
            engine.softmax_moments(&SoftmaxBatch { means: &nan, ..v }, &rule).err(),
            engine.softmax_moments(&SoftmaxBatch { means: &b.means[1..], ..v }, &rule).err(),
            engine.softmax_moments(&SoftmaxBatch { families: &b.families[1..], ..v }, &rule).err(),
            engine.softmax_moments(&v, &Rule::GaussHermite { n: 65 }).err(),
            engine.softmax_moments_with(&v, &[0.0], &[1.0]).err(),
        ];
        for (i, e) in errs.iter().enumerate() {
            assert!(e.is_some(), "case {i} accepted on {}", engine.describe());
        }
        assert!(matches!(errs[5], Some(BelError::TooLarge { .. })));
        let mut out_of_range = b.components.clone();
        out_of_range[2].observed = 2;
        assert!(engine.softmax_moments(&SoftmaxBatch { components: &out_of_range, ..v }, &rule).is_err());
        out_of_range[2] = MomentsComponent { family: 2, observed: 0 };
        assert!(engine.softmax_moments(&SoftmaxBatch { components: &out_of_range, ..v }, &rule).is_err());
        let empty = SoftmaxBatch { means: &[], chols: &[], components: &[], ..v };
        assert!(engine.softmax_moments(&empty, &rule).unwrap().is_empty());
    }
}

#[test]
fn throughput_is_printed() {
    let rule = Rule::Stroud5;
    let b = batch(4, 4, 20_000, 16, 500);
    for engine in [Engine::cpu(), common::gpu().clone()] {
        engine.softmax_moments(&b.view(), &rule).unwrap();
        let t = std::time::Instant::now();
        engine.softmax_moments(&b.view(), &rule).unwrap();
        let s = t.elapsed().as_secs_f64();
        println!("{}: {rule:?} dim 4 K 4, 20000 components: {:.0} components/s", engine.describe(), 20_000.0 / s);
    }
}

#[test]
fn augmented_clg_on_gpu_matches_cpu() {
    use bel::pgm::ClgEvidence;
    use bel::pgm::infer::augmented;
    use bel::pgm::{AugmentedJunctionTree, Stop, crop};
    let net = crop();
    let evidence = ClgEvidence { discrete: vec![("Buy".into(), "yes".into())], ..ClgEvidence::default() };
    for (rule, in_tree) in
        [(Rule::GaussHermite { n: 10 }, false), (Rule::Unscented3, false), (Rule::GaussHermite { n: 10 }, true)]
    {
        let run = |engine: &Engine| {
            if in_tree {
                AugmentedJunctionTree::build(&net, &rule).unwrap().infer(engine, &evidence).unwrap()
            } else {
                augmented::infer(engine, &net, &evidence, &rule, Stop::default()).unwrap()
            }
        };
        let (cpu, gpu) = (run(&Engine::cpu()), run(common::gpu()));
        assert!((cpu.marginals[0][1] - gpu.marginals[0][1]).abs() < 1e-5, "{rule:?}: P(subsidy) {cpu:?} vs {gpu:?}");
        for x in 0..2 {
            assert!((cpu.mean[x] - gpu.mean[x]).abs() < 1e-4 * cpu.mean[x].abs().max(1.0), "{rule:?}: mean {x}");
            assert!((cpu.variance[x] - gpu.variance[x]).abs() < 1e-4 * cpu.variance[x].max(1.0), "{rule:?}: var {x}");
        }
        assert!((cpu.log_prob_evidence - gpu.log_prob_evidence).abs() < 1e-5);
    }
}

#[test]
fn augmented_junction_tree_on_gpu_matches_cpu_on_random_networks() {
    use bel::pgm::{AugmentedJunctionTree, RandomClg, random_augmented};
    let spec = RandomClg { discrete: 5, continuous: 8, states: 2, max_parents: 2, observed: 3 };
    let rule = Rule::GaussHermite { n: 8 };
    for seed in 1..=3 {
        let (net, evidence) = random_augmented(&spec, 3, seed).unwrap();
        let tree = AugmentedJunctionTree::build(&net, &rule).unwrap();
        let cpu = tree.infer(&Engine::cpu(), &evidence).unwrap();
        let gpu = tree.infer(common::gpu(), &evidence).unwrap();
        assert!(cpu.hypotheses > 1, "seed {seed}: the root has one configuration");
        let what = |s: &str| format!("seed {seed}: {s}");
        assert!((cpu.log_prob_evidence - gpu.log_prob_evidence).abs() < 1e-4, "{}", what("log P(e)"));
        for (c, g) in cpu.marginals.iter().flatten().zip(gpu.marginals.iter().flatten()) {
            assert!((c - g).abs() < 1e-4, "{}: {c} vs {g}", what("marginal"));
        }
        for x in 0..net.continuous_len() {
            let (c, g) = (cpu.mean[x], gpu.mean[x]);
            assert!((c - g).abs() < 1e-4 * c.abs().max(1.0), "{}: {c} vs {g}", what("mean"));
            let (c, g) = (cpu.variance[x], gpu.variance[x]);
            assert!((c - g).abs() < 1e-3 * c.max(1.0), "{}: {c} vs {g}", what("variance"));
        }
    }
}

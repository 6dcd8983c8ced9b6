//! Softmax sensors in hybrid DBNs (the bundled float switch): a reading tilts each history's
//! Gaussian as the augmented CLG network's enumeration tilts it, the particle filter converges
//! to the history filter, the switch tells a leak sooner than the meter alone, and sampled
//! readings follow the softmax.

use bel::Engine;
use bel::dbn::builders::float_switch;
use bel::dbn::hybrid::{HistoryFilter, HybridDbn, HybridSlice, HybridTracker, Rbpf};
use bel::pgm::infer::augmented::infer;
use bel::pgm::{ClgEvidence, Stop};
use bel::quadrature::Rule;

/// The sampled run of `seed`: the meter every step, the switch where `switch(t)`.
fn slices(net: &HybridDbn, seed: u64, steps: usize, switch: impl Fn(usize) -> bool) -> Vec<HybridSlice> {
    net.sample(seed, steps)
        .unwrap()
        .into_iter()
        .enumerate()
        .map(|(t, (d, x))| HybridSlice {
            discrete: vec![None, switch(t).then_some(d[1])],
            continuous: vec![None, Some(x[1])],
        })
        .collect()
}

/// A seed whose leak starts at step `onset` or later, with the switch reading `on` before it.
fn leaking_run(net: &HybridDbn, steps: usize) -> (u64, usize) {
    (1..500)
        .find_map(|seed| {
            let run = net.sample(seed, steps).unwrap();
            let onset = run.iter().position(|(d, _)| d[0] == 1)?;
            (onset >= 5 && onset + 10 < steps).then_some((seed, onset))
        })
        .expect("a seed with a leak in the middle")
}

/// With the switch read at the last step only, the history filter after each step equals the
/// augmented CLG network of the unrolled slices (hypotheses enumerated, the same Gauss-Hermite
/// rule): the leak's marginal, the level's moments and `ln P(evidence)`, to 1e-9. Both condition
/// every history's Gaussian on the meter exactly and tilt it once by the switch, so they agree
/// up to rounding; dropping the tilt would move `ln P(evidence)` by `ln E[P(switch | level)]`.
#[test]
fn a_reading_tilts_as_the_unrolled_augmented_network() {
    let net = float_switch();
    let (seed, onset) = leaking_run(&net, 30);
    for last in [onset - 1, onset + 2, onset + 6] {
        let run = slices(&net, seed, last + 1, |t| t == last);
        let mut f = HistoryFilter::new(&net, 10_000).unwrap();
        for s in &run {
            f.step(s).unwrap();
        }
        let aug = net.unroll_augmented(last + 1).unwrap();
        let switch = run[last].discrete[1].unwrap();
        let evidence = ClgEvidence {
            discrete: vec![(format!("HighSwitch_{last}"), ["off", "on"][switch].to_string())],
            soft: Vec::new(),
            continuous: run
                .iter()
                .enumerate()
                .map(|(t, s)| (format!("Outflow_{t}"), s.continuous[1].unwrap()))
                .collect(),
        };
        let exact = infer(&Engine::cpu(), &aug, &evidence, &Rule::GaussHermite { n: 7 }, Stop::default()).unwrap();
        let leak = aug.clg.discrete_index(&format!("Leak_{last}")).unwrap();
        let got = f.discrete_marginals();
        for (a, b) in got[0].iter().zip(&exact.marginals[leak]) {
            assert!((a - b).abs() < 1e-9, "step {last}: P(leak) {a} vs {b}");
        }
        let level = aug.clg.continuous_index(&format!("Level_{last}")).unwrap();
        let (mean, var) = f.continuous_moments();
        assert!((mean[0] - exact.mean[level]).abs() < 1e-9, "step {last}: {} vs {}", mean[0], exact.mean[level]);
        assert!((var[0] - exact.variance[level]).abs() < 1e-9, "step {last}: {} vs {}", var[0], exact.variance[level]);
        assert!((f.log_likelihood() - exact.log_prob_evidence).abs() < 1e-9, "step {last}");
    }
}

/// With the switch read every step, RBPF over 30 seeds of 300 particles is within five
/// standard errors of the history filter's leak marginal at every step: each particle tilts
/// its own history's Gaussian as the history filter does.
#[test]
fn the_particle_filter_converges_to_the_history_filter() {
    let net = float_switch();
    let (seed, _) = leaking_run(&net, 30);
    let run = slices(&net, seed, 30, |_| true);
    let mut exact = HistoryFilter::new(&net, 10_000).unwrap();
    let want: Vec<f64> = run
        .iter()
        .map(|s| {
            exact.step(s).unwrap();
            exact.discrete_marginals()[0][1]
        })
        .collect();
    let seeds = 30;
    let estimates: Vec<Vec<f64>> = (0..seeds)
        .map(|seed| {
            let mut f = Rbpf::new(&net, Engine::cpu(), 300, seed).unwrap();
            run.iter()
                .map(|s| {
                    f.step(s).unwrap();
                    f.discrete_marginals()[0][1]
                })
                .collect()
        })
        .collect();
    for (t, &p) in want.iter().enumerate() {
        let xs: Vec<f64> = estimates.iter().map(|e| e[t]).collect();
        let mean = xs.iter().sum::<f64>() / seeds as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (seeds - 1) as f64;
        let se = (var / seeds as f64).sqrt().max(1e-6);
        assert!((mean - p).abs() < 5.0 * se, "step {t}: {mean} vs {p} (se {se})");
    }
}

/// The switch is the sensor that tells the leak: a step after its onset the filter that reads
/// it is sure of the leak (P >= 0.9) while the meter alone is not (P <= 0.5; on the seed found,
/// 0.99 against 0.07); before the onset both say no leak.
#[test]
fn the_switch_tells_the_leak_sooner_than_the_meter() {
    let net = float_switch();
    let (seed, onset) = leaking_run(&net, 30);
    let p_leak = |switch: bool| -> Vec<f64> {
        let mut f = HistoryFilter::new(&net, 10_000).unwrap();
        slices(&net, seed, 30, |_| switch)
            .iter()
            .map(|s| {
                f.step(s).unwrap();
                f.discrete_marginals()[0][1]
            })
            .collect()
    };
    let (with, without) = (p_leak(true), p_leak(false));
    let at = onset + 1;
    assert!(with[at] >= 0.9 && without[at] <= 0.5, "step {at}: {} with the switch, {} without", with[at], without[at]);
    assert!(with[onset - 1] < 0.1 && without[onset - 1] < 0.1, "{} {}", with[onset - 1], without[onset - 1]);
}

/// Over many runs the first slice's switch is on as often as `E[sigmoid(5 (Level - 9))]`
/// under the level's prior N(10, 0.04), and readings are reproducible from the seed.
#[test]
fn sampled_readings_follow_the_softmax() {
    let net = float_switch();
    let runs = 4000;
    let on = (0..runs).filter(|&seed| net.sample(seed, 1).unwrap()[0].0[1] == 1).count() as f64 / runs as f64;
    // E[sigmoid(5 (L - 9))], L ~ N(10, 0.2^2), by a fine midpoint sum over +-8 sd.
    let n = 4000;
    let want: f64 = (0..n)
        .map(|i| {
            let z = -8.0 + 16.0 * (i as f64 + 0.5) / n as f64;
            let l = 10.0 + 0.2 * z;
            (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt() * (16.0 / n as f64)
                / (1.0 + (-5.0 * (l - 9.0)).exp())
        })
        .sum();
    let se = (want * (1.0 - want) / runs as f64).sqrt();
    assert!((on - want).abs() < 5.0 * se, "{on} vs {want} (se {se})");
    assert_eq!(net.sample(9, 20).unwrap(), net.sample(9, 20).unwrap());
}

/// A reading of a state out of range is an error naming the sensor, and so is a slice without
/// an entry for it; the plain CLG unrolling refuses the sensor.
#[test]
fn bad_readings_are_errors() {
    let net = float_switch();
    let mut f = HistoryFilter::new(&net, 100).unwrap();
    let err = f.step(&HybridSlice { discrete: vec![None, Some(2)], continuous: vec![None, None] }).unwrap_err();
    assert!(err.to_string().contains("state 2 of HighSwitch is out of range"), "{err}");
    let err = f.step(&HybridSlice { discrete: vec![None], continuous: vec![None, None] }).unwrap_err();
    assert!(err.to_string().contains("needs 2 discrete and 2 continuous entries"), "{err}");
    let err = net.unroll(2).unwrap_err().to_string();
    assert!(err.contains("HighSwitch is a softmax sensor, which a CLG network cannot hold"), "{err}");
}

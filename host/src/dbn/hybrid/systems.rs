//! A linear hybrid DBN's continuous slice as one linear-Gaussian system per combination of
//! the CPDs' rows: `x_t = A x_{t-1} + b + N(0, Q)` over every continuous variable, the form
//! the Kalman kernel ([`bel_kernels::kalman`]) takes. The CPDs regress each variable on its
//! previous-slice and current-slice parents; taken in topological order each row of `A` and
//! `b` is its own coefficients plus its current parents' rows, and `Q = L diag(v) L^T` with
//! `L = (I - B)^-1` built the same way (`B` the current-slice coefficients, `v` the CPD
//! variances). Systems are built once per row combination the filter meets, in f64, and
//! packed as f32.
//!
//! A model with a nonlinear term has no fixed system: its linearisation depends on each
//! hypothesis's moments, so [`Systems::of`] declines it and the filters take the host path.
//! Softmax sensors do not change the system: they tilt each item's conditioned Gaussian
//! afterwards, on the host ([`super::hypothesis::tilt_slice`]).

use std::collections::HashMap;

use bel_kernels::kalman::system_len;

use super::model::{GaussianCpd, HybridDbn};

/// The systems met so far, packed for the kernel.
#[derive(Clone, Debug)]
pub(crate) struct Systems {
    /// Per CPD set (the prior's, the transition's): row combination to system index.
    index: [HashMap<Vec<usize>, u32>; 2],
    /// Per CPD set: a slice's discrete states, as one mixed-radix number, to system index
    /// (a filter asks once per particle and step; this spares building the rows each time).
    by_states: [HashMap<u64, u32>; 2],
    /// Whether every joint discrete state has a mixed-radix number below 2^64.
    radix: bool,
    packed: Vec<f32>,
    orders: [Vec<usize>; 2],
    cards: Vec<usize>,
}

impl Systems {
    /// `None` when a CPD of `net` has a nonlinear term.
    pub fn of(net: &HybridDbn) -> Option<Systems> {
        let linear = |c: &GaussianCpd| c.nonlinear.iter().all(Option::is_none);
        if !net.continuous.iter().all(|v| linear(&v.prior) && linear(&v.transition)) {
            return None;
        }
        Some(Systems {
            index: [HashMap::new(), HashMap::new()],
            by_states: [HashMap::new(), HashMap::new()],
            radix: net.discrete.cardinalities().iter().try_fold(1u64, |p, &k| p.checked_mul(k as u64)).is_some(),
            packed: Vec::new(),
            orders: [net.continuous_order(false), net.continuous_order(true)],
            cards: net.discrete.cardinalities(),
        })
    }

    /// Every system met so far: `A`, `b`, `Q` of each, [`system_len`] floats apart.
    pub fn packed(&self) -> &[f32] {
        &self.packed
    }

    /// The index of the system of a slice whose discrete states are `d` (the prior's CPDs
    /// unless `transition`), building it on first use.
    pub fn index_of_states(&mut self, net: &HybridDbn, d: &[usize], transition: bool) -> u32 {
        if !self.radix {
            return self.index(net, self.rows(net, d, transition), transition);
        }
        let key = d.iter().zip(&self.cards).fold(0u64, |acc, (&s, &k)| acc * k as u64 + s as u64);
        let which = usize::from(transition);
        if let Some(&i) = self.by_states[which].get(&key) {
            return i;
        }
        let i = self.index(net, self.rows(net, d, transition), transition);
        self.by_states[which].insert(key, i);
        i
    }

    /// The CPD rows a slice whose discrete states are `d` takes (the prior's CPDs unless
    /// `transition`): the key of its system.
    pub fn rows(&self, net: &HybridDbn, d: &[usize], transition: bool) -> Vec<usize> {
        let cpd = |c: usize| if transition { &net.continuous[c].transition } else { &net.continuous[c].prior };
        (0..net.continuous.len()).map(|c| cpd(c).row(&self.cards, d)).collect()
    }

    /// The index of the system of CPD rows `rows` ([`Systems::rows`]), building it on first use.
    pub fn index(&mut self, net: &HybridDbn, rows: Vec<usize>, transition: bool) -> u32 {
        let which = usize::from(transition);
        if let Some(&i) = self.index[which].get(&rows) {
            return i;
        }
        let next = (self.index[0].len() + self.index[1].len()) as u32;
        let system = build(net, &rows, &self.orders[which], transition);
        self.packed.extend(system.iter().map(|&x| x as f32));
        self.index[which].insert(rows, next);
        next
    }
}

/// `A`, `b` and `Q` (row-major, f64) of the slice whose CPDs take rows `rows`, its variables
/// in topological `order`.
pub(crate) fn build(net: &HybridDbn, rows: &[usize], order: &[usize], transition: bool) -> Vec<f64> {
    let n = net.continuous.len();
    let (mut a, mut b, mut l) = (vec![0.0; n * n], vec![0.0; n], vec![0.0; n * n]);
    let mut v = vec![0.0; n];
    for &c in order {
        let cpd = net.continuous[c].cpd(transition);
        let lg = &cpd.table[rows[c]];
        let (alpha, beta) = lg.coefficients.split_at(cpd.previous.len());
        l[c * n + c] = 1.0;
        b[c] = lg.intercept;
        for (&p, &w) in cpd.previous.iter().zip(alpha) {
            a[c * n + p] += w;
        }
        for (&q, &w) in cpd.current.iter().zip(beta) {
            b[c] += w * b[q];
            for k in 0..n {
                a[c * n + k] += w * a[q * n + k];
                l[c * n + k] += w * l[q * n + k];
            }
        }
        v[c] = lg.variance;
    }
    let mut q = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            q[i * n + j] = (0..n).map(|k| l[i * n + k] * v[k] * l[j * n + k]).sum();
        }
    }
    let mut out = Vec::with_capacity(system_len(n));
    out.extend(a);
    out.extend(b);
    out.extend(q);
    out
}

#[cfg(test)]
mod tests {
    use bel_kernels::kalman::{EMPTY, state_len};

    use super::*;
    use crate::dbn::builders::{manoeuvring_target, random_hybrid, two_tanks};
    use crate::dbn::hybrid::hypothesis::{Hypothesis, continuous_step};
    use crate::dbn::hybrid::model::HybridSlice;
    use crate::ops::KalmanBatch;
    use crate::runtime::Engine;

    /// The f32 Kalman kernel against each model's system equals the f64 host step
    /// (`continuous_step`) to f32 precision: the predicted and conditioned moments, and the
    /// evidence's log-density formed from the innovations. Over two slices of every discrete
    /// assignment of the target, the tanks and 4 random linear hybrid 2TBNs.
    #[test]
    fn the_kernel_step_is_the_host_step() {
        let mut nets = vec![manoeuvring_target(), two_tanks()];
        nets.extend((1..=4).map(|seed| random_hybrid(seed, 2, 4)));
        for net in &nets {
            let nc = net.continuous.len();
            let mut systems = Systems::of(net).expect("linear");
            let run = net.sample(3, 2).unwrap();
            let cards = net.discrete.cardinalities();
            let slice = |t: usize| HybridSlice {
                discrete: vec![None; cards.len()],
                continuous: net.continuous.iter().zip(&run[t].1).map(|(c, &x)| c.observed.then_some(x)).collect(),
            };
            let orders = [net.continuous_order(false), net.continuous_order(true)];
            let mut d = vec![0usize; cards.len()];
            let mut met = std::collections::HashSet::new();
            loop {
                let mut h = Hypothesis::empty();
                for (t, order) in orders.iter().enumerate() {
                    let ev = slice(t);
                    let transition = t > 0;
                    let (mean, cov, log_density) = continuous_step(net, &h, &d, order, &ev, transition).unwrap();
                    let state: Vec<f32> = if transition {
                        h.mean.iter().chain(&h.cov).map(|&x| x as f32).collect()
                    } else {
                        vec![0.0; state_len(nc)]
                    };
                    let observed: Vec<(u32, f32)> =
                        ev.continuous.iter().enumerate().filter_map(|(c, v)| v.map(|v| (c as u32, v as f32))).collect();
                    let idx: Vec<u32> = observed.iter().map(|o| o.0).chain([EMPTY]).collect();
                    let val: Vec<f32> = observed.iter().map(|o| o.1).chain([0.0]).collect();
                    let sys = systems.index_of_states(net, &d, transition);
                    met.insert((transition, systems.rows(net, &d, transition)));
                    let out = Engine::cpu()
                        .kalman_step(&KalmanBatch {
                            dim: nc,
                            systems: systems.packed(),
                            system_of: &[sys],
                            states: &state,
                            observed: idx.len(),
                            obs_index: &idx,
                            obs_value: &val,
                        })
                        .unwrap();
                    let scale = mean.iter().chain(&cov).fold(1.0f64, |m, x| m.max(x.abs()));
                    for (k, (&want, &got)) in mean.iter().chain(&cov).zip(&out.states).enumerate() {
                        assert!(
                            (want - f64::from(got)).abs() < 2e-5 * scale,
                            "{} d {d:?} t {t} entry {k}: {want} vs {got}",
                            net.discrete.name
                        );
                    }
                    let ld: f64 = out.innovations[..observed.len()]
                        .iter()
                        .map(|&[r, s]| {
                            let (r, s) = (f64::from(r), f64::from(s));
                            -0.5 * (r * r / s + s.ln() + (2.0 * std::f64::consts::PI).ln())
                        })
                        .sum();
                    assert!((ld - log_density).abs() < 1e-3 * log_density.abs().max(1.0), "{ld} vs {log_density}");
                    assert_eq!(out.innovations[observed.len()], [0.0, 0.0], "an empty slot is left alone");
                    h = Hypothesis { mean, cov, ..Hypothesis::empty() };
                }
                // The next discrete assignment, the last variable fastest.
                let Some(v) = (0..cards.len()).rev().find(|&v| d[v] + 1 < cards[v]) else { break };
                d[v] += 1;
                d[v + 1..].iter_mut().for_each(|s| *s = 0);
            }
            // One system per combination of CPD rows met, however many assignments share it.
            assert_eq!(systems.packed().len(), met.len() * system_len(nc), "{}", net.discrete.name);
        }
        let plant = crate::diagnosis::plant(&crate::diagnosis::PlantConfig::default()).unwrap();
        assert!(Systems::of(&plant.net).is_none(), "the plant's reaction rate is nonlinear");
    }
}

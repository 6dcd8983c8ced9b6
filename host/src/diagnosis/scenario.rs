//! Seeded plant runs with faults injected at given steps and the ground truth: the slow state
//! sampled from the plant's own CPDs given the true faults and mode, the recycle loop's
//! pressures integrated at a step 100 times finer than the slow one ([`FastLoop::integrate`])
//! whatever the tracker's [`TimeScales`](super::plant::TimeScales), and the sensors read from
//! them. The sequences are what `bel track` reads: the mode and the sensors as evidence, every
//! variable's value as truth.

use bel_kernels::philox;

use super::fast_loop::FastLoop;
use super::plant::{Fault, PRESSURE_VARIANCE, Plant};
use crate::dbn::hybrid::HybridSlice;
use crate::dbn::hybrid::sequences::HybridSequence;
use crate::runtime::{Result, invalid, limits};

/// Fine integration steps per slow step.
pub const FINE_STEPS: usize = 100;
/// Seconds per slow step.
pub const SLOW_STEP_S: f64 = 10.0;

/// One run: its length, the faults that start (at the given step, for good) and the steps in
/// hold mode.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub steps: usize,
    pub faults: Vec<(Fault, usize)>,
    /// `[start, end)` of the hold windows.
    pub hold: Vec<(usize, usize)>,
}

impl Scenario {
    /// The seed's Figure 5: the heater shuts down at step 11 of 25.
    pub fn heater_shutdown() -> Scenario {
        Scenario { name: "heater_shutdown".into(), steps: 25, faults: vec![(Fault::Heater, 11)], hold: vec![] }
    }

    /// The named set: a heater shutdown, a slow compressor degradation, a pressure sensor bias,
    /// two simultaneous faults, and two runs without faults (one with a hold window, whose
    /// cooling a tracker must not take for a shutdown); `steps` long, the faults (and the hold)
    /// starting at step 11 as in Figure 5 when the run has 20 steps or more, at a third of it
    /// otherwise.
    pub fn standard(steps: usize) -> Vec<Scenario> {
        let at = if steps >= 20 { 11 } else { (steps / 3).max(1) };
        let one = |name: &str, f: Fault| Scenario { name: name.into(), steps, faults: vec![(f, at)], hold: vec![] };
        vec![
            one("heater_shutdown", Fault::Heater),
            one("compressor_degradation", Fault::Compressor),
            one("pressure_sensor_bias", Fault::PressureSensor),
            Scenario {
                name: "flow_controller_and_thermocouple".into(),
                steps,
                faults: vec![(Fault::FlowController, at), (Fault::Thermocouple, at)],
                hold: vec![],
            },
            Scenario { name: "nominal".into(), steps, faults: vec![], hold: vec![] },
            Scenario { name: "nominal_with_hold".into(), steps, faults: vec![], hold: vec![(at, (2 * at).min(steps))] },
        ]
    }

    /// A seeded scenario over the faults `available`: a quarter without faults (half of those
    /// with a hold window), half with one fault, a quarter with two starting together, at a
    /// step drawn from `[steps / 5, steps - 6]`.
    pub fn random(seed: u64, steps: usize, available: &[Fault]) -> Scenario {
        let mut rng = philox::Sequence::new(seed ^ 0x7363_656e_6172_696f);
        let mut pick = |n: usize| ((rng.uniform() * n as f64) as usize).min(n.saturating_sub(1));
        let kind = pick(4);
        let lo = steps / 5;
        let onset = lo + pick(steps.saturating_sub(6).max(lo + 1) - lo);
        let count = match kind {
            0 => 0,
            3 if available.len() >= 2 => 2,
            _ => usize::from(!available.is_empty()),
        };
        let mut faults: Vec<(Fault, usize)> = Vec::new();
        while faults.len() < count {
            let f = available[pick(available.len())];
            if !faults.iter().any(|(g, _)| *g == f) {
                faults.push((f, onset));
            }
        }
        let hold = if kind == 0 && pick(2) == 1 { vec![(onset, (onset + 6).min(steps))] } else { vec![] };
        let name = if faults.is_empty() {
            "nominal".to_string()
        } else {
            faults.iter().map(|(f, _)| f.name()).collect::<Vec<_>>().join("+")
        };
        Scenario { name: format!("{name}@{onset}#{seed}"), steps, faults, hold }
    }

    /// Whether fault `f` is on at step `t`.
    pub fn on(&self, f: Fault, t: usize) -> bool {
        self.faults.iter().any(|&(g, s)| g == f && t >= s)
    }

    pub fn hold_at(&self, t: usize) -> bool {
        self.hold.iter().any(|&(a, b)| (a..b).contains(&t))
    }
}

/// The run of `scenario` on `plant` with noise from `seed`. Errors on a fault the plant does
/// not model, a run of no steps or one past the sequence limit.
pub fn simulate(plant: &Plant, scenario: &Scenario, seed: u64) -> Result<HybridSequence> {
    let net = &plant.net;
    if let Some((f, _)) = scenario.faults.iter().find(|(f, _)| !plant.config.faults.contains(f)) {
        return Err(invalid(format!("scenario {}: the plant does not model the {} fault", scenario.name, f.name())));
    }
    if scenario.steps == 0 {
        return Err(invalid(format!("scenario {} has no steps", scenario.name)));
    }
    limits::STEPS.check_usize(scenario.steps, "a plant scenario")?;
    let at = |name: &str| net.continuous_index(name).expect("the plant names it");
    let (ps, pd) = (at("Ps"), at("Pd"));
    let inputs = [at("Eta"), at("FCO2"), at("FH2")];
    let fast: &FastLoop = &plant.fast;
    let cards = net.discrete.cardinalities();
    let nd = cards.len();
    let mut rng = philox::Sequence::new(seed);
    let orders = [net.continuous_order(false), net.continuous_order(true)];
    let mut seq = HybridSequence::default();
    let mut prev: Vec<f64> = Vec::new();
    let mut pressures = [0.0; 2];
    for t in 0..scenario.steps {
        let mut d: Vec<usize> = plant.config.faults.iter().map(|&f| usize::from(scenario.on(f, t))).collect();
        d.push(usize::from(scenario.hold_at(t)));
        let stuck = scenario.on(Fault::RecycleValve, t);
        let mut x = vec![0.0; net.continuous.len()];
        for &c in &orders[usize::from(t > 0)] {
            let var = &net.continuous[c];
            let cpd = if t == 0 { &var.prior } else { &var.transition };
            let row = cpd.row(&cards, &d);
            let pressure = c == ps || c == pd;
            let sd = if pressure { PRESSURE_VARIANCE.sqrt() } else { cpd.table[row].variance.sqrt() };
            let noise = sd * rng.normal();
            x[c] = if pressure {
                if c == ps {
                    let u = inputs.map(|i| x[i]);
                    pressures = if t == 0 {
                        let (m, o) = fast.equilibrium(stuck);
                        [0, 1].map(|i| o[i] + (0..3).map(|k| m[i][k] * u[k]).sum::<f64>())
                    } else {
                        fast.integrate(pressures, u, stuck, SLOW_STEP_S, FINE_STEPS)
                    };
                }
                pressures[usize::from(c == pd)] + noise
            } else {
                cpd.mean(row, &cpd.parent_values(&prev, &x)) + noise
            };
        }
        let evidence = HybridSlice {
            discrete: (0..nd).map(|v| net.discrete.variables[v].observed.then_some(d[v])).collect(),
            continuous: net.continuous.iter().zip(&x).map(|(c, &v)| c.observed.then_some(v)).collect(),
        };
        seq.evidence.push(evidence);
        seq.truth.push(HybridSlice {
            discrete: d.iter().map(|&s| Some(s)).collect(),
            continuous: x.iter().map(|&v| Some(v)).collect(),
        });
        prev = x;
    }
    Ok(seq)
}

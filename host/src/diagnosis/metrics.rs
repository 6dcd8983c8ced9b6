//! How well a tracker diagnosed a run: detection delay, false alarms, isolation and the error
//! of the key continuous states, against the scenario's truth.

use super::plant::{Fault, Plant};
use super::scenario::Scenario;
use crate::dbn::hybrid::run::Track;
use crate::dbn::hybrid::sequences::HybridSequence;

/// A fault is reported when its posterior probability exceeds this.
pub const ALARM: f64 = 0.5;

/// The continuous states whose error is reported: the compressor's efficiency, the two node
/// pressures, the reaction's temperature (the middle zone) and the reaction rate.
pub fn key_states(plant: &Plant) -> Vec<(String, usize)> {
    let names = ["Eta".to_string(), "Ps".into(), "Pd".into(), format!("T{}", plant.mid_zone + 1), "R".into()];
    names.into_iter().map(|n| (n.clone(), plant.net.continuous_index(&n).expect("the plant names it"))).collect()
}

/// One tracker's diagnosis of one run.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    /// Per injected fault, in the scenario's order: the steps from its onset to the first step
    /// with P(fault) > [`ALARM`], `None` when it never came.
    pub delays: Vec<Option<usize>>,
    /// Whether some fault not present was reported at some step.
    pub false_alarm: bool,
    /// Whether the faults reported at the last step are exactly those present.
    pub isolated: bool,
    /// RMS error of each [`key_states`] entry's filtered mean over the run.
    pub rms: Vec<f64>,
}

/// `track`'s outcome on `scenario`, run as `seq`.
pub fn outcome(plant: &Plant, scenario: &Scenario, seq: &HybridSequence, track: &Track) -> Outcome {
    let faults = &plant.config.faults;
    let p = |t: usize, f: Fault| {
        let v = faults.iter().position(|g| *g == f).expect("the plant models it");
        track.marginals[t][v][1]
    };
    let steps = track.marginals.len();
    let delays = scenario
        .faults
        .iter()
        .map(|&(f, onset)| (onset..steps).find(|&t| p(t, f) > ALARM).map(|t| t - onset))
        .collect();
    let false_alarm = (0..steps).any(|t| faults.iter().any(|&f| !scenario.on(f, t) && p(t, f) > ALARM));
    let last = steps.saturating_sub(1);
    let isolated = steps > 0 && faults.iter().all(|&f| (p(last, f) > ALARM) == scenario.on(f, last));
    let rms = key_states(plant)
        .iter()
        .map(|&(_, c)| {
            let sq: f64 =
                (0..steps).map(|t| (track.means[t][c] - seq.truth[t].continuous[c].unwrap_or(f64::NAN)).powi(2)).sum();
            (sq / steps.max(1) as f64).sqrt()
        })
        .collect();
    Outcome { delays, false_alarm, isolated, rms }
}

/// Outcomes summed over runs.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Summary {
    pub runs: usize,
    /// Mean delay over the faults detected, and the share of injected faults detected.
    pub mean_delay: Option<f64>,
    pub detected: f64,
    /// The share of runs without faults that raised an alarm.
    pub false_alarm_rate: Option<f64>,
    pub isolation: f64,
    pub rms: Vec<f64>,
}

/// The summary of `outcomes`, `faulty[i]` telling whether run `i` had a fault.
pub fn summarise(outcomes: &[Outcome], faulty: &[bool]) -> Summary {
    let delays: Vec<Option<usize>> = outcomes.iter().flat_map(|o| o.delays.iter().copied()).collect();
    let found: Vec<usize> = delays.iter().flatten().copied().collect();
    let clean: Vec<&Outcome> = outcomes.iter().zip(faulty).filter(|(_, f)| !**f).map(|(o, _)| o).collect();
    let n = outcomes.len().max(1) as f64;
    let k = outcomes.first().map_or(0, |o| o.rms.len());
    Summary {
        runs: outcomes.len(),
        mean_delay: (!found.is_empty()).then(|| found.iter().sum::<usize>() as f64 / found.len() as f64),
        detected: if delays.is_empty() { 1.0 } else { found.len() as f64 / delays.len() as f64 },
        false_alarm_rate: (!clean.is_empty())
            .then(|| clean.iter().filter(|o| o.false_alarm).count() as f64 / clean.len() as f64),
        isolation: outcomes.iter().filter(|o| o.isolated).count() as f64 / n,
        rms: (0..k).map(|i| (outcomes.iter().map(|o| o.rms[i] * o.rms[i]).sum::<f64>() / n).sqrt()).collect(),
    }
}

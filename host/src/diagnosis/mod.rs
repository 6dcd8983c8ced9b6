//! Fault diagnosis on an RWGS-like plant (the seed's section 1.3): the plant as a hybrid 2TBN
//! of 8 discrete and 176 continuous variables per slice ([`plant`]), its fast pressure loop
//! and the fixed point that brings the fast time scale into each slow step ([`fast_loop`]),
//! seeded runs with injected faults and their truth ([`scenario`]), and the measures of a
//! diagnosis ([`metrics`]). The trackers are the hybrid DBN filters of
//! [`crate::dbn::hybrid`].

pub mod fast_loop;
pub mod metrics;
pub mod plant;
pub mod scenario;

pub use fast_loop::FastLoop;
pub use metrics::{ALARM, Outcome, Summary, key_states, outcome, summarise};
pub use plant::{Fault, MAX_ZONES, Plant, PlantConfig, TimeScales, plant};
pub use scenario::{FINE_STEPS, SLOW_STEP_S, Scenario, simulate};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Engine;
    use crate::dbn::hybrid::run::{Method, Track, track};

    fn small() -> Plant {
        plant(&PlantConfig { zones: 9, ..PlantConfig::default() }).unwrap()
    }

    fn run(plant: &Plant, scenario: &Scenario, method: &str, seed: u64) -> (Outcome, Track) {
        let seq = simulate(plant, scenario, seed).unwrap();
        let t = track(&plant.net, &method.parse::<Method>().unwrap(), &Engine::cpu(), 1, &seq.evidence).unwrap();
        (outcome(plant, scenario, &seq, &t), t)
    }

    #[test]
    fn a_run_gives_the_sensors_as_evidence_and_everything_as_truth() {
        let p = small();
        let s = Scenario { faults: vec![(Fault::RecycleValve, 4)], ..Scenario::standard(8)[4].clone() };
        let seq = simulate(&p, &s, 3).unwrap();
        assert_eq!((seq.evidence.len(), seq.truth.len()), (8, 8));
        let valve = p.config.faults.iter().position(|f| *f == Fault::RecycleValve).unwrap();
        for (t, (e, tr)) in seq.evidence.iter().zip(&seq.truth).enumerate() {
            assert_eq!(tr.discrete[valve], Some(usize::from(t >= 4)));
            assert!(e.discrete[..7].iter().all(Option::is_none) && e.discrete[7] == Some(0));
            for (c, var) in p.net.continuous.iter().enumerate() {
                assert_eq!(e.continuous[c].is_some(), var.observed, "{}", var.name);
            }
        }
        // The stuck valve lowers the suction pressure to the new equilibrium within a step.
        let ps = p.net.continuous_index("Ps").unwrap();
        let (before, after) = (seq.truth[3].continuous[ps].unwrap(), seq.truth[5].continuous[ps].unwrap());
        assert!((115.0..125.0).contains(&before) && (55.0..80.0).contains(&after), "{before} -> {after}");
        // Same seed, same run.
        assert_eq!(simulate(&p, &s, 3).unwrap(), seq);
    }

    #[test]
    fn runs_the_plant_cannot_have_are_refused() {
        let reduced = plant(&PlantConfig::reduced()).unwrap();
        let s = Scenario::standard(10)[1].clone();
        assert!(simulate(&reduced, &s, 1).unwrap_err().to_string().contains("Compressor"));
        let empty = Scenario { steps: 0, ..Scenario::heater_shutdown() };
        assert!(simulate(&reduced, &empty, 1).unwrap_err().to_string().contains("no steps"));
    }

    #[test]
    fn the_tracker_finds_a_heater_shutdown_a_step_after_it_and_not_a_hold() {
        let p = small();
        let (o, t) = run(&p, &Scenario::heater_shutdown(), "hybrid:5:succ=8", 1);
        // The heater's power is not measured: the bed's cooling shows at step 12.
        assert_eq!(o.delays, vec![Some(1)], "{:?}", t.marginals.iter().map(|m| m[0][1]).collect::<Vec<_>>());
        assert!(!o.false_alarm && o.isolated);
        let hold = Scenario::standard(24).into_iter().find(|s| s.name == "nominal_with_hold").unwrap();
        let (o, _) = run(&p, &hold, "hybrid:5:succ=8", 2);
        assert!(!o.false_alarm && o.isolated && o.delays.is_empty());
    }

    #[test]
    fn healthy_readings_that_happen_to_agree_are_not_a_stuck_thermocouple() {
        // Two fault-free runs of the 200-scenario bench where hybrid:3 took two close
        // successive readings of the middle thermocouple for a stuck one (P = 0.93 at step
        // 15, 0.83 at step 2) while the stuck model allowed 0.1 °C of noise.
        let p = plant(&PlantConfig::default()).unwrap();
        let v = p.config.faults.iter().position(|f| *f == Fault::Thermocouple).unwrap();
        for (seed, through) in [(66, 17), (93, 4)] {
            let s = Scenario::random(seed, 30, &p.config.faults);
            assert!(s.faults.is_empty(), "{}", s.name);
            let seq = simulate(&p, &s, seed).unwrap();
            let t = track(&p.net, &"hybrid:3:succ=8".parse().unwrap(), &Engine::cpu(), 1, &seq.evidence[..through])
                .unwrap();
            let worst = t.marginals.iter().map(|m| m[v][1]).fold(0.0, f64::max);
            assert!(worst < 0.5, "seed {seed}: P(thermocouple stuck) reached {worst}");
        }
    }

    #[test]
    fn every_standard_fault_is_found_and_isolated() {
        let p = small();
        for s in Scenario::standard(24) {
            let (o, _) = run(&p, &s, "hybrid:5:succ=8", 5);
            assert!(o.delays.iter().all(|d| d.is_some_and(|d| d <= 4)), "{}: {:?}", s.name, o.delays);
            assert!(o.isolated && !o.false_alarm, "{}: {o:?}", s.name);
        }
    }

    #[test]
    fn the_fixed_point_tracks_the_fine_simulation_better_than_the_cut_loop() {
        let fixed = small();
        let lagged = plant(&PlantConfig { time_scales: TimeScales::Lagged, ..fixed.config.clone() }).unwrap();
        let runs: Vec<Scenario> = Scenario::standard(20).into_iter().take(4).collect();
        let (mut with, mut without) = (0.0, 0.0);
        for (i, s) in runs.iter().enumerate() {
            // The truth is the same fine-step simulation for both trackers.
            let seq = simulate(&fixed, s, 10 + i as u64).unwrap();
            assert!(seq == simulate(&lagged, s, 10 + i as u64).unwrap(), "{}: the two plants simulate alike", s.name);
            for (p, sum) in [(&fixed, &mut with), (&lagged, &mut without)] {
                let t = track(&p.net, &"hybrid:5:succ=8".parse().unwrap(), &Engine::cpu(), 1, &seq.evidence).unwrap();
                let o = outcome(p, s, &seq, &t);
                *sum += o.rms[1] + o.rms[2];
            }
        }
        assert!(with < 0.75 * without, "RMS of Ps + Pd: {with} with the fixed point, {without} without");
    }

    #[test]
    fn on_the_reduced_plant_the_tracker_is_the_exact_filter() {
        let p = plant(&PlantConfig::reduced()).unwrap();
        let seq = simulate(&p, &Scenario::heater_shutdown(), 1).unwrap();
        let exact = track(&p.net, &Method::Exact, &Engine::cpu(), 1, &seq.evidence).unwrap();
        let hybrid = track(&p.net, &"hybrid:10:succ=8".parse().unwrap(), &Engine::cpu(), 1, &seq.evidence).unwrap();
        for (e, h) in exact.marginals.iter().zip(&hybrid.marginals) {
            assert!((e[0][1] - h[0][1]).abs() < 1e-3, "{} vs {}", e[0][1], h[0][1]);
        }
        assert!(exact.marginals[12][0][1] > 0.9 && exact.marginals[10][0][1] < 0.1);
    }

    #[test]
    fn the_measures_read_the_marginals_against_the_scenario() {
        let p =
            plant(&PlantConfig { zones: 1, faults: vec![Fault::Heater, Fault::Compressor], ..PlantConfig::default() })
                .unwrap();
        let s = Scenario { name: "t".into(), steps: 5, faults: vec![(Fault::Heater, 2)], hold: vec![] };
        let seq = simulate(&p, &s, 1).unwrap();
        let nc = p.net.continuous.len();
        let probs = [[0.0, 0.1], [0.0, 0.6], [0.2, 0.0], [0.7, 0.0], [0.9, 0.4]];
        let track = Track {
            marginals: probs
                .iter()
                .map(|r| vec![vec![1.0 - r[0], r[0]], vec![1.0 - r[1], r[1]], vec![1.0, 0.0]])
                .collect(),
            means: seq.truth.iter().map(|t| t.continuous.iter().map(|v| v.unwrap() + 1.0).collect()).collect(),
            variances: vec![vec![1.0; nc]; 5],
            ..Track::default()
        };
        let o = outcome(&p, &s, &seq, &track);
        assert_eq!(o.delays, vec![Some(1)]);
        assert!(o.false_alarm, "the compressor at step 1");
        assert!(o.isolated);
        assert!(o.rms.iter().all(|r| (r - 1.0).abs() < 1e-12));
        let sum = summarise(&[o.clone(), Outcome { delays: vec![], false_alarm: false, ..o }], &[true, false]);
        assert_eq!((sum.mean_delay, sum.detected, sum.false_alarm_rate), (Some(1.0), 1.0, Some(0.0)));
    }
}

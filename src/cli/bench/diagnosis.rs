//! `bel bench diagnosis`: the hybrid trackers on seeded runs of the RWGS-like plant
//! (`bel::diagnosis`): detection delay, false alarms on runs without faults, isolation, the
//! error of the key continuous states and seconds per step, per method; with `--sizes`, the
//! cost per step against the plant's size instead.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use serde::Serialize;

use bel::dbn::hybrid::run::{self as hybrid_run, Method};
use bel::diagnosis::{self, Plant, PlantConfig, Scenario, TimeScales, outcome, summarise};

use super::{CliResult, machine, write_outputs};
use crate::cli::CliError;

#[derive(Args, Debug)]
pub struct DiagnosisBenchArgs {
    /// Seeded scenarios (`Scenario::random` with seeds 1..N: a quarter without faults).
    #[arg(long, default_value_t = 200)]
    scenarios: usize,
    /// Slow steps per scenario.
    #[arg(long, default_value_t = 30)]
    steps: usize,
    /// Bed zones: 77 is the seed's 8 + 176 variables.
    #[arg(long, default_value_t = 77)]
    zones: usize,
    /// Trackers, as `bel track --method` takes them; `decompose=components` factors the
    /// belief state by the plant's three components.
    #[arg(long, value_delimiter = ',', default_values_t = ["hybrid:3:succ=8", "prune:3:succ=8", "hybrid:10:succ=8", "prune:10:succ=8", "rbpf:40", "rbpf:240"].map(String::from))]
    methods: Vec<String>,
    /// Also run the first method on the plant whose pressure loop is cut by a one-slice
    /// delay instead of the fixed point, on the same runs.
    #[arg(long)]
    lagged: bool,
    /// Cost against size instead: seconds per step of each method on one heater-shutdown run
    /// of each of these zone counts.
    #[arg(long, value_delimiter = ',')]
    sizes: Vec<usize>,
    /// Folder for bench_diagnosis.json and bench_diagnosis.csv.
    #[arg(long, default_value = "results")]
    pub(super) out: PathBuf,
}

#[derive(Serialize)]
struct DiagnosisRow {
    zones: usize,
    continuous: usize,
    time_scales: &'static str,
    method: String,
    scenarios: usize,
    mean_delay_steps: Option<f64>,
    detected: f64,
    false_alarm_rate: Option<f64>,
    isolation: f64,
    rms_eta: f64,
    rms_ps_kpa: f64,
    rms_pd_kpa: f64,
    rms_t_mid_c: f64,
    rms_reaction: f64,
    seconds_per_step: f64,
}

/// The methods `texts` name on `plant`; `decompose=components` stands for the plant's
/// components ([`Plant::subsystems`]).
fn methods(plant: &Plant, texts: &[String]) -> CliResult<Vec<(String, Method)>> {
    let components = plant.subsystems().iter().map(|s| s.join("+")).collect::<Vec<_>>().join("/");
    texts
        .iter()
        .map(|t| {
            let spelled = t.replace("decompose=components", &format!("decompose={components}"));
            Ok((t.clone(), spelled.parse().map_err(|e: bel::BelError| CliError::Usage(e.detail()))?))
        })
        .collect()
}

fn rows_for(plant: &Plant, scenarios: &[Scenario], method: &(String, Method)) -> CliResult<DiagnosisRow> {
    let engine = bel::Engine::cpu();
    let runs: Vec<_> = scenarios
        .iter()
        .enumerate()
        .map(|(i, s)| diagnosis::simulate(plant, s, i as u64 + 1))
        .collect::<Result<_, _>>()?;
    let tracks = hybrid_run::track_many(&plant.net, &method.1, &engine, 1, &runs)?;
    let outcomes: Vec<_> =
        scenarios.iter().zip(&runs).zip(&tracks).map(|((s, r), t)| outcome(plant, s, r, t)).collect();
    let faulty: Vec<bool> = scenarios.iter().map(|s| !s.faults.is_empty()).collect();
    let s = summarise(&outcomes, &faulty);
    let steps: usize = tracks.iter().map(|t| t.marginals.len()).sum();
    Ok(DiagnosisRow {
        zones: plant.config.zones,
        continuous: plant.net.continuous.len(),
        time_scales: match plant.config.time_scales {
            TimeScales::FixedPoint => "fixed_point",
            TimeScales::Lagged => "lagged",
        },
        method: method.0.clone(),
        scenarios: scenarios.len(),
        mean_delay_steps: s.mean_delay,
        detected: s.detected,
        false_alarm_rate: s.false_alarm_rate,
        isolation: s.isolation,
        rms_eta: s.rms[0],
        rms_ps_kpa: s.rms[1],
        rms_pd_kpa: s.rms[2],
        rms_t_mid_c: s.rms[3],
        rms_reaction: s.rms[4],
        seconds_per_step: tracks.iter().map(|t| t.seconds).sum::<f64>() / steps.max(1) as f64,
    })
}

fn print(r: &DiagnosisRow) {
    say!(
        "{:>4} zones {:<11} {:<18} delay {:>5}  detected {:.3}  false alarms {:>5}  isolation {:.3}  RMS Eta {:.4} \
         Ps {:.2} Pd {:.2} T {:.2}  {:.4} s/step",
        r.zones,
        r.time_scales,
        r.method,
        r.mean_delay_steps.map_or("-".into(), |d| format!("{d:.2}")),
        r.detected,
        r.false_alarm_rate.map_or("-".into(), |f| format!("{f:.3}")),
        r.isolation,
        r.rms_eta,
        r.rms_ps_kpa,
        r.rms_pd_kpa,
        r.rms_t_mid_c,
        r.seconds_per_step
    );
}

pub fn run(a: DiagnosisBenchArgs) -> CliResult<()> {
    let mut rows = Vec::new();
    let start = Instant::now();
    if a.sizes.is_empty() {
        let plant = diagnosis::plant(&PlantConfig { zones: a.zones, ..PlantConfig::default() })?;
        let methods = methods(&plant, &a.methods)?;
        let scenarios: Vec<Scenario> =
            (1..=a.scenarios as u64).map(|s| Scenario::random(s, a.steps, &plant.config.faults)).collect();
        for m in &methods {
            let r = rows_for(&plant, &scenarios, m)?;
            print(&r);
            rows.push(r);
        }
        if a.lagged
            && let Some(first) = methods.first()
        {
            let lagged = diagnosis::plant(&PlantConfig { time_scales: TimeScales::Lagged, ..plant.config.clone() })?;
            let r = rows_for(&lagged, &scenarios, first)?;
            print(&r);
            rows.push(r);
        }
    } else {
        for &zones in &a.sizes {
            let plant = diagnosis::plant(&PlantConfig { zones, ..PlantConfig::default() })?;
            let methods = methods(&plant, &a.methods)?;
            let scenario = [Scenario { steps: a.steps, ..Scenario::heater_shutdown() }];
            for m in &methods {
                let r = rows_for(&plant, &scenario, m)?;
                print(&r);
                rows.push(r);
            }
        }
    }
    let doc = serde_json::json!({
        "bench": "diagnosis",
        "note": "the RWGS-like plant (bel::diagnosis) on seeded scenarios (Scenario::random, seeds 1..N; the \
                 pressures of the truth integrated at a 100x finer step): mean_delay_steps = steps from a fault's \
                 onset to P(fault) > 0.5 over the faults detected, detected = their share, false_alarm_rate = \
                 share of runs without faults with some P(fault) > 0.5, isolation = share of runs whose faults \
                 with P > 0.5 at the last step are exactly the true ones, RMS of the filtered means against the \
                 truth, seconds_per_step = one tracker's time per step (runs in parallel, CPU engine)",
        "machine": machine(),
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "seconds": start.elapsed().as_secs_f64(),
        "results": rows,
    });
    write_outputs(&a.out, "bench_diagnosis", &doc, &rows)
}

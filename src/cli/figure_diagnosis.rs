//! `bel figure diagnosis`: the seed's Figure 5 on bel's RWGS-like plant. The heater shuts down
//! at step 11; the panels draw P(heater shutdown | evidence so far) for (a) the hybrid tracker,
//! (b) ten runs of the Rao-Blackwellised particle filter given the tracker's time, and (c) on
//! the reduced plant (2 zones, the heater fault alone), the exact filter beside both.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use serde::Serialize;

use bel::dbn::hybrid::run::{Method, Track, track};
use bel::diagnosis::{self, Fault, Plant, PlantConfig, Scenario};

use super::bench::machine;
use super::chart::{Panel, write_chart};
use super::{CliError, CliResult};

#[derive(Args, Debug)]
pub struct DiagnosisFigureArgs {
    /// Bed zones of the full plant (77: 8 discrete and 176 continuous variables per slice).
    #[arg(long, default_value_t = 77)]
    zones: usize,
    /// The hybrid tracker, as `bel track --method` takes it.
    #[arg(long, default_value = "hybrid:10:succ=8")]
    method: String,
    /// Particle-filter runs (seeds 1..N), each given the hybrid tracker's time.
    #[arg(long, default_value_t = 10)]
    runs: usize,
    /// Seed of the plant's noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Folder for the figure's files.
    #[arg(long, default_value = "out/figure5")]
    pub(super) out: PathBuf,
}

#[derive(Serialize)]
struct Curve {
    plant: String,
    method: String,
    particles: Option<usize>,
    seconds: f64,
    p_shutdown: Vec<f64>,
}

fn p_heater(plant: &Plant, t: &Track) -> Vec<f64> {
    let v = plant.config.faults.iter().position(|f| *f == Fault::Heater).expect("both plants model the heater");
    t.marginals.iter().map(|m| m[v][1]).collect()
}

/// The hybrid tracker and `runs` particle filters given its time on `plant`'s Figure 5 run.
fn curves(plant: &Plant, method: &Method, text: &str, runs: usize, seed: u64) -> CliResult<Vec<Curve>> {
    let engine = bel::Engine::cpu();
    let seq = diagnosis::simulate(plant, &Scenario::heater_shutdown(), seed)?;
    let name = plant.net.discrete.name.clone();
    let hybrid = track(&plant.net, method, &engine, 1, &seq.evidence)?;
    // The particle count whose run takes the tracker's time, from a timed run of 20.
    let probe = 20;
    let start = Instant::now();
    track(&plant.net, &Method::Rbpf { particles: probe }, &engine, 1, &seq.evidence)?;
    let per_particle = start.elapsed().as_secs_f64() / probe as f64;
    let particles = ((hybrid.seconds / per_particle).round() as usize).max(1);
    let mut out = vec![Curve {
        plant: name.clone(),
        method: text.into(),
        particles: None,
        seconds: hybrid.seconds,
        p_shutdown: p_heater(plant, &hybrid),
    }];
    for r in 0..runs as u64 {
        let t = track(&plant.net, &Method::Rbpf { particles }, &engine, r + 1, &seq.evidence)?;
        out.push(Curve {
            plant: name.clone(),
            method: format!("rbpf:{particles} run {}", r + 1),
            particles: Some(particles),
            seconds: t.seconds,
            p_shutdown: p_heater(plant, &t),
        });
    }
    Ok(out)
}

pub fn run(a: DiagnosisFigureArgs) -> CliResult<()> {
    let method: Method = a.method.parse().map_err(|e: bel::BelError| CliError::Usage(e.detail()))?;
    let full = diagnosis::plant(&PlantConfig { zones: a.zones, ..PlantConfig::default() })?;
    let reduced = diagnosis::plant(&PlantConfig::reduced())?;
    let mut full_curves = curves(&full, &method, &a.method, a.runs, a.seed)?;
    let mut reduced_curves = curves(&reduced, &method, &a.method, a.runs.min(3), a.seed)?;
    let seq = diagnosis::simulate(&reduced, &Scenario::heater_shutdown(), a.seed)?;
    let exact = track(&reduced.net, &Method::Exact, &bel::Engine::cpu(), 1, &seq.evidence)?;
    reduced_curves.insert(
        0,
        Curve {
            plant: reduced.net.discrete.name.clone(),
            method: "exact".into(),
            particles: None,
            seconds: exact.seconds,
            p_shutdown: p_heater(&reduced, &exact),
        },
    );
    let scenario = Scenario::heater_shutdown();
    let truth: Vec<f64> = (0..scenario.steps).map(|t| f64::from(u8::from(scenario.on(Fault::Heater, t)))).collect();
    let panel = |y: String, cs: &[Curve]| Panel {
        caption: String::new(),
        x_desc: "time step".into(),
        y_desc: y,
        log_x: false,
        log_y: false,
        legend_low: true,
        curves: std::iter::once(("true state".to_string(), Panel::series(&truth)))
            .chain(cs.iter().map(|c| (c.method.clone(), Panel::series(&c.p_shutdown))))
            .collect(),
    };
    let nc = full.net.continuous.len();
    let nd = full.net.discrete.variables.len();
    let panels = [
        panel(format!("(a) P(heater shutdown), {}", a.method), &full_curves[..1]),
        panel(format!("(b) {} RBPF runs, the same time", a.runs), &full_curves[1..]),
        panel("(c) reduced plant: exact, tracker, RBPF".into(), &reduced_curves),
    ];
    let title = format!(
        "Heater shutdown at step 11: {nd} discrete and {nc} continuous variables per slice (Lerner et al. 2002, Fig. 5)"
    );
    write_chart(&a.out.join("figure5.svg"), &a.out.join("figure5.png"), &title, &panels)?;
    for c in full_curves.iter().chain(&reduced_curves) {
        let first = c.p_shutdown.iter().position(|&p| p > 0.5);
        say!(
            "{:<18} {:<22} first step with P > 0.5: {:>4}  {:.2} s",
            c.plant,
            c.method,
            first.map_or("-".into(), |t| t.to_string()),
            c.seconds
        );
    }
    full_curves.append(&mut reduced_curves);
    let doc = serde_json::json!({
        "figure": "Lerner, Koller et al. (UAI 2002) / the seed's Figure 5",
        "note": "P(heater shutdown | evidence up to t) on one seeded run of the plant (bel::diagnosis, Scenario::heater_shutdown), \
                 the shutdown at step 11; each particle filter run is given the hybrid tracker's time (its particle count \
                 from a timed 20-particle run); the reduced plant (2 zones, the heater fault alone) admits the exact filter",
        "machine": machine(),
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "true_onset": 11,
        "results": full_curves,
    });
    let path = a.out.join("figure5.json");
    std::fs::write(&path, serde_json::to_string_pretty(&doc).expect("json")).map_err(super::io_error(&path))
}

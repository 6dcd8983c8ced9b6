//! `bel track` and `bel sample` on a hybrid DBN (`bel_host::dbn::hybrid`): the file is a DBN
//! JSON with a `continuous` section. Tracking runs every sequence of the observations CSV (in
//! parallel), holds each to the exact filter where that is feasible and to the truth where the
//! CSV has `true:` columns, and writes `posteriors.csv`, `metrics.json` and `tracking.png`.

use std::io::Write;
use std::path::{Path, PathBuf};

use bel_host::dbn::hybrid::HybridDbn;
use bel_host::dbn::hybrid::run::{self as hybrid_run, Method, Track};
use bel_host::dbn::hybrid::sequences::{self, HybridSequence};
use bel_host::dbn::json;
use bel_host::diagnosis::{self, PlantConfig, Scenario};
use serde_json::{Value, json};

use super::chart::{Panel, write_chart};
use super::track::{SampleArgs, TrackArgs, create, sample_output, write, write_error};
use super::{CliError, CliResult, io_error};

/// The model name of the RWGS-like plant ([`bel::diagnosis`]), built in code.
pub const PLANT: &str = "rwgs";

/// The hybrid DBN in `model` when it is a JSON file with a `continuous` section, or the
/// plant's name.
pub fn model(model: &str) -> CliResult<Option<HybridDbn>> {
    if model == PLANT {
        return Ok(Some(diagnosis::plant(&PlantConfig::default())?.net));
    }
    if !(model.ends_with(".json") && Path::new(model).exists()) {
        return Ok(None);
    }
    let text = bel::pgm::io::source::read_text(Path::new(model))?;
    if !serde_json::from_str::<Value>(&text).is_ok_and(|v| v.get("continuous").is_some()) {
        return Ok(None);
    }
    Ok(Some(json::parse_hybrid(&text, model)?))
}

/// `bel track` on a hybrid DBN (methods: [`Method`]'s spellings).
pub fn track(a: &TrackArgs, net: &HybridDbn) -> CliResult<()> {
    let method: Method = a.method.parse().map_err(|e: bel::BelError| CliError::Usage(e.detail()))?;
    let path = a.observations.as_ref().ok_or_else(|| CliError::Usage("bel track needs an observations CSV".into()))?;
    let seqs = sequences::read(net, path)?;
    // The particle filter and, on a GPU, the hypothesis trackers batch their Kalman steps on
    // the engine.
    let engine = a.engine.engine()?;
    let located = |e: bel::BelError| CliError::Failed(format!("{}: {}", path.display(), e.detail()));
    let start = std::time::Instant::now();
    let tracks = hybrid_run::track_many(net, &method, &engine, a.seed, &seqs).map_err(located)?;
    let wall = start.elapsed().as_secs_f64();
    // The exact filter as the reference, where its histories fit, in f64 on the host.
    let exact = if method == Method::Exact && engine.backend() == bel::Backend::Cpu {
        Ok(tracks.clone())
    } else {
        hybrid_run::track_many(net, &Method::Exact, &bel::Engine::cpu(), a.seed, &seqs).map_err(|e| e.detail())
    };
    write_posteriors(net, &a.out.join("posteriors.csv"), &tracks)?;
    if let Some(lag) = a.smooth_lag {
        let smoothed: Vec<Vec<Vec<Vec<f64>>>> = seqs
            .iter()
            .map(|s| hybrid_run::smooth_exact(net, &s.evidence, lag))
            .collect::<bel::Result<_>>()
            .map_err(located)?;
        write_smoothed(net, &a.out.join("smoothed.csv"), &smoothed)?;
    }
    let steps: usize = tracks.iter().map(|t| t.marginals.len()).sum();
    let hypotheses: Vec<usize> = tracks.iter().flat_map(|t| t.hypotheses.iter().copied()).collect();
    let mut metrics = json!({
        "model": net.discrete.name,
        "method": method.to_string(),
        "sequences": seqs.len(),
        "steps": steps,
        "seconds": wall,
        "sequence_steps_per_second": steps as f64 / wall.max(1e-12),
        "max_hypotheses": hypotheses.iter().copied().max().unwrap_or(0),
        "mean_hypotheses": hypotheses.iter().sum::<usize>() as f64 / hypotheses.len().max(1) as f64,
        "log_likelihood": tracks.iter().map(|t| t.log_likelihood).sum::<f64>(),
    });
    match &exact {
        Ok(exact) => {
            let a = hybrid_run::mean_agreement(net, exact, &tracks);
            metrics["exact"] = json!({
                "mean_l1": a.mean_l1, "max_l1": a.max_l1, "mean_kl": a.mean_kl, "rms_mean": a.rms_mean,
            });
        }
        Err(why) => metrics["exact"] = json!({ "infeasible": why }),
    }
    if seqs.iter().any(HybridSequence::has_truth) {
        let acc = hybrid_run::mean_accuracy(&tracks, &seqs);
        metrics["truth"] = json!({ "p_true": acc.p_true, "rms_truth": acc.rms_truth });
    }
    let text = format!("{}\n", serde_json::to_string_pretty(&metrics).unwrap_or_default());
    write(&a.out.join("metrics.json"), &text)?;
    figure(net, &a.out, &method, &tracks[0], exact.as_ref().ok().map(|e| &e[0]), &seqs[0])?;
    let l1 = metrics["exact"]["mean_l1"].as_f64().map_or_else(String::new, |l1| format!(", mean L1 to exact {l1:.4}"));
    let smoothed = if a.smooth_lag.is_some() { ", smoothed.csv" } else { "" };
    say!(
        "{method} on {}: {} sequence(s), {steps} steps in {wall:.3} s{l1}; wrote {}/posteriors.csv, metrics.json, tracking.png, tracking.svg{smoothed}",
        net.discrete.name,
        seqs.len(),
        a.out.display()
    );
    Ok(())
}

/// A probability row per discrete state (the 2TBN's variables, then the softmax sensors:
/// one-hot where read, predicted where not) and a mean and variance row per continuous
/// variable, every step; a leading `sequence` column when there are several.
fn write_posteriors(net: &HybridDbn, path: &Path, tracks: &[Track]) -> CliResult<()> {
    let mut out = create(path)?;
    let many = tracks.len() > 1;
    let lead = |i: usize| if many { format!("{i},") } else { String::new() };
    let head = if many { "sequence," } else { "" };
    writeln!(out, "{head}step,variable,state,probability,mean,variance").map_err(write_error(path))?;
    for (i, track) in tracks.iter().enumerate() {
        for t in 0..track.marginals.len() {
            for (v, p) in track.marginals[t].iter().enumerate() {
                let var = &net.discrete.variables[v];
                for (s, p) in var.states.iter().zip(p) {
                    writeln!(out, "{}{t},{},{s},{p},,", lead(i), var.name).map_err(write_error(path))?;
                }
            }
            for (sensor, p) in net.softmax.iter().zip(&track.sensors[t]) {
                for (s, p) in sensor.states.iter().zip(p) {
                    writeln!(out, "{}{t},{},{s},{p},,", lead(i), sensor.name).map_err(write_error(path))?;
                }
            }
            for (c, var) in net.continuous.iter().enumerate() {
                let (m, v) = (track.means[t][c], track.variances[t][c]);
                writeln!(out, "{}{t},{},,,{m},{v}", lead(i), var.name).map_err(write_error(path))?;
            }
        }
    }
    out.flush().map_err(io_error(path))
}

/// `smoothed.csv`: `[sequence,]step,variable,state,probability` per discrete state of every
/// step that has the lag's steps after it.
fn write_smoothed(net: &HybridDbn, path: &Path, smoothed: &[Vec<Vec<Vec<f64>>>]) -> CliResult<()> {
    let mut out = create(path)?;
    let many = smoothed.len() > 1;
    let head = if many { "sequence," } else { "" };
    writeln!(out, "{head}step,variable,state,probability").map_err(write_error(path))?;
    for (i, seq) in smoothed.iter().enumerate() {
        let lead = if many { format!("{i},") } else { String::new() };
        for (t, marginals) in seq.iter().enumerate() {
            for (var, p) in net.discrete.variables.iter().zip(marginals) {
                for (s, p) in var.states.iter().zip(p) {
                    writeln!(out, "{lead}{t},{},{s},{p}", var.name).map_err(write_error(path))?;
                }
            }
        }
    }
    out.flush().map_err(io_error(path))
}

/// `tracking.png` (and `.svg`) of the first sequence: a panel of the method's probabilities
/// of every state but each discrete variable's first (a fault's "fault", a mode's manoeuvres),
/// then the exact filter's where feasible (unless the method is exact), then the truth as 0/1
/// where the CSV has it.
fn figure(
    net: &HybridDbn,
    dir: &Path,
    method: &Method,
    track: &Track,
    exact: Option<&Track>,
    seq: &HybridSequence,
) -> CliResult<()> {
    let labels: Vec<(usize, usize, String)> = net
        .discrete
        .variables
        .iter()
        .enumerate()
        .filter(|(_, v)| !v.observed)
        .flat_map(|(i, v)| {
            v.states.iter().enumerate().skip(1).map(move |(s, name)| (i, s, format!("{}={name}", v.name)))
        })
        .collect();
    let panel = |what: String, p: &dyn Fn(usize, usize, usize) -> Option<f64>| Panel {
        caption: String::new(),
        x_desc: "step".into(),
        y_desc: what,
        log_x: false,
        log_y: false,
        legend_low: false,
        curves: labels
            .iter()
            .map(|(v, s, l)| {
                let points = (0..track.marginals.len()).filter_map(|t| p(t, *v, *s).map(|y| (t as f64, y))).collect();
                (l.clone(), points)
            })
            .collect(),
    };
    let mut panels =
        vec![panel(format!("P(state | evidence so far), {method}"), &|t, v, s| Some(track.marginals[t][v][s]))];
    // The exact filter's panel beside an approximation; under `exact` it would repeat the first.
    if let Some(exact) = exact.filter(|_| *method != Method::Exact) {
        panels.push(panel("P(state | evidence so far), exact".into(), &|t, v, s| Some(exact.marginals[t][v][s])));
    }
    if seq.has_truth() {
        panels.push(panel("true state (1 = in it)".into(), &|t, v, s| {
            seq.truth[t].discrete[v].map(|x| f64::from(u8::from(x == s)))
        }));
    }
    let title = format!("{}: {method}", net.discrete.name);
    write_chart(&dir.join("tracking.svg"), &dir.join("tracking.png"), &title, &panels)
}

/// `bel sample rwgs`: the plant of `--zones` zones, drawn from its fault priors or, with
/// `--scenario`, run with the faults the scenario injects.
pub fn sample_plant(a: &SampleArgs) -> CliResult<()> {
    let plant = diagnosis::plant(&PlantConfig { zones: a.zones, ..PlantConfig::default() })?;
    let Some(name) = &a.scenario else {
        return sample(a, &plant.net, |seed| Ok(plant.net.sample(seed, a.steps)?));
    };
    let named = Scenario::standard(a.steps);
    if name != "random" && !named.iter().any(|s| &s.name == name) {
        let known: Vec<&str> = named.iter().map(|s| s.name.as_str()).collect();
        return Err(CliError::Usage(format!("unknown scenario {name:?}: {}, or random", known.join(", "))));
    }
    sample(a, &plant.net, |seed| {
        let scenario = match named.iter().find(|s| &s.name == name) {
            Some(s) => s.clone(),
            None => Scenario::random(seed, a.steps, &plant.config.faults),
        };
        let run = diagnosis::simulate(&plant, &scenario, seed)?;
        Ok(run
            .truth
            .iter()
            .map(|t| {
                let states = t.discrete.iter().map(|s| s.expect("the truth is complete")).collect();
                (states, t.continuous.iter().map(|v| v.expect("the truth is complete")).collect())
            })
            .collect())
    })
}

/// `bel sample` on a hybrid DBN: the runs `draw(seed)` gives (each slice's discrete states,
/// softmax sensors' after the 2TBN's, and continuous values) as CSV: the sensors, discrete by
/// state name and continuous as numbers, with every hidden variable's truth in a `true:NAME`
/// column beside them; with `--all` every variable as evidence.
pub fn sample(
    a: &SampleArgs,
    net: &HybridDbn,
    draw: impl Fn(u64) -> CliResult<Vec<(Vec<usize>, Vec<f64>)>>,
) -> CliResult<()> {
    let entries = net.evidence_cardinalities().len();
    let d: Vec<usize> = (0..entries).filter(|&v| a.all || net.evidence_entry(v).2).collect();
    let c: Vec<usize> = (0..net.continuous.len()).filter(|&v| a.all || net.continuous[v].observed).collect();
    let hd: Vec<usize> = (0..entries).filter(|v| !d.contains(v)).collect();
    let hc: Vec<usize> = (0..net.continuous.len()).filter(|v| !c.contains(v)).collect();
    let names: Vec<String> = d
        .iter()
        .map(|&v| net.evidence_entry(v).0.to_string())
        .chain(c.iter().map(|&v| net.continuous[v].name.clone()))
        .chain(hd.iter().map(|&v| format!("true:{}", net.evidence_entry(v).0)))
        .chain(hc.iter().map(|&v| format!("true:{}", net.continuous[v].name)))
        .collect();
    let many = a.sequences > 1;
    let (out_name, mut out): (PathBuf, _) = sample_output(a, names.iter().map(String::as_str))?;
    for i in 0..a.sequences {
        for (states, values) in draw(a.seed + i as u64)? {
            let mut row: Vec<String> = if many { vec![i.to_string()] } else { Vec::new() };
            let state = |v: usize| net.evidence_entry(v).1[states[v]].clone();
            row.extend(d.iter().map(|&v| state(v)));
            row.extend(c.iter().map(|&v| values[v].to_string()));
            row.extend(hd.iter().map(|&v| state(v)));
            row.extend(hc.iter().map(|&v| values[v].to_string()));
            writeln!(out, "{}", row.join(",")).map_err(write_error(&out_name))?;
        }
    }
    out.flush().map_err(io_error(&out_name))
}

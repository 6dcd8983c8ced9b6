//! `bel bench hybrid`: the hybrid trackers held to the exact filter and to the sampled truth
//! over many sequences per bundled model, with their seconds.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use serde::Serialize;

use bel::dbn::hybrid::run::{self as hybrid_run, Method};
use bel::dbn::hybrid::sequences::HybridSequence;
use bel::dbn::hybrid::{HybridDbn, HybridSlice};

use super::{CliResult, Which, bench_engines, machine, write_outputs};
use crate::cli::CliError;

#[derive(Args, Debug)]
pub struct HybridBenchArgs {
    /// Models as NAME:STEPS: a bundled hybrid DBN of data/bayesian-networks/dbn (or a hybrid
    /// JSON path) and the steps of its sequences; the steps keep the exact filter's histories
    /// in reach (3^10 for the target, 9^5 for the tanks, 31 for the delayed fault, 41 for the
    /// float switch).
    #[arg(long, value_delimiter = ',', default_values_t = ["manoeuvring_target:10", "two_tanks:8", "delayed_fault:30", "float_switch:40"].map(String::from))]
    models: Vec<String>,
    /// Trackers, as `bel track --method` takes them.
    #[arg(long, value_delimiter = ',', default_values_t = [
        "prune:2", "prune:5", "prune:20", "prune:100", "hybrid:2", "hybrid:5", "hybrid:20", "hybrid:100",
        "prune:2:lag=3", "prune:5:lag=3", "prune:20:lag=3", "hybrid:2:lag=3", "hybrid:5:lag=3", "hybrid:20:lag=3",
        "hybrid:100:lag=3", "gpb2", "imm", "rbpf:100", "rbpf:1000", "rbpf:10000",
    ].map(String::from))]
    methods: Vec<String>,
    /// Sequences per model (sampled with seeds 1, 2, ...; the particle filter's seed is the
    /// sequence's).
    #[arg(long, default_value_t = 100)]
    sequences: usize,
    /// Engines the particle filter runs on (its Kalman updates are one batch per step over
    /// every sequence's particles), and the hypothesis trackers (exact, prune:K, hybrid:K,
    /// gpb2, with or without a lag or subsystems, and IMM: one batch of every sequence's
    /// successors or modes on a GPU, f64 on the host on the CPU); on a model with nonlinear
    /// terms they run on the host.
    #[arg(long, value_enum, default_value = "cpu")]
    backend: Which,
    /// Folder for bench_hybrid.json and bench_hybrid.csv.
    #[arg(long, default_value = "results")]
    pub(super) out: PathBuf,
}

#[derive(Serialize)]
struct HybridRow {
    model: String,
    method: String,
    backend: String,
    sequences: usize,
    steps: usize,
    mean_l1: f64,
    max_l1: f64,
    mean_kl: f64,
    rms_mean_to_exact: f64,
    p_true: f64,
    rms_to_truth: f64,
    mean_hypotheses: f64,
    seconds: f64,
    sequence_steps_per_second: f64,
}

/// The model named `name`: a bundled file's stem or a path.
fn load(name: &str) -> CliResult<HybridDbn> {
    let bundled = crate::cli::paths::data(format!("bayesian-networks/dbn/{name}.json"));
    let path = if bundled.exists() { bundled } else { PathBuf::from(name) };
    crate::cli::hybrid::model(&path.display().to_string())?
        .ok_or_else(|| CliError::Usage(format!("{name}: not a bundled hybrid DBN nor a hybrid DBN JSON file")))
}

/// `count` sequences of `steps` slices: the sensors as evidence, every hidden variable as truth.
fn sample(net: &HybridDbn, count: usize, steps: usize) -> CliResult<Vec<HybridSequence>> {
    (0..count)
        .map(|i| {
            let run = net.sample(i as u64 + 1, steps)?;
            let split = |keep_observed: bool| -> Vec<HybridSlice> {
                run.iter()
                    .map(|(d, x)| HybridSlice {
                        discrete: d
                            .iter()
                            .enumerate()
                            .map(|(v, &s)| (net.evidence_entry(v).2 == keep_observed).then_some(s))
                            .collect(),
                        continuous: x
                            .iter()
                            .enumerate()
                            .map(|(c, &value)| (net.continuous[c].observed == keep_observed).then_some(value))
                            .collect(),
                    })
                    .collect()
            };
            Ok(HybridSequence { evidence: split(true), truth: split(false) })
        })
        .collect()
}

pub fn run(a: HybridBenchArgs) -> CliResult<()> {
    let engine = bel::Engine::cpu();
    let (engines, gpu_error) = bench_engines(a.backend, &[engine.cpu_threads()])?;
    let methods: Vec<Method> = a
        .methods
        .iter()
        .map(|m| m.parse().map_err(|e: bel::BelError| CliError::Usage(e.detail())))
        .collect::<CliResult<_>>()?;
    let mut rows = Vec::new();
    for spec in &a.models {
        let (name, steps) = spec
            .rsplit_once(':')
            .and_then(|(n, s)| Some((n, s.parse::<usize>().ok().filter(|&s| s > 0)?)))
            .ok_or_else(|| CliError::Usage(format!("--models takes NAME:STEPS, got {spec:?}")))?;
        let net = load(name)?;
        let seqs = sample(&net, a.sequences, steps)?;
        let start = Instant::now();
        let exact = hybrid_run::track_many(&net, &Method::Exact, &engine, 1, &seqs)?;
        let exact_seconds = start.elapsed().as_secs_f64();
        let exact_name = "exact".to_string();
        let runs = std::iter::once(&exact_name).chain(&a.methods).zip(std::iter::once(&Method::Exact).chain(&methods));
        for (text, method) in runs {
            // The exact reference runs once, on the host.
            let on: Vec<&bel::Engine> =
                if *method != Method::Exact { engines.iter().map(|(e, _)| e).collect() } else { vec![&engine] };
            for engine in on {
                let (tracks, seconds) = if *method == Method::Exact {
                    (exact.clone(), exact_seconds)
                } else {
                    let start = Instant::now();
                    let t = hybrid_run::track_many(&net, method, engine, 1, &seqs)?;
                    (t, start.elapsed().as_secs_f64())
                };
                let agree = hybrid_run::mean_agreement(&net, &exact, &tracks);
                let acc = hybrid_run::mean_accuracy(&tracks, &seqs);
                let hyps: Vec<usize> = tracks.iter().flat_map(|t| t.hypotheses.iter().copied()).collect();
                let r = HybridRow {
                    model: net.discrete.name.clone(),
                    method: text.clone(),
                    backend: engine.describe(),
                    sequences: seqs.len(),
                    steps,
                    mean_l1: agree.mean_l1,
                    max_l1: agree.max_l1,
                    mean_kl: agree.mean_kl,
                    rms_mean_to_exact: agree.rms_mean,
                    p_true: acc.p_true,
                    rms_to_truth: acc.rms_truth,
                    mean_hypotheses: hyps.iter().sum::<usize>() as f64 / hyps.len().max(1) as f64,
                    seconds,
                    sequence_steps_per_second: (seqs.len() * steps) as f64 / seconds.max(1e-12),
                };
                say!(
                    "{:<20} {:<17} {:<28} L1 {:.4} (max {:.3})  KL {:.2e}  RMS {:.4}  P(true) {:.3}  {:>9.3} s",
                    r.model,
                    r.method,
                    r.backend,
                    r.mean_l1,
                    r.max_l1,
                    r.mean_kl,
                    r.rms_mean_to_exact,
                    r.p_true,
                    r.seconds
                );
                rows.push(r);
            }
        }
    }
    let doc = serde_json::json!({
        "bench": "hybrid",
        "note": "hybrid DBN trackers on sequences sampled from each model (seeds 1..N; sensors observed, every \
                 hidden variable the truth), held to the exact filter over discrete histories: mean and max L1 of \
                 the discrete marginals per variable and step, mean KL(exact || tracker) with the tracker floored \
                 at 1e-12, RMS of the hidden continuous means; p_true = mean probability of the true discrete \
                 states; seconds = wall time of all sequences (in parallel on the machine's cores; the particle \
                 filter's Kalman updates one batch per step over every sequence's particles on the row's backend; \
                 on a GPU row the history filters' (prune:K, hybrid:K, gpb2) too, in f32; the other trackers \
                 and every CPU row's history filters on the host in f64)",
        "machine": machine(),
        "gpu_error": gpu_error,
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "results": rows,
    });
    write_outputs(&a.out, "bench_hybrid", &doc, &rows)
}

//! The research report's hybrid-network figures.
//!
//! - `bel figure enumeration`: Lerner & Parr's Figure 2 on seeded random CLG networks
//!   (`bel::pgm::model::random`): the L1 distance of the discrete posterior to the exact one
//!   against the number of enumerated hypotheses, and the share of runs whose most likely
//!   hypothesis is among the exact three most likely, for the anytime enumeration and for
//!   likelihood weighting given the same time.
//! - `bel figure softmax`: Figure 3 on the crop network (`bel::pgm::crop`): the error of
//!   the Price query against the time spent, for the quadrature method at several rules and for
//!   likelihood weighting at several sample counts.

use std::path::PathBuf;
use std::time::Instant;

use clap::{Args, Subcommand};
use serde::Serialize;

use bel::Engine;
use bel::pgm::ClgEvidence;
use bel::pgm::infer::augmented;
use bel::pgm::{
    AugmentedJunctionTree, ClgJunctionTree, Enumerator, RandomClg, Stop, crop, likelihood_weighting,
    likelihood_weighting_augmented, random_clg,
};
use bel::quadrature::Rule;

use super::bench::{machine, median_timed, write_outputs};
use super::chart::{Panel, write_chart};
use super::{CliError, CliResult};

#[derive(Args, Debug)]
pub struct FigureArgs {
    #[command(subcommand)]
    what: FigureWhat,
}

#[derive(Subcommand, Debug)]
enum FigureWhat {
    /// Figure 2: anytime hypothesis enumeration against likelihood weighting on random CLGs.
    Enumeration(EnumerationArgs),
    /// Figure 3: a softmax child by quadrature against likelihood weighting (crop network).
    Softmax(SoftmaxArgs),
    /// Princeton-benchmark curves of correlated correspondence and CPD on the bundled meshes.
    Registration(super::figure_registration::RegistrationFigureArgs),
    /// Figure 5: P(heater shutdown) on the RWGS-like plant for the hybrid tracker, ten
    /// particle-filter runs given its time, and the exact filter on a reduced plant.
    Diagnosis(super::figure_diagnosis::DiagnosisFigureArgs),
}

#[derive(Args, Debug)]
struct SoftmaxArgs {
    /// Gauss-Hermite points per dimension of the quadrature runs.
    #[arg(long, value_delimiter = ',', default_values_t = [1usize, 2, 3, 4, 5, 6, 8, 10, 12, 16])]
    points: Vec<usize>,
    /// Sample counts of the likelihood-weighting runs.
    #[arg(long, value_delimiter = ',', default_values_t = [100usize, 300, 1_000, 3_000, 10_000, 30_000, 100_000, 300_000, 1_000_000])]
    samples: Vec<usize>,
    /// Likelihood-weighting runs (seeds) per sample count; errors and times are their means.
    #[arg(long, default_value_t = 10)]
    runs: usize,
    /// Repetitions of each quadrature run for its time (the median is kept).
    #[arg(long, default_value_t = 50)]
    reps: usize,
    /// The quadrature and the random numbers run on this backend.
    #[command(flatten)]
    engine: super::engine::EngineArgs,
    /// Folder for the figure's files.
    #[arg(long, default_value = "out/figure3")]
    out: PathBuf,
}

#[derive(Serialize)]
struct SoftmaxRow {
    method: String,
    seconds: f64,
    price_mean: f64,
    price_error: f64,
    subsidy_error: f64,
}

#[derive(Args, Debug)]
struct EnumerationArgs {
    /// Random networks (seeds `seed`, `seed + 1`, ...).
    #[arg(long, default_value_t = 50)]
    networks: usize,
    /// Seed of the first random network.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Discrete variables per network (binary).
    #[arg(long, default_value_t = 12)]
    discrete: usize,
    /// Continuous variables per network.
    #[arg(long, default_value_t = 24)]
    continuous: usize,
    /// Observed continuous variables.
    #[arg(long, default_value_t = 8)]
    observed: usize,
    /// Hypothesis counts at which both methods are measured.
    #[arg(long, value_delimiter = ',', default_values_t = [1usize, 2, 3, 5, 10, 20, 50, 100, 200, 500, 1000, 2000])]
    hypotheses: Vec<usize>,
    /// Folder for the figure's files.
    #[arg(long, default_value = "out/figure2")]
    out: PathBuf,
}

#[derive(Serialize)]
struct Row {
    network: u64,
    hypotheses: usize,
    enumerated: usize,
    seconds: f64,
    enumerate_l1: f64,
    enumerate_top_in_exact_top3: bool,
    posterior_bound: Option<f64>,
    lw_samples: usize,
    lw_l1: f64,
    lw_top_in_exact_top3: bool,
    exact_seconds: f64,
}

pub fn run(a: FigureArgs) -> CliResult<()> {
    // A bad --out fails before the figure is computed, not after.
    super::writable_dir(match &a.what {
        FigureWhat::Enumeration(e) => &e.out,
        FigureWhat::Softmax(s) => &s.out,
        FigureWhat::Registration(r) => &r.out,
        FigureWhat::Diagnosis(d) => &d.out,
    })?;
    match a.what {
        FigureWhat::Enumeration(e) => enumeration(e),
        FigureWhat::Softmax(s) => softmax(s),
        FigureWhat::Registration(r) => super::figure_registration::run(r),
        FigureWhat::Diagnosis(d) => super::figure_diagnosis::run(d),
    }
}

/// Mean over the discrete variables of the L1 distance between two marginals.
fn l1(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    let total: f64 = a.iter().flatten().zip(b.iter().flatten()).map(|(x, y)| (x - y).abs()).sum();
    total / a.len().max(1) as f64
}

/// Every joint discrete assignment's exact posterior weight (log, unnormalised), the three
/// largest.
fn exact_top3(e: &Enumerator, cards: &[usize]) -> CliResult<Vec<Vec<usize>>> {
    let total: usize = cards.iter().product();
    if total > 1 << 16 {
        return Err(CliError::Failed(format!("{total} discrete hypotheses are too many to rank exactly")));
    }
    let mut scored = Vec::with_capacity(total);
    for i in 0..total {
        let mut rest = i;
        let mut states = vec![0; cards.len()];
        for (s, &k) in states.iter_mut().zip(cards).rev() {
            *s = rest % k;
            rest /= k;
        }
        let h = e.solve(&states)?;
        scored.push((h.log_prior + h.log_likelihood, states));
    }
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    Ok(scored.into_iter().take(3).map(|(_, s)| s).collect())
}

fn enumeration(a: EnumerationArgs) -> CliResult<()> {
    let spec =
        RandomClg { discrete: a.discrete, continuous: a.continuous, observed: a.observed, ..RandomClg::default() };
    let engine = Engine::cpu();
    let mut rows = Vec::new();
    for seed in a.seed..a.seed + a.networks as u64 {
        let (net, evidence) = random_clg(&spec, seed)?;
        let start = Instant::now();
        let exact = ClgJunctionTree::build(&net)?.infer(&evidence)?;
        let exact_seconds = start.elapsed().as_secs_f64();
        let mut e = Enumerator::new(&net, &evidence)?;
        let top3 = exact_top3(&e, &net.discrete.cardinalities())?;
        // Likelihood weighting's rate on this network, to give it the enumeration's time.
        let probe = 2000;
        let start = Instant::now();
        likelihood_weighting(&engine, &net, &evidence, probe, seed)?;
        let lw_rate = probe as f64 / start.elapsed().as_secs_f64();
        let mut seconds = 0.0;
        for &k in &a.hypotheses {
            let start = Instant::now();
            e.run(Stop { hypotheses: Some(k), ..Stop::default() })?;
            seconds += start.elapsed().as_secs_f64();
            let post = e.posterior()?;
            let best = e
                .hypotheses()
                .iter()
                .max_by(|x, y| (x.log_prior + x.log_likelihood).total_cmp(&(y.log_prior + y.log_likelihood)))
                .map(|h| h.states.clone())
                .unwrap_or_default();
            let lw_samples = ((lw_rate * seconds) as usize).max(1);
            let lw = likelihood_weighting(&engine, &net, &evidence, lw_samples, seed.wrapping_mul(1000) + k as u64)?;
            rows.push(Row {
                network: seed,
                hypotheses: k,
                enumerated: post.hypotheses,
                seconds,
                enumerate_l1: l1(&post.marginals, &exact.marginals),
                enumerate_top_in_exact_top3: top3.contains(&best),
                posterior_bound: post.posterior_bound,
                lw_samples,
                lw_l1: l1(&lw.marginals, &exact.marginals),
                lw_top_in_exact_top3: top3.contains(&lw.top_hypothesis),
                exact_seconds,
            });
        }
        eprintln!("network {seed}: done");
    }
    // Means per hypothesis count, over the networks.
    let mut summary = Vec::new();
    for &k in &a.hypotheses {
        let at: Vec<&Row> = rows.iter().filter(|r| r.hypotheses == k).collect();
        if at.is_empty() {
            continue;
        }
        let n = at.len() as f64;
        let mean = |f: &dyn Fn(&Row) -> f64| at.iter().map(|r| f(r)).sum::<f64>() / n;
        summary.push(serde_json::json!({
            "hypotheses": k,
            "networks": at.len(),
            "seconds": mean(&|r| r.seconds),
            "enumerate_l1": mean(&|r| r.enumerate_l1),
            "enumerate_top3_share": mean(&|r| f64::from(u8::from(r.enumerate_top_in_exact_top3))),
            "lw_samples": mean(&|r| r.lw_samples as f64),
            "lw_l1": mean(&|r| r.lw_l1),
            "lw_top3_share": mean(&|r| f64::from(u8::from(r.lw_top_in_exact_top3))),
        }));
    }
    let curve = |key: &str| -> Vec<(f64, f64)> {
        summary.iter().map(|s| (s["hypotheses"].as_f64().unwrap_or(0.0), s[key].as_f64().unwrap_or(f64::NAN))).collect()
    };
    let panels = [
        Panel {
            caption: String::new(),
            x_desc: "hypotheses enumerated (likelihood weighting: the same time)".into(),
            y_desc: "mean L1 distance of the discrete marginals to exact".into(),
            log_x: true,
            log_y: false,
            legend_low: false,
            curves: vec![
                ("enumeration".into(), curve("enumerate_l1")),
                ("likelihood weighting".into(), curve("lw_l1")),
            ],
        },
        Panel {
            caption: String::new(),
            x_desc: "hypotheses enumerated (likelihood weighting: the same time)".into(),
            y_desc: "share of runs: top hypothesis among the exact top 3".into(),
            log_x: true,
            log_y: false,
            legend_low: true,
            curves: vec![
                ("enumeration".into(), curve("enumerate_top3_share")),
                ("likelihood weighting".into(), curve("lw_top3_share")),
            ],
        },
    ];
    let title = format!(
        "Anytime enumeration vs likelihood weighting: {} random CLGs ({} binary discrete, {} continuous, {} observed)",
        a.networks, a.discrete, a.continuous, a.observed
    );
    write_chart(&a.out.join("figure2.svg"), &a.out.join("figure2.png"), &title, &panels)?;
    let doc = serde_json::json!({
        "figure": "Lerner & Parr (2001) Figure 2",
        "generator": format!("bel::pgm::random_clg {spec:?}, seeds {}..{}", a.seed, a.seed + a.networks as u64),
        "machine": machine(),
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "summary": summary,
        "results": rows,
    });
    write_outputs(&a.out, "figure2", &doc, &rows)?;
    say!("{}", serde_json::to_string_pretty(&doc["summary"]).unwrap_or_default());
    Ok(())
}

fn softmax(a: SoftmaxArgs) -> CliResult<()> {
    let engine = a.engine.engine()?;
    let net = crop();
    let evidence = ClgEvidence { discrete: vec![("Buy".into(), "yes".into())], ..ClgEvidence::default() };
    // The reference: 64 Gauss-Hermite points in f64, which the test suite holds to a
    // brute-force integration.
    let reference = augmented::infer(&Engine::cpu(), &net, &evidence, &Rule::GaussHermite { n: 64 }, Stop::default())?;
    let (price, subsidy) = (reference.mean[1], reference.marginals[0][1]);
    let mut rows = Vec::new();
    // The quadrature method is the augmented strong junction tree, compiled once per rule (as
    // a tree is, before its queries) and timed per query; the reference above comes from the
    // other path, the exhaustive enumeration.
    for &n in &a.points {
        let rule = Rule::GaussHermite { n };
        let tree = AugmentedJunctionTree::build(&net, &rule)?;
        let (post, seconds) = median_timed(a.reps, false, || tree.infer(&engine, &evidence))?;
        rows.push(SoftmaxRow {
            method: format!("quadrature GH{n}"),
            seconds,
            price_mean: post.mean[1],
            price_error: (post.mean[1] - price).abs(),
            subsidy_error: (post.marginals[0][1] - subsidy).abs(),
        });
    }
    for &n in &a.samples {
        let (mut seconds, mut price_error, mut subsidy_error, mut mean) = (0.0, 0.0, 0.0, 0.0);
        for run in 0..a.runs.max(1) {
            let start = Instant::now();
            let w = likelihood_weighting_augmented(&engine, &net, &evidence, n, run as u64 + 1)?;
            seconds += start.elapsed().as_secs_f64();
            price_error += (w.mean[1] - price).abs();
            subsidy_error += (w.marginals[0][1] - subsidy).abs();
            mean += w.mean[1];
        }
        let runs = a.runs.max(1) as f64;
        rows.push(SoftmaxRow {
            method: format!("likelihood weighting {n}"),
            seconds: seconds / runs,
            price_mean: mean / runs,
            price_error: price_error / runs,
            subsidy_error: subsidy_error / runs,
        });
    }
    let curve = |prefix: &str, f: &dyn Fn(&SoftmaxRow) -> f64| -> Vec<(f64, f64)> {
        rows.iter().filter(|r| r.method.starts_with(prefix)).map(|r| (r.seconds, f(r))).collect()
    };
    let panel = |y_desc: &str, f: &dyn Fn(&SoftmaxRow) -> f64| Panel {
        caption: String::new(),
        x_desc: "seconds per query".into(),
        y_desc: y_desc.into(),
        log_x: true,
        log_y: true,
        legend_low: false,
        curves: vec![
            ("quadrature (Gauss-Hermite 1..16 points)".into(), curve("quadrature", f)),
            ("likelihood weighting (100..1M samples)".into(), curve("likelihood", f)),
        ],
    };
    let panels = [
        panel("|E[Price | Buy] - exact|", &|r| r.price_error),
        panel("|P(Subsidize | Buy) - exact|", &|r| r.subsidy_error),
    ];
    let title = "Softmax child by quadrature vs likelihood weighting: crop network, query Price given Buy = yes";
    write_chart(&a.out.join("figure3.svg"), &a.out.join("figure3.png"), title, &panels)?;
    let doc = serde_json::json!({
        "figure": "Lerner, Segal & Koller (2001), in the research report's Figure 3",
        "network": "bel::pgm::crop",
        "reference": { "price_mean": price, "price_variance": reference.variance[1], "subsidy": subsidy, "rule": "GH64 f64" },
        "backend": engine.describe(),
        "machine": machine(),
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "results": rows,
    });
    write_outputs(&a.out, "figure3", &doc, &rows)?;
    for r in &rows {
        say!(
            "{:<28} {:>10.2e} s  price error {:>9.2e}  subsidy error {:>9.2e}",
            r.method,
            r.seconds,
            r.price_error,
            r.subsidy_error
        );
    }
    Ok(())
}

//! Subcommands and their shared options.

mod bench;
mod chart;
mod engine;
mod figure;
mod figure_diagnosis;
mod figure_registration;
mod hybrid;
mod infer;
mod info;
mod network_data;
mod plot;
mod register;
mod slam;
mod track;

use clap::{Parser, Subcommand};

/// Errors of the command line: the library's, plus files.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error(transparent)]
    Bel(#[from] bel::BelError),
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{0}")]
    Usage(String),
}

pub type CliResult<T> = Result<T, CliError>;

pub fn io_error(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> CliError + '_ {
    move |source| CliError::Io { path: path.display().to_string(), source }
}

/// Creates `dir` and checks that a file can be written in it, so that a bad `--out` fails
/// before the work rather than after it.
pub fn writable_dir(dir: &std::path::Path) -> CliResult<()> {
    std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    let probe = dir.join(format!(".bel-write-test-{}", std::process::id()));
    std::fs::write(&probe, b"").map_err(io_error(dir))?;
    std::fs::remove_file(&probe).map_err(io_error(&probe))
}

#[derive(Parser, Debug)]
#[command(name = "bel", version, about = "Probabilistic reasoning over sensor data on CPU and GPU")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Adapters, their features and limits, and what `--backend auto` picks.
    Info(info::InfoArgs),
    /// Benchmarks that write CSV and JSON.
    Bench(bench::BenchArgs),
    /// SLAM on Victoria Park (default: FastSLAM 2.0) or a simulated world.
    Slam(slam::SlamArgs),
    /// Exact inference on a Bayesian or CLG network: marginals, log P(evidence), MPE, batches of cases
    Infer(infer::InferArgs),
    /// Register a model mesh to a scan mesh (correlated correspondence, loopy BP)
    Register(register::RegisterArgs),
    /// Filter a DBN observation sequence (exact, Boyen-Koller, particles); --figure: Boyen & Koller's Figure 1
    Track(track::TrackArgs),
    /// Sample DBN sequences, or cases of a Bayesian or CLG network, as CSV
    Sample(track::SampleArgs),
    /// Learn the CPTs of a DBN or a Bayesian network from data with missing values (counts or EM)
    Learn(track::LearnArgs),
    /// Reproduce a figure of the research report (enumeration: Lerner & Parr's Figure 2)
    Figure(figure::FigureArgs),
}

pub fn run(cli: Cli) -> CliResult<()> {
    match cli.command {
        Command::Info(a) => info::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Slam(a) => slam::run_cli(a),
        Command::Infer(a) => infer::run(a),
        Command::Track(a) => track::run_track(a),
        Command::Sample(a) => track::run_sample(a),
        Command::Learn(a) => track::run_learn(a),
        Command::Register(a) => register::run(a),
        Command::Figure(a) => figure::run(a),
    }
}

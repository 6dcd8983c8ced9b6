//! Subcommands and their shared options.

use std::sync::atomic::{AtomicBool, Ordering};

/// Set by `--quiet`: no summary lines, no progress bars.
static QUIET: AtomicBool = AtomicBool::new(false);

/// Whether `--quiet` was given.
pub fn quiet() -> bool {
    QUIET.load(Ordering::Relaxed)
}

/// `println!` for the summary lines a command prints about its work ("wrote ...", timings,
/// scores): nothing under `--quiet`. A command's output proper (`bel infer`'s answers, `bel
/// sample` without `--out`, `bel info`) is printed with `println!` and stays.
macro_rules! say {
    ($($arg:tt)*) => {
        if !$crate::cli::quiet() {
            println!($($arg)*);
        }
    };
}

/// A progress bar of `len` steps on stderr, hidden under `--quiet`.
pub fn progress(len: u64) -> indicatif::ProgressBar {
    if quiet() {
        indicatif::ProgressBar::with_draw_target(Some(len), indicatif::ProgressDrawTarget::hidden())
    } else {
        indicatif::ProgressBar::new(len)
    }
}

mod articulate;
mod bench;
mod chart;
mod convert;
mod dbn_learn;
mod engine;
mod figure;
mod figure_diagnosis;
mod figure_registration;
mod graph_picture;
mod hybrid;
mod infer;
mod info;
mod map;
mod network_data;
mod paths;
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
    /// A command line that cannot run: a bad flag value, flags that do not go together, an
    /// unknown name (exit status 2, as clap's own usage errors).
    #[error("{0}")]
    Usage(String),
    /// Work that failed on its way: a peer that did not run, a figure that did not render.
    #[error("{0}")]
    Failed(String),
}

impl CliError {
    /// The exit status: 2 for usage errors (clap's convention), 1 for everything else.
    pub fn exit_code(&self) -> u8 {
        if matches!(self, CliError::Usage(_)) { 2 } else { 1 }
    }
}

pub type CliResult<T> = Result<T, CliError>;

/// clap's parser of counts that must be at least 1, so that 0 is a usage error (exit 2).
pub fn positive(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(format!("expected a whole number of at least 1, got {s:?}")),
    }
}

pub fn io_error(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> CliError + '_ {
    move |source| CliError::Io { path: path.display().to_string(), source }
}

/// Extensions of the files bel reads and writes: an `--out` ending in one names a file, not a
/// folder.
const FILE_EXTENSIONS: &[&str] = &[
    "csv", "json", "bif", "png", "svg", "xml", "net", "uai", "ply", "obj", "off", "stl", "dot", "tum", "g2o", "gz",
    "xdsl",
];

/// Creates `dir` and checks that a file can be written in it, so that a bad `--out` fails
/// before the work rather than after it. `--out` is a folder in every command: a name with a
/// file's extension (`cases.csv`, `learned.bif`, `bench.json`, the files some commands took
/// before) is refused rather than made into a folder of that name.
pub fn writable_dir(dir: &std::path::Path) -> CliResult<()> {
    let ext = dir.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    if let Some(ext) = ext.filter(|e| FILE_EXTENSIONS.contains(&e.as_str())) {
        return Err(CliError::Usage(format!(
            "--out {}: --out names a folder, and the command writes its files in it (a .{ext} name looks like a file)",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    let probe = dir.join(format!(".bel-write-test-{}", std::process::id()));
    std::fs::write(&probe, b"").map_err(io_error(dir))?;
    std::fs::remove_file(&probe).map_err(io_error(&probe))
}

#[derive(Parser, Debug)]
#[command(name = "bel", version, about = "Probabilistic reasoning over sensor data on CPU and GPU")]
pub struct Cli {
    /// The folder of bel's bundled data (networks, meshes, Victoria Park), when it is not
    /// ./data, the checkout's data/ above the executable, or data/ beside it.
    #[arg(long, global = true, env = "BEL_DATA")]
    pub data: Option<std::path::PathBuf>,
    /// Print no summary lines and no progress bars: results go to their files only (a
    /// command whose output is a stream, such as `bel infer` or `bel sample` without --out,
    /// still writes it).
    #[arg(long, short, global = true)]
    pub quiet: bool,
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
    /// Rigid parts, their motions and the skeleton from meshes of one object in several poses
    Articulate(articulate::ArticulateArgs),
    /// An object map of walls and doors from 2-D laser scans (CARMEN logs or the office simulator)
    Map(map::MapArgs),
    /// Filter a DBN observation sequence (exact, Boyen-Koller, particles); --figure: Boyen & Koller's Figure 1
    Track(track::TrackArgs),
    /// Sample DBN sequences, or cases of a Bayesian or CLG network, as CSV
    Sample(track::SampleArgs),
    /// Learn the CPTs of a DBN or a Bayesian network from data with missing values (counts or EM)
    Learn(track::LearnArgs),
    /// Reproduce a figure of the research report (enumeration: Lerner & Parr's Figure 2)
    Figure(figure::FigureArgs),
    /// Convert a network between formats by extension: reads BIF, XMLBIF, XDSL, DSC, Hugin .net, UAI and bel's JSON; writes all but XDSL
    Convert(convert::ConvertArgs),
    /// Print a shell completion script (e.g. `bel completions bash > ~/.local/share/bash-completion/completions/bel`)
    Completions {
        /// bash, zsh, fish, elvish or powershell.
        shell: clap_complete::Shell,
    },
}

pub fn run(cli: Cli) -> CliResult<()> {
    paths::set_data_dir(cli.data);
    QUIET.store(cli.quiet, Ordering::Relaxed);
    match cli.command {
        Command::Info(a) => info::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Slam(a) => slam::run_cli(a),
        Command::Infer(a) => infer::run(a),
        Command::Track(a) => track::run_track(a),
        Command::Sample(a) => track::run_sample(a),
        Command::Learn(a) => track::run_learn(a),
        Command::Register(a) => register::run(a),
        Command::Articulate(a) => articulate::run(a),
        Command::Map(a) => map::run(a),
        Command::Figure(a) => figure::run(a),
        Command::Convert(a) => convert::run(a),
        Command::Completions { shell } => {
            let mut cmd = <Cli as clap::CommandFactory>::command();
            clap_complete::generate(shell, &mut cmd, "bel", &mut std::io::stdout());
            Ok(())
        }
    }
}

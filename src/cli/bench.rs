//! `bel bench`: throughput figures written as JSON and CSV, with the machine and adapter.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, Subcommand, ValueEnum};
use indicatif::ProgressStyle;
use serde::Serialize;

use bel::ops::Scheme;
use bel::slam::data::{Dataset, Event};
use bel::slam::fastslam::{FastSlam, FastSlamConfig, Version};
use bel::slam::filter::{LandmarkEstimate, SlamFilter};
use bel::slam::sim::{SimConfig, simulate};
use bel::{Backend, Engine};

use super::{CliError, CliResult, io_error};

mod articulate;
mod bp;
mod closest;
mod dbn;
mod diagnosis;
mod geodesic;
mod hybrid;
mod infer;
mod slam_growth;
mod slam_robots;
mod slam_worlds;

#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
}

#[derive(Subcommand, Debug)]
enum BenchWhat {
    /// Items per second of each foundation kernel, per backend and size.
    Kernels(KernelArgs),
    /// FastSLAM step throughput: a particle sweep and a map-size sweep on simulated worlds;
    /// with `--worlds N`, accuracy instead: EKF and FastSLAM 1.0 and 2.0 on N graded worlds;
    /// with `--growth N,...`, EKF-SLAM against the thin junction tree filter as the map grows;
    /// with `--robots R,...`, both mapping one field with R robots.
    Slam(SlamBenchArgs),
    /// Junction-tree compile and propagation per network, batches of evidence cases per
    /// backend, and pyAgrum beside it (`--peer`).
    Infer(infer::InferBenchArgs),
    /// Boyen-Koller sequence-steps per second: one sequence at a time and batches of
    /// sequences per backend.
    Dbn(dbn::DbnBenchArgs),
    /// Hybrid DBN trackers (bounded, smoothed, GPB2, IMM, RBPF) held to the exact filter and
    /// the sampled truth over many sequences per bundled model, with their seconds.
    Hybrid(hybrid::HybridBenchArgs),
    /// Fault diagnosis on the RWGS-like plant: detection delay, false alarms, isolation, state
    /// error and seconds per step per tracker over seeded scenarios; `--sizes` for the cost
    /// against the plant's size.
    Diagnosis(diagnosis::DiagnosisBenchArgs),
    /// Closest-point queries per second through the BVH per backend, and parry3d beside it
    /// (`--peer`).
    Closest(closest::ClosestBenchArgs),
    /// Distance fields from 1 to 1,000 sources: edge sweeps per backend, Dijkstra, the heat
    /// method, and potpourri3d beside them (`--peer`).
    Geodesic(geodesic::GeodesicBenchArgs),
    /// One loopy-BP sweep against the number of labels, per backend.
    Bp(bp::BpBenchArgs),
    /// Articulated models: reconstruction RMS against the number of parts on the cactus, the
    /// finger and generated objects, the generator's label accuracy and joint errors, and
    /// Dem Bones beside them (`--peer`).
    Articulate(articulate::ArticulateBenchArgs),
}

#[derive(Args, Debug)]
struct SlamBenchArgs {
    /// Backends to measure.
    #[arg(long, value_enum, default_value = "all")]
    backend: Which,
    /// fastslam1 or fastslam2.
    #[arg(long, visible_alias = "method", default_value = "fastslam2")]
    algo: String,
    /// Particle counts of the particle sweep (on the default simulated world).
    #[arg(long, value_delimiter = ',', default_values_t = [1usize, 10, 100, 1_000, 10_000, 100_000])]
    particles: Vec<usize>,
    /// Map sizes of the map sweep (simulated worlds of that many landmarks, given to the filter as
    /// its starting map), at `--map-particles` particles.
    #[arg(long, value_delimiter = ',', default_values_t = [100usize, 1_000, 10_000, 50_000])]
    landmarks: Vec<usize>,
    /// Particles of the map sweep.
    #[arg(long, default_value_t = 100)]
    map_particles: usize,
    /// Scans run before timing starts.
    #[arg(long, default_value_t = 20)]
    warmup_scans: usize,
    /// Minimum timed seconds per case (at least 3 scans, at most 200).
    #[arg(long, default_value_t = 1.0)]
    min_seconds: f64,
    /// Accuracy instead of throughput: EKF, the thin junction tree filter at `--tjtf-widths`
    /// and FastSLAM 1.0 and 2.0 at `--world-particles` on
    /// this many seeded worlds of graded difficulty (tree density, odometry drift, clutter,
    /// loop size), written as bench_slam_worlds.{json,csv,png} in `--out`.
    #[arg(long)]
    worlds: Option<usize>,
    /// Cost against map size instead: EKF-SLAM and the thin junction tree filter on simulated
    /// worlds of these many landmarks, written as bench_slam_growth.{json,csv,png} in `--out`.
    #[arg(long, value_delimiter = ',')]
    growth: Option<Vec<usize>>,
    /// Multi-robot mapping instead: these many robots (1 to 16) with known relative starts
    /// mapping the default simulated field together on EKF-SLAM and the thin junction tree
    /// filter (seed `--world-seed`), written as bench_slam_robots.{json,csv,png} in `--out`.
    #[arg(long, value_delimiter = ',')]
    robots: Option<Vec<usize>>,
    /// The growth bench's landmarks per square metre, as a multiple of the default field's:
    /// denser worlds map more landmarks in a shorter run.
    #[arg(long, default_value_t = 1.0)]
    density: f64,
    /// Worlds of the growth bench above this many landmarks run the thin filter only (the EKF's
    /// dense covariance grows as the square of the map).
    #[arg(long, default_value_t = 2_000)]
    ekf_max: usize,
    /// Widths of the thin junction tree filter in the growth, multi-robot and accuracy benches.
    #[arg(long, value_delimiter = ',', default_values_t = [4usize, 8, 16])]
    tjtf_widths: Vec<usize>,
    /// Seed of the first world (world k is seeded with this + k).
    #[arg(long, default_value_t = 1)]
    world_seed: u64,
    /// Particle counts of the accuracy bench.
    #[arg(long, value_delimiter = ',', default_values_t = [1usize, 10, 100, 1_000])]
    world_particles: Vec<usize>,
    /// FastSLAM runs per (world, particle count), with filter seeds 1, 2, ...
    #[arg(long, default_value_t = 1)]
    repeats: usize,
    /// FastSLAM 2.0's power on each scan's likelihood in the accuracy bench (default: the
    /// data set's, 1 on the simulated worlds).
    #[arg(long)]
    likelihood_power: Option<f64>,
    /// Folder for bench_slam.json and bench_slam.csv (bench_slam_worlds.* with `--worlds`,
    /// bench_slam_growth.* with `--growth`, bench_slam_robots.* with `--robots`).
    #[arg(long, default_value = "results")]
    out: PathBuf,
}

#[derive(Serialize)]
struct SlamRow {
    sweep: &'static str,
    algo: String,
    backend: String,
    particles: usize,
    landmarks: usize,
    scans: usize,
    seconds_per_scan: f64,
    scans_per_second: f64,
    particle_scans_per_second: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Which {
    Cpu,
    Gpu,
    All,
}

#[derive(Args, Debug)]
struct KernelArgs {
    /// Backends to measure (gpu uses BEL_ADAPTER, e.g. BEL_ADAPTER=llvmpipe for lavapipe).
    #[arg(long, value_enum, default_value = "all")]
    backend: Which,
    /// CPU thread counts to measure.
    #[arg(long, value_delimiter = ',', default_values_t = default_threads())]
    threads: Vec<usize>,
    /// Batch sizes (items per call).
    #[arg(long, value_delimiter = ',', default_values_t = [1_000usize, 100_000, 10_000_000])]
    sizes: Vec<usize>,
    /// Minimum measured seconds per case (after one warm-up call).
    #[arg(long, default_value_t = 0.5)]
    min_seconds: f64,
    /// Folder for bench_kernels.json and bench_kernels.csv.
    #[arg(long, default_value = "results")]
    out: PathBuf,
}

fn default_threads() -> Vec<usize> {
    let all = std::thread::available_parallelism().map_or(1, |n| n.get());
    if all > 1 { vec![1, all] } else { vec![1] }
}

const KERNELS: &[&str] = &["uniforms", "normals", "gauss_logpdf_d2", "normalize_log_weights", "resample_systematic"];

#[derive(Serialize)]
struct Row {
    kernel: String,
    backend: String,
    threads: Option<usize>,
    size: usize,
    runs: usize,
    median_seconds: f64,
    items_per_second: f64,
}

/// What the inputs of one size are.
struct Inputs {
    resid: Vec<f32>,
    cov: Vec<f32>,
    logw: Vec<f32>,
    weights: Vec<f32>,
}

fn inputs(n: usize) -> bel::Result<Inputs> {
    let cpu = Engine::cpu();
    let z = cpu.normals(1, 0, 0, 2 * n)?;
    let cov = (0..n).flat_map(|i| [1.0 + 0.5 * (i % 7) as f32, 0.3, 2.0]).collect();
    let logw: Vec<f32> = cpu.uniforms(2, 0, 0, n)?.into_iter().map(|u| 10.0 * u).collect();
    let weights = cpu.normalize_log_weights(&logw)?.weights;
    Ok(Inputs { resid: z, cov, logw, weights })
}

fn call(engine: &Engine, kernel: &str, n: usize, inp: &Inputs, rep: u64) -> bel::Result<()> {
    match kernel {
        "uniforms" => engine.uniforms(rep, 0, 0, n).map(drop),
        "normals" => engine.normals(rep, 0, 0, n).map(drop),
        "gauss_logpdf_d2" => engine.gauss_logpdf(2, &inp.resid, &inp.cov).map(drop),
        "normalize_log_weights" => engine.normalize_log_weights(&inp.logw).map(drop),
        "resample_systematic" => engine.resample(&inp.weights, Scheme::Systematic, rep, 0, 0).map(drop),
        other => unreachable!("kernel table lists {other}"),
    }
}

fn measure(engine: &Engine, kernel: &str, n: usize, inp: &Inputs, min_seconds: f64) -> bel::Result<(usize, f64)> {
    call(engine, kernel, n, inp, 0)?;
    let mut times = Vec::new();
    let start = Instant::now();
    while times.len() < 3 || (start.elapsed().as_secs_f64() < min_seconds && times.len() < 100) {
        let t = Instant::now();
        call(engine, kernel, n, inp, times.len() as u64 + 1)?;
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    Ok((times.len(), times[times.len() / 2]))
}

impl BenchWhat {
    /// The folder the bench writes in.
    fn out(&self) -> &Path {
        match self {
            BenchWhat::Kernels(a) => &a.out,
            BenchWhat::Slam(a) => &a.out,
            BenchWhat::Infer(a) => &a.out,
            BenchWhat::Dbn(a) => &a.out,
            BenchWhat::Hybrid(a) => &a.out,
            BenchWhat::Diagnosis(a) => &a.out,
            BenchWhat::Closest(a) => &a.out,
            BenchWhat::Geodesic(a) => &a.out,
            BenchWhat::Bp(a) => &a.out,
            BenchWhat::Articulate(a) => &a.out,
        }
    }
}

pub fn run(args: BenchArgs) -> CliResult<()> {
    // A bad --out fails before minutes of measuring, not after.
    super::writable_dir(args.what.out())?;
    match args.what {
        BenchWhat::Kernels(a) => kernels(a),
        BenchWhat::Slam(a) => slam(a),
        BenchWhat::Infer(a) => infer::run(a),
        BenchWhat::Dbn(a) => dbn::run(a),
        BenchWhat::Hybrid(a) => hybrid::run(a),
        BenchWhat::Diagnosis(a) => diagnosis::run(a),
        BenchWhat::Closest(a) => closest::run(a),
        BenchWhat::Geodesic(a) => geodesic::run(a),
        BenchWhat::Bp(a) => bp::run(a),
        BenchWhat::Articulate(a) => articulate::run(a),
    }
}

/// Engines a bench measures, each with its CPU thread count (`None` for the GPU).
type Engines = Vec<(Engine, Option<usize>)>;

/// The CPU engines (one per thread count) and the GPU engine a bench measures, and why the GPU
/// was left out when it was.
fn bench_engines(which: Which, threads: &[usize]) -> CliResult<(Engines, Option<String>)> {
    let mut engines: Vec<(Engine, Option<usize>)> = Vec::new();
    if which != Which::Gpu {
        for &t in threads {
            engines.push((Engine::cpu_with_threads(t)?, Some(t)));
        }
    }
    let mut gpu_error = None;
    if which != Which::Cpu {
        match Engine::new(Backend::Gpu) {
            Ok(e) => engines.push((e, None)),
            Err(e) if which == Which::All => {
                eprintln!("bel bench: no GPU measured: {e}");
                gpu_error = Some(e.to_string());
            }
            Err(e) => return Err(e.into()),
        }
    }
    Ok((engines, gpu_error))
}

fn kernels(a: KernelArgs) -> CliResult<()> {
    let (engines, gpu_error) = bench_engines(a.backend, &a.threads)?;
    let cases = (engines.len() * a.sizes.len() * KERNELS.len()) as u64;
    let bar = crate::cli::progress(cases)
        .with_style(ProgressStyle::with_template("{bar:40} {pos}/{len} {msg}").expect("template"));
    let mut rows = Vec::new();
    for &n in &a.sizes {
        let inp = inputs(n)?;
        for (engine, threads) in &engines {
            for kernel in KERNELS {
                bar.set_message(format!("{kernel} n={n} on {}", engine.describe()));
                let (runs, median) = measure(engine, kernel, n, &inp, a.min_seconds)?;
                rows.push(Row {
                    kernel: kernel.to_string(),
                    backend: engine.describe(),
                    threads: *threads,
                    size: n,
                    runs,
                    median_seconds: median,
                    items_per_second: n as f64 / median,
                });
                bar.inc(1);
            }
        }
    }
    bar.finish_and_clear();
    for r in &rows {
        say!("{:<24} {:<40} n={:<10} {:>14.0} items/s", r.kernel, r.backend, r.size, r.items_per_second);
    }
    let doc = serde_json::json!({
        "bench": "kernels",
        "note": "end to end per call: host slices in, vectors out (GPU times include upload and readback)",
        "machine": machine(),
        "gpu_error": gpu_error,
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "results": rows,
    });
    write_outputs(&a.out, "bench_kernels", &doc, &rows)
}

/// CPU model, core count and OS, for the record.
pub fn machine() -> serde_json::Value {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpuinfo
        .lines()
        .find_map(|l| l.strip_prefix("model name").map(|r| r.trim_start_matches([' ', '\t', ':']).to_string()))
        .unwrap_or_else(|| "unknown".into());
    serde_json::json!({
        "cpu": model,
        "cores": std::thread::available_parallelism().map_or(1, |n| n.get()),
        "os": std::env::consts::OS,
        "arch": std::env::consts::ARCH,
    })
}

/// Runs `f` once untimed when `warm_up` (pipelines compiled, caches filled), then `reps` times
/// (at least once): the last result and the median seconds of the timed runs.
pub fn median_timed<T, E>(reps: usize, warm_up: bool, mut f: impl FnMut() -> Result<T, E>) -> Result<(T, f64), E> {
    if warm_up {
        f()?;
    }
    let mut times = Vec::with_capacity(reps.max(1));
    let mut last = None;
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        last = Some(f()?);
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    Ok((last.expect("at least one run"), times[times.len() / 2]))
}

/// Runs a Python peer (`benches/peers/<script>`, installed with `pip install <package>`, never a
/// dependency of bel) with `args` and parses the one JSON document it prints.
pub fn python_peer(script: &str, args: &[String], package: &str) -> CliResult<serde_json::Value> {
    let out = std::process::Command::new("python3")
        .arg(super::paths::peer(script))
        .args(args)
        .output()
        .map_err(|e| CliError::Failed(format!("{script}: cannot run python3: {e}")))?;
    if !out.status.success() {
        return Err(CliError::Failed(format!(
            "{script} failed (pip install {package}?): {}",
            String::from_utf8_lossy(&out.stderr)
        )));
    }
    serde_json::from_slice(&out.stdout).map_err(|e| CliError::Failed(format!("{script}: unreadable output: {e}")))
}

/// Writes `doc` as `dir/stem.json` and `rows` as `dir/stem.csv`, in the `--out` folder that
/// `bel bench` and `bel figure` made and checked before their work.
pub fn write_outputs<R: Serialize>(dir: &Path, stem: &str, doc: &serde_json::Value, rows: &[R]) -> CliResult<()> {
    let out = dir.join(format!("{stem}.json"));
    std::fs::write(&out, serde_json::to_string_pretty(doc).expect("json")).map_err(io_error(&out))?;
    let csv_path = out.with_extension("csv");
    // Through the csv crate, which quotes what needs quoting (commas, quotes, line breaks).
    let mut w =
        csv::Writer::from_path(&csv_path).map_err(|e| CliError::Failed(format!("{}: {e}", csv_path.display())))?;
    let csv_error = |e: csv::Error| CliError::Failed(format!("{}: {e}", csv_path.display()));
    for (i, r) in rows.iter().enumerate() {
        let v = serde_json::to_value(r).expect("row");
        let obj = v.as_object().ok_or_else(|| CliError::Failed("bench rows must be objects".into()))?;
        if i == 0 {
            w.write_record(obj.keys()).map_err(csv_error)?;
        }
        let cells = obj.values().map(|v| match v {
            serde_json::Value::String(s) => s.clone(),
            serde_json::Value::Null => String::new(),
            other => other.to_string(),
        });
        w.write_record(cells).map_err(csv_error)?;
    }
    w.flush().map_err(io_error(&csv_path))?;
    say!("wrote {} and {}", out.display(), csv_path.display());
    Ok(())
}

/// Seconds per scan of a FastSLAM filter over `ds` after `warmup` scans.
fn time_scans(mut filter: FastSlam, ds: &Dataset, warmup: usize, min_seconds: f64) -> CliResult<(usize, f64)> {
    let mut scans = 0;
    let mut timed = 0;
    let mut start = Instant::now();
    for e in &ds.events {
        match e {
            Event::Odometry { u, dt, .. } => filter.odometry(*u, *dt)?,
            Event::Scan { t, obs } => {
                if scans == warmup {
                    start = Instant::now();
                }
                filter.scan(*t, obs)?;
                scans += 1;
                if scans > warmup {
                    timed += 1;
                    let el = start.elapsed().as_secs_f64();
                    if (timed >= 3 && el >= min_seconds) || timed >= 200 {
                        return Ok((timed, el / timed as f64));
                    }
                }
            }
            // The timed streams are one robot's, simulated.
            Event::Gps { .. } | Event::Robot { .. } => {}
        }
    }
    if timed == 0 {
        return Err(CliError::Failed(format!("the simulated run has no scans after {warmup} warm-up scans")));
    }
    Ok((timed, start.elapsed().as_secs_f64() / timed as f64))
}

fn slam(a: SlamBenchArgs) -> CliResult<()> {
    if let Some(worlds) = a.worlds {
        let (engines, _) = bench_engines(
            if a.backend == Which::All { Which::Cpu } else { a.backend },
            &[std::thread::available_parallelism().map_or(1, |n| n.get())],
        )?;
        let engine = engines
            .into_iter()
            .next()
            .map(|(e, _)| e)
            .ok_or_else(|| CliError::Usage("no engine to run the accuracy bench on (see --backend)".into()))?;
        return slam_worlds::run_worlds(slam_worlds::WorldsBench {
            worlds,
            world_seed: a.world_seed,
            particles: &a.world_particles,
            widths: &a.tjtf_widths,
            repeats: a.repeats,
            likelihood_power: a.likelihood_power,
            engine,
            out: &a.out,
        });
    }
    if let Some(robots) = &a.robots {
        return slam_robots::run_robots(slam_robots::RobotsBench {
            robots,
            seed: a.world_seed,
            widths: &a.tjtf_widths,
            out: &a.out,
        });
    }
    if let Some(sizes) = &a.growth {
        return slam_growth::run_growth(slam_growth::GrowthBench {
            sizes,
            density: a.density,
            ekf_max: a.ekf_max,
            widths: &a.tjtf_widths,
            out: &a.out,
        });
    }
    let version = match a.algo.as_str() {
        "fastslam1" => Version::One,
        "fastslam2" => Version::Two,
        other => return Err(CliError::Usage(format!("bench slam takes fastslam1 or fastslam2, not {other:?}"))),
    };
    let (engines, gpu_error) =
        bench_engines(a.backend, &[std::thread::available_parallelism().map_or(1, |n| n.get())])?;
    let scans = a.warmup_scans + 200;
    let base = simulate(&SimConfig { seed: 1, scans, ..SimConfig::default() })?;
    let mut cases: Vec<(&'static str, usize, usize)> = a.particles.iter().map(|&m| ("particles", m, 0)).collect();
    cases.extend(a.landmarks.iter().map(|&n| ("map", a.map_particles, n)));
    let bar = crate::cli::progress((cases.len() * engines.len()) as u64)
        .with_style(ProgressStyle::with_template("{bar:40} {pos}/{len} {msg}").expect("template"));
    let mut rows = Vec::new();
    for &(sweep, m, n) in &cases {
        let ds = if n == 0 { base.clone() } else { simulate(&SimConfig { scans, ..SimConfig::with_landmarks(n) })? };
        for (engine, _) in &engines {
            bar.set_message(format!("{sweep}: {m} particles, {n} landmarks on {}", engine.describe()));
            let cfg = FastSlamConfig { version, particles: m, seed: 1, ..FastSlamConfig::default() };
            let mut filter = FastSlam::new(engine.clone(), ds.setup, cfg)?;
            if n > 0 {
                let truth = ds.truth.as_ref().map(|t| t.landmarks.clone()).unwrap_or_default();
                let prior: Vec<LandmarkEstimate> =
                    truth.iter().map(|p| LandmarkEstimate { xy: [p.x, p.y], cov: [0.01, 0.0, 0.01] }).collect();
                filter.seed_map(&prior);
            }
            let (timed, per_scan) = time_scans(filter, &ds, a.warmup_scans, a.min_seconds)?;
            rows.push(SlamRow {
                sweep,
                algo: a.algo.clone(),
                backend: engine.describe(),
                particles: m,
                landmarks: n,
                scans: timed,
                seconds_per_scan: per_scan,
                scans_per_second: 1.0 / per_scan,
                particle_scans_per_second: m as f64 / per_scan,
            });
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    for r in &rows {
        say!(
            "{:<9} {:<40} M={:<7} N={:<6} {:>10.5} s/scan {:>12.0} particle-scans/s",
            r.sweep,
            r.backend,
            r.particles,
            r.landmarks,
            r.seconds_per_scan,
            r.particle_scans_per_second
        );
    }
    let doc = serde_json::json!({
        "bench": "slam",
        "note": "one FastSLAM scan = predict kernel, candidate gathering, observe kernel, map writes, existence counting, resampling when the ESS is low; map sweep: the filter starts from the world's landmarks as a shared map",
        "machine": machine(),
        "gpu_error": gpu_error,
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "results": rows,
    });
    write_outputs(&a.out, "bench_slam", &doc, &rows)
}

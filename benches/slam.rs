//! Criterion bench of one FastSLAM 2.0 filter step (predict, gather, observe, map writes,
//! existence, resampling) on the simulator, on the CPU and, when one is available
//! (`BEL_ADAPTER=llvmpipe` or a hardware GPU), the GPU. `bel bench slam` sweeps sizes.

use criterion::{BatchSize, BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};

use bel::slam::data::Event;
use bel::slam::fastslam::{FastSlam, FastSlamConfig, Version};
use bel::slam::filter::SlamFilter;
use bel::slam::sim::{SimConfig, simulate};
use bel::{Backend, Engine};

fn step(c: &mut Criterion) {
    let ds = simulate(&SimConfig { seed: 1, scans: 60, ..SimConfig::default() }).unwrap();
    let mut engines = vec![("cpu", Engine::cpu())];
    match Engine::new(Backend::Gpu) {
        Ok(e) => engines.push(("gpu", e)),
        Err(e) => eprintln!("slam bench: GPU not measured: {e}"),
    }
    // The state after 50 scans, and the 51st scan with its controls.
    let mut controls = Vec::new();
    let mut next_scan = None;
    let mut scans = 0;
    let mut warm: Vec<Event> = Vec::new();
    for e in &ds.events {
        match e {
            Event::Scan { .. } if scans == 50 => {
                next_scan = Some(e.clone());
                break;
            }
            Event::Scan { .. } => {
                scans += 1;
                controls.clear();
                warm.push(e.clone());
            }
            Event::Odometry { u, dt, .. } => {
                controls.push((*u, *dt));
                warm.push(e.clone());
            }
            Event::Gps { .. } | Event::Robot { .. } => {}
        }
    }
    let Some(Event::Scan { t, obs }) = next_scan else { panic!("the simulated run is too short") };
    let mut g = c.benchmark_group("fastslam2_step");
    g.sample_size(20);
    for &m in &[10usize, 100, 1000] {
        g.throughput(Throughput::Elements(m as u64));
        for (name, engine) in &engines {
            let cfg = FastSlamConfig { particles: m, ..FastSlamConfig::for_version(Version::Two) };
            let mut f = FastSlam::new(engine.clone(), ds.setup, cfg).unwrap();
            for e in &warm {
                match e {
                    Event::Odometry { u, dt, .. } => f.odometry(*u, *dt).unwrap(),
                    Event::Scan { t, obs } => f.scan(*t, obs).unwrap(),
                    Event::Gps { .. } | Event::Robot { .. } => {}
                }
            }
            for (u, dt) in &controls {
                f.odometry(*u, *dt).unwrap();
            }
            g.bench_function(BenchmarkId::new(*name, m), |b| {
                b.iter_batched(|| f.clone(), |mut f| f.scan(t, &obs).unwrap(), BatchSize::LargeInput)
            });
        }
    }
    g.finish();
}

criterion_group!(benches, step);
criterion_main!(benches);

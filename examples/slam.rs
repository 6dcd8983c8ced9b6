//! SLAM on the bundled Victoria Park log, the job of `bel slam`: FastSLAM 2.0 and EKF-SLAM over
//! the first scans, with their RMS distance to GPS after a best rigid fit.
//!
//! ```sh
//! cargo run --release --example slam [-- SCANS [PARTICLES]]          # default 2000 scans, 100
//! ```

use bel::slam::run::{Algorithm, RunConfig, run};
use bel::slam::victoria;

fn main() -> bel::Result<()> {
    let mut args = std::env::args().skip(1);
    let scans: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(2000);
    let particles: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(100);
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/victoria-park");
    let ds = victoria::load(&dir)?.first_scans(scans);
    let engine = bel::Engine::from_env()?;
    println!("{} scans of {} on {}", ds.scans(), ds.name, engine.describe());
    for (algorithm, n) in [(Algorithm::FastSlam2, particles), (Algorithm::Ekf, 1)] {
        let r = run(&engine, &ds, &RunConfig::new(algorithm, n, 1), |_, _| {})?;
        let rms = r.gps_fit.as_ref().map_or(f64::NAN, |f| f.rms_m);
        println!(
            "  {:<10} x{n:<4} RMS vs GPS {rms:.2} m, {} landmarks, {:.2} s",
            algorithm.name(),
            r.landmarks.len(),
            r.seconds
        );
    }
    Ok(())
}

//! Mesh registration by correlated correspondence, the job of `bel register`: the bundled
//! finger in one pose registered to the finger bent, and the deformed model's mean distance to
//! the scan's corresponding vertices.
//!
//! ```sh
//! cargo run --release --example register [-- MODEL SCAN]             # PLY, OBJ, OFF or STL
//! ```

use bel::geometry::read_mesh;
use bel::registration::{CorrelatedParams, register};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let meshes = concat!(env!("CARGO_MANIFEST_DIR"), "/data/registration/meshes/finger/");
    let model_path = args.next().unwrap_or_else(|| format!("{meshes}finger0.ply"));
    let scan_path = args.next().unwrap_or_else(|| format!("{meshes}finger1.ply"));
    let (model, scan) = (read_mesh(&model_path)?, read_mesh(&scan_path)?);
    let engine = bel::Engine::from_env()?;
    let reg = register(&engine, &model, &scan, &CorrelatedParams::default())?;
    let matched: Vec<f32> = reg
        .correspondence
        .iter()
        .enumerate()
        .filter_map(|(i, s)| s.map(|s| reg.deformed.vertices[i].distance(scan.vertices[s as usize])))
        .collect();
    let mean = matched.iter().sum::<f32>() / matched.len().max(1) as f32;
    println!("{model_path} -> {scan_path} on {}", engine.describe());
    println!(
        "  matched {} of {} model vertices, mean distance deformed-to-match {mean:.4} (object scale {:.3})",
        matched.len(),
        model.vertices.len(),
        model.total_area().sqrt()
    );
    Ok(())
}

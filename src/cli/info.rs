//! `bel info`: what devices exist and what `auto` would run on.

use clap::Args;

use bel::runtime::{list_adapters, wgpu};
use bel::{Backend, Engine};

use super::CliResult;

#[derive(Args, Debug)]
pub struct InfoArgs {
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(args: InfoArgs) -> CliResult<()> {
    let adapters = list_adapters();
    let auto = Engine::new(Backend::Auto).map(|e| e.describe()).unwrap_or_else(|e| format!("error: {e}"));
    let rows: Vec<serde_json::Value> = adapters
        .iter()
        .map(|a| {
            serde_json::json!({
                "name": a.info.name,
                "backend": format!("{:?}", a.info.backend),
                "device_type": format!("{:?}", a.info.device_type),
                "software": a.is_software(),
                "driver": a.info.driver,
                "driver_info": a.info.driver_info,
                "features": relevant_features(&a.features),
                "max_storage_buffer_binding_size": a.limits.max_storage_buffer_binding_size,
                "max_buffer_size": a.limits.max_buffer_size,
                "max_compute_workgroups_per_dimension": a.limits.max_compute_workgroups_per_dimension,
                "max_compute_invocations_per_workgroup": a.limits.max_compute_invocations_per_workgroup,
                "max_compute_workgroup_storage_size": a.limits.max_compute_workgroup_storage_size,
            })
        })
        .collect();
    if args.json {
        let doc = serde_json::json!({
            "adapters": rows,
            "auto": auto,
            "cpu_threads": rayon::current_num_threads(),
        });
        println!("{}", serde_json::to_string_pretty(&doc).expect("json"));
        return Ok(());
    }
    println!("bel {}", env!("CARGO_PKG_VERSION"));
    println!("cpu: {} rayon threads", rayon::current_num_threads());
    if adapters.is_empty() {
        println!("adapters: none (install a Vulkan driver, e.g. mesa-vulkan-drivers for lavapipe)");
    }
    for a in &adapters {
        let l = &a.limits;
        println!(
            "adapter: {} [{:?}, {:?}{}] driver {} {}",
            a.info.name,
            a.info.backend,
            a.info.device_type,
            if a.is_software() { ", software: used only when named by BEL_ADAPTER" } else { "" },
            a.info.driver,
            a.info.driver_info
        );
        println!(
            "  limits: storage binding {} MiB, buffer {} MiB, {} workgroups/dim, {} invocations/workgroup, {} KiB workgroup memory",
            l.max_storage_buffer_binding_size >> 20,
            l.max_buffer_size >> 20,
            l.max_compute_workgroups_per_dimension,
            l.max_compute_invocations_per_workgroup,
            l.max_compute_workgroup_storage_size >> 10
        );
        println!("  features bel cares about: {}", relevant_features(&a.features).join(", "));
    }
    println!("auto picks: {auto}");
    Ok(())
}

/// The adapter features that matter to bel's kernels (the full list is long and mostly about
/// textures).
fn relevant_features(f: &wgpu::Features) -> Vec<&'static str> {
    use wgpu::Features as F;
    [
        (F::SHADER_F64, "shader-f64"),
        (F::SHADER_INT64, "shader-int64"),
        (F::SUBGROUP, "subgroup"),
        (F::TIMESTAMP_QUERY, "timestamp-query"),
        (F::SHADER_F16, "shader-f16"),
        (F::PIPELINE_CACHE, "pipeline-cache"),
    ]
    .into_iter()
    .filter(|(flag, _)| f.contains(*flag))
    .map(|(_, name)| name)
    .collect()
}

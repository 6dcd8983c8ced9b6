//! Runtime behaviour: backend parsing, adapter choice errors, one pipeline per entry point
//! reused across calls, pooled buffers reused.

mod common;

use bel::{Backend, BelError, Engine, GpuOptions};

#[test]
fn backends_parse_and_reject_unknown_names() {
    assert_eq!("CPU".parse::<Backend>().unwrap(), Backend::Cpu);
    assert_eq!(" gpu ".parse::<Backend>().unwrap(), Backend::Gpu);
    assert_eq!("auto".parse::<Backend>().unwrap(), Backend::Auto);
    let e = "cuda".parse::<Backend>().unwrap_err();
    assert!(matches!(e, BelError::UnknownBackend(_)) && e.to_string().contains("cpu, gpu or auto"));
}

#[test]
fn a_missing_adapter_is_a_typed_error_listing_what_exists() {
    let opts = GpuOptions { adapter: Some("no-such-adapter-xyz".into()), ..GpuOptions::default() };
    match Engine::gpu(&opts) {
        Err(BelError::NoAdapter { wanted, available }) => {
            assert!(wanted.contains("no-such-adapter-xyz"));
            assert!(available.to_lowercase().contains(&common::adapter().to_lowercase()), "{available}");
        }
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("found an adapter that does not exist"),
    }
}

#[test]
fn auto_never_picks_a_software_adapter_unless_named() {
    let engine = Engine::with_options(Backend::Auto, &GpuOptions::default()).unwrap();
    if let Some(gpu) = engine.device() {
        assert_ne!(gpu.info().device_type, bel::runtime::DeviceType::Cpu, "auto chose {}", gpu.info().name);
    }
    let named = GpuOptions { adapter: Some(common::adapter()), ..GpuOptions::default() };
    assert_eq!(Engine::with_options(Backend::Auto, &named).unwrap().backend(), Backend::Gpu);
}

#[test]
fn pipelines_and_buffers_are_reused() {
    let engine = common::gpu_with(GpuOptions::default());
    let gpu = engine.device().unwrap();
    let logw: Vec<f32> = (0..5000).map(|i| -(i as f32) * 1e-3).collect();
    engine.normalize_log_weights(&logw).unwrap();
    let compiled = gpu.pipelines_compiled();
    assert_eq!(compiled, 3, "lse_partial, lse_combine, normalize");
    let pooled = gpu.pool().pooled();
    assert!(pooled > 0);
    for _ in 0..5 {
        engine.normalize_log_weights(&logw).unwrap();
    }
    assert_eq!(gpu.pipelines_compiled(), compiled, "no recompilation");
    assert_eq!(gpu.pool().pooled(), pooled, "the same buffers came back");
}

#[test]
fn a_binding_off_its_kernel_s_slots_is_an_error_before_recording() {
    use bel::kernels::RNG;
    use bel::kernels::rng::RngParams;
    use bel_host::runtime::Binding;
    let gpu = common::gpu().device().expect("a GPU engine");
    let out = gpu.storage(16);
    let params = RngParams { blocks: 1, len: 4, ..RngParams::default() };
    let record = |params_binding: u32, index: u32| {
        let mut enc = gpu.encoder();
        let b = [Binding { index, buffer: &out, offset: 0, size: 16 }];
        gpu.record(&mut enc, (&RNG, "fill_uniform"), params_binding, &params, &b, 1)
    };
    assert!(record(0, 1).is_ok());
    let wrong = |e: BelError| e.to_string();
    assert!(wrong(record(1, 1).unwrap_err()).contains("not a uniform slot"));
    assert!(wrong(record(0, 7).unwrap_err()).contains("binding 7 is not a storage slot"));
    assert!(wrong(record(0, 0).unwrap_err()).contains("not a storage slot"));
}

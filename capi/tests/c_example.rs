//! The C ABI from C: the header is cbindgen's output of `src/lib.rs`, and `examples/alarm.c`
//! compiles against it, links `libbelc` and prints what the Rust API answers.

use std::path::{Path, PathBuf};
use std::process::Command;

use bel::pgm::infer::query::{Method, Options, infer};
use bel::pgm::io::read_model;
use bel::pgm::model::evidence::ClgEvidence;

fn crate_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The folder of this test's profile (the test binary sits in its `deps/`), with `libbelc`
/// built into it: cargo builds only the rlib for integration tests, so the test asks cargo
/// for the cdylib (a link of what is already compiled).
fn lib_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(Path::parent).unwrap().to_path_buf();
    let mut build = Command::new(env!("CARGO"));
    build.args(["build", "-q", "-p", "bel-capi", "--lib"]);
    if dir.ends_with("release") {
        build.arg("--release");
    }
    let out = build.output().expect("run cargo");
    assert!(out.status.success(), "cargo build -p bel-capi: {}", String::from_utf8_lossy(&out.stderr));
    dir
}

#[test]
fn the_header_is_cbindgens_output() {
    let config = cbindgen::Config::from_file(crate_dir().join("cbindgen.toml")).unwrap();
    let mut generated = Vec::new();
    cbindgen::Builder::new()
        .with_crate(crate_dir())
        .with_config(config)
        .generate()
        .expect("cbindgen reads the crate")
        .write(&mut generated);
    let header = crate_dir().join("include/bel.h");
    let committed = std::fs::read(&header).unwrap_or_default();
    if committed != generated {
        std::fs::write(&header, &generated).unwrap();
        panic!("include/bel.h was stale and has been regenerated: commit it");
    }
}

#[test]
fn the_c_example_answers_as_the_rust_api() {
    let dir = lib_dir();
    assert!(dir.join("libbelc.so").exists() || dir.join("libbelc.dylib").exists(), "no libbelc in {dir:?}");
    let exe = std::env::temp_dir().join(format!("bel-alarm-{}", std::process::id()));
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let out = Command::new(&cc)
        .arg(crate_dir().join("examples/alarm.c"))
        .arg("-I")
        .arg(crate_dir().join("include"))
        .arg("-L")
        .arg(&dir)
        .args(["-lbelc", "-lm", "-o"])
        .arg(&exe)
        .output()
        .expect("a C compiler (cc; set CC)");
    assert!(out.status.success(), "{cc}: {}", String::from_utf8_lossy(&out.stderr));
    let alarm = crate_dir().join("../data/bayesian-networks/alarm.bif");
    let run = Command::new(&exe).arg(&alarm).env("LD_LIBRARY_PATH", &dir).output().unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout).to_string();
    assert!(run.status.success(), "{stdout}{}", String::from_utf8_lossy(&run.stderr));

    let model = read_model(&alarm).unwrap();
    let e = ClgEvidence {
        discrete: vec![("HR".into(), "HIGH".into()), ("SAO2".into(), "LOW".into())],
        ..ClgEvidence::default()
    };
    let answer = infer(&model, Method::Exact, &e, &bel::Engine::cpu(), Options::default()).unwrap();
    let bel::pgm::model::Model::Discrete(net) = &model else { panic!("alarm is discrete") };
    let lvf = net.variables.iter().position(|v| v.name == "LVFAILURE").unwrap();
    let value = |prefix: &str| -> f64 {
        let line = stdout.lines().find(|l| l.starts_with(prefix)).unwrap_or_else(|| panic!("{prefix} in {stdout}"));
        line.rsplit(' ').next().unwrap().parse().unwrap()
    };
    assert!((value("log P(e) =") - answer.log_prob_evidence).abs() < 1e-11);
    for (s, state) in net.variables[lvf].states.iter().enumerate() {
        assert!((value(&format!("P(LVFAILURE = {state} | e) =")) - answer.marginals[lvf][s]).abs() < 1e-11);
    }
    assert!(stdout.contains("batch: 1000 cases"), "{stdout}");
    assert!(stdout.contains("bad state: status 1: case 0: state 7 of HR is out of range"), "{stdout}");
}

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

/// Compiles `examples/<name>.c` against the header, links `libbelc`, runs it on `input` and
/// returns what it printed (after checking it exited with 0).
fn run_example(name: &str, input: &Path) -> String {
    let dir = lib_dir();
    assert!(dir.join("libbelc.so").exists() || dir.join("libbelc.dylib").exists(), "no libbelc in {dir:?}");
    let exe = std::env::temp_dir().join(format!("bel-{name}-{}", std::process::id()));
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let out = Command::new(&cc)
        .arg(crate_dir().join(format!("examples/{name}.c")))
        .arg("-I")
        .arg(crate_dir().join("include"))
        .arg("-L")
        .arg(&dir)
        .args(["-lbelc", "-lm", "-o"])
        .arg(&exe)
        .output()
        .expect("a C compiler (cc; set CC)");
    assert!(out.status.success(), "{cc}: {}", String::from_utf8_lossy(&out.stderr));
    let run = Command::new(&exe).arg(input).env("LD_LIBRARY_PATH", &dir).output().unwrap();
    let _ = std::fs::remove_file(&exe);
    let stdout = String::from_utf8_lossy(&run.stdout).to_string();
    assert!(run.status.success(), "{stdout}{}", String::from_utf8_lossy(&run.stderr));
    stdout
}

/// The number ending the line of `stdout` that starts with `prefix` (before any bracket).
fn value(stdout: &str, prefix: &str) -> f64 {
    let line = stdout.lines().find(|l| l.starts_with(prefix)).unwrap_or_else(|| panic!("{prefix} in {stdout}"));
    line.split(" (").next().unwrap().rsplit(' ').next().unwrap().parse().unwrap()
}

#[test]
fn the_c_example_answers_as_the_rust_api() {
    let alarm = crate_dir().join("../data/bayesian-networks/alarm.bif");
    let stdout = run_example("alarm", &alarm);
    let model = read_model(&alarm).unwrap();
    let e = ClgEvidence {
        discrete: vec![("HR".into(), "HIGH".into()), ("SAO2".into(), "LOW".into())],
        ..ClgEvidence::default()
    };
    let answer = infer(&model, Method::Exact, &e, &bel::Engine::cpu(), Options::default()).unwrap();
    let bel::pgm::model::Model::Discrete(net) = &model else { panic!("alarm is discrete") };
    let lvf = net.variables.iter().position(|v| v.name == "LVFAILURE").unwrap();
    let value = |prefix: &str| value(&stdout, prefix);
    assert!((value("log P(e) =") - answer.log_prob_evidence).abs() < 1e-11);
    for (s, state) in net.variables[lvf].states.iter().enumerate() {
        assert!((value(&format!("P(LVFAILURE = {state} | e) =")) - answer.marginals[lvf][s]).abs() < 1e-11);
    }
    assert!(stdout.contains("batch: 1000 cases"), "{stdout}");
    assert!(stdout.contains("bad state: status 1: case 0: state 7 of HR is out of range"), "{stdout}");
}

/// `examples/tanks.c` samples a run of the two tanks, tracks its sensors with `hybrid:20` and
/// a batch of 64 runs with `prune:5`: its numbers are the Rust API's to 1e-11, and bad input
/// comes back as a status and message.
#[test]
fn the_tanks_example_tracks_as_the_rust_api() {
    use bel::dbn::hybrid::run::{Method, track, track_many};
    use bel::dbn::hybrid::sequences::HybridSequence;
    use bel::dbn::hybrid::{HybridDbn, HybridSlice};

    let path = crate_dir().join("../data/bayesian-networks/dbn/two_tanks.json");
    let stdout = run_example("tanks", &path);
    let value = |prefix: &str| value(&stdout, prefix);
    let net = bel::dbn::json::read_hybrid(&path).unwrap();
    let observe = |net: &HybridDbn, seed: u64| -> Vec<HybridSlice> {
        net.sample(seed, 40)
            .unwrap()
            .into_iter()
            .map(|(d, x)| HybridSlice {
                discrete: net.discrete.variables.iter().zip(&d).map(|(v, &s)| v.observed.then_some(s)).collect(),
                continuous: net.continuous.iter().zip(&x).map(|(c, &v)| c.observed.then_some(v)).collect(),
            })
            .collect()
    };
    let cpu = bel::Engine::cpu();
    let hybrid: Method = "hybrid:20".parse().unwrap();
    let t = track(&net, &hybrid, &cpu, 1, &observe(&net, 11)).unwrap();
    assert!((value("log-likelihood =") - t.log_likelihood).abs() < 1e-11, "{stdout}");
    let last = t.marginals.len() - 1;
    for (v, var) in net.discrete.variables.iter().enumerate() {
        let got = value(&format!("P({} = {} | sensors) =", var.name, var.states[1]));
        assert!((got - t.marginals[last][v][1]).abs() < 1e-11, "{}: {got} vs {}", var.name, t.marginals[last][v][1]);
    }
    for (c, var) in net.continuous.iter().enumerate() {
        let line = stdout.lines().find(|l| l.starts_with(&format!("E[{}] =", var.name))).unwrap();
        let mean: f64 = line.split(' ').nth(2).unwrap().parse().unwrap();
        assert!((mean - t.means[last][c]).abs() < 1e-9 * t.means[last][c].abs().max(1.0), "{line}");
    }
    let runs: Vec<HybridSequence> = (0..64)
        .map(|r| HybridSequence { evidence: observe(&net, 100 + r), truth: vec![HybridSlice::default(); 40] })
        .collect();
    let batch = track_many(&net, &"prune:5".parse().unwrap(), &cpu, 1, &runs).unwrap();
    assert!((value("batch: 64 runs, log-likelihood of run 1 =") - batch[1].log_likelihood).abs() < 1e-11);
    assert!(stdout.contains("bad method: status 1: "), "{stdout}");
    assert!(stdout.contains("bad state: status 1: step 0: state 5 of Pump is out of range"), "{stdout}");
}

/// A hybrid model with softmax sensors: its sensors are counted and named after the 2TBN's
/// variables, sampled as discrete entries after them, and tracked through the ABI as the Rust
/// API tracks the same arrays (marginals of the 2TBN's variables only).
#[test]
fn softmax_sensors_are_sampled_and_tracked_as_the_rust_api() {
    use belc::hybrid::*;
    let path = crate_dir().join("../data/bayesian-networks/dbn/float_switch.json");
    let c_path = std::ffi::CString::new(path.to_str().unwrap()).unwrap();
    let mut h: *mut BelHybrid = std::ptr::null_mut();
    // SAFETY: a NUL-terminated path and a pointer to write the handle to; the handle is used
    // while live and freed once; the arrays hold the sizes the ABI documents.
    unsafe {
        assert_eq!(bel_hybrid_open(c_path.as_ptr(), &mut h), belc::BelStatus::Ok);
        let (nd, ns, nc) = (bel_hybrid_discrete(h), bel_hybrid_sensors(h), bel_hybrid_continuous(h));
        assert_eq!((nd, ns, nc), (1, 1, 2));
        let name = std::ffi::CStr::from_ptr(bel_hybrid_discrete_name(h, nd, usize::MAX)).to_str().unwrap();
        assert_eq!((name, bel_hybrid_states(h, nd)), ("HighSwitch", 2));
        assert!(bel_hybrid_discrete_name(h, nd + ns, usize::MAX).is_null());
        let steps = 30;
        let (mut d, mut c) = (vec![-7i64; steps * (nd + ns)], vec![f64::NAN; steps * nc]);
        assert_eq!(bel_hybrid_sample(h, 5, steps, true, d.as_mut_ptr(), c.as_mut_ptr()), belc::BelStatus::Ok);
        assert!(d.chunks(2).all(|r| r[0] == -1 && (0..2).contains(&r[1])), "leak hidden, switch read: {d:?}");
        let method = std::ffi::CString::new("exact").unwrap();
        let (mut m, mut mean, mut var, mut ll) =
            (vec![0.0; steps * 2], vec![0.0; steps * nc], vec![0.0; steps * nc], [0.0]);
        let status = bel_hybrid_track(
            h,
            std::ptr::null(),
            method.as_ptr(),
            1,
            1,
            steps,
            d.as_ptr(),
            c.as_ptr(),
            m.as_mut_ptr(),
            m.len(),
            mean.as_mut_ptr(),
            var.as_mut_ptr(),
            ll.as_mut_ptr(),
        );
        assert_eq!(status, belc::BelStatus::Ok);
        let net = bel::dbn::json::read_hybrid(&path).unwrap();
        let slices = bel::dbn::hybrid::sequences::from_arrays(&net, steps, &d, &c).unwrap();
        let rust =
            bel::dbn::hybrid::run::track(&net, &"exact".parse().unwrap(), &bel::Engine::cpu(), 1, &slices).unwrap();
        assert!((ll[0] - rust.log_likelihood).abs() < 1e-12);
        for t in 0..steps {
            assert!((m[2 * t + 1] - rust.marginals[t][0][1]).abs() < 1e-12, "step {t}");
            assert!((mean[t * nc] - rust.means[t][0]).abs() < 1e-12, "step {t}");
        }
        bel_hybrid_free(h);
    }
}

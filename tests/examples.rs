//! The programs in `examples/` (one per job: infer, track, learn, slam, register) run from a
//! folder outside the checkout and print what their docs promise. A plain `cargo test` builds
//! them beside the tests (`target/<profile>/examples/`); `cargo test --test examples` alone does
//! not, so run `cargo build --examples` first there.

use std::process::Command;

fn example(name: &str, args: &[&str]) -> String {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(|deps| deps.parent()).unwrap().join("examples");
    let out = Command::new(dir.join(name))
        .args(args)
        .env("BEL_BACKEND", "cpu")
        .current_dir(std::env::temp_dir())
        .output()
        .unwrap_or_else(|e| panic!("example {name} in {}: {e}", dir.display()));
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{name}: {}\n{stdout}", String::from_utf8_lossy(&out.stderr));
    stdout
}

/// The numbers on the line that starts with `label` (after it).
fn numbers(text: &str, label: &str) -> Vec<f64> {
    let line = text.lines().map(str::trim).find(|l| l.starts_with(label)).unwrap_or_else(|| panic!("{label}:\n{text}"));
    line[label.len()..]
        .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-'))
        .filter_map(|t| t.parse().ok())
        .collect()
}

#[test]
fn infer_gives_asia_its_evidence_probability_and_raises_lung_cancer() {
    let out = example("infer", &[]);
    // P(xray = yes) in asia: 0.11029 (pyAgrum and bel's exact engines agree).
    let log_p = numbers(&out, "log P(evidence) =")[0];
    assert!((log_p - 0.110_29f64.ln()).abs() < 1e-4, "{out}");
    let lung = numbers(&out, "lung: yes");
    assert!(lung[0] > 0.45, "P(lung | xray) {lung:?}\n{out}");
    let err = Command::new(std::env::current_exe().unwrap().parent().unwrap().parent().unwrap().join("examples/infer"))
        .args([concat!(env!("CARGO_MANIFEST_DIR"), "/data/bayesian-networks/asia.bif"), "xray"])
        .output()
        .unwrap();
    assert!(!err.status.success() && String::from_utf8_lossy(&err.stderr).contains("var=state"));
}

#[test]
fn track_follows_the_exact_filter_and_learn_fits_the_data_at_least_as_well_as_the_truth() {
    let out = example("track", &[]);
    let ll = numbers(&out, "log-likelihood");
    assert!((ll[0] - ll[1]).abs() < 1e-2, "tracker {} vs exact {}\n{out}", ll[0], ll[1]);
    let out = example("learn", &[]);
    let ll = numbers(&out, "log-likelihood of the data: learned");
    assert!(ll[0] >= ll[1] - 1e-6, "EM's tables {} vs the true network's {}\n{out}", ll[0], ll[1]);
}

#[test]
fn slam_and_register_run_on_the_bundled_data() {
    let out = example("slam", &["1000", "20"]);
    for algo in ["fastslam2", "ekf"] {
        let rms = numbers(&out, algo)[1];
        assert!(rms < 3.0, "{algo}: {rms} m\n{out}");
    }
    let out = example("register", &[]);
    let n = numbers(&out, "matched");
    let (matched, total, mean, scale) = (n[0], n[1], n[2], n[3]);
    assert!(matched >= 0.95 * total && mean < 0.02 * scale, "{out}");
}

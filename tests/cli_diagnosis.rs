//! The RWGS-like plant end to end: `bel sample rwgs --scenario`, `bel track` on it,
//! `bel figure diagnosis` (the seed's Figure 5) and `bel bench diagnosis`, on small plants.

use std::path::{Path, PathBuf};

use serde_json::Value;

mod common;
use common::cli::{bel, ok, p};

fn scratch(name: &str) -> PathBuf {
    common::cli::scratch("cli-diagnosis", name)
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn a_sampled_heater_shutdown_is_tracked_to_its_truth() {
    let dir = scratch("track");
    ok(&bel(&["sample", "rwgs", "--scenario", "heater_shutdown", "--steps", "25", "--out", p(&dir)]));
    let obs = dir.join("samples.csv");
    let header = std::fs::read_to_string(&obs).unwrap().lines().next().unwrap().to_string();
    assert!(header.starts_with("Mode,yPs,") && header.contains("true:Heater") && header.contains("yT77"), "{header}");
    let bundled = concat!(env!("CARGO_MANIFEST_DIR"), "/data/bayesian-networks/dbn/rwgs.json");
    let out = dir.join("out");
    ok(&bel(&["track", bundled, p(&obs), "--method", "hybrid:3:succ=8", "--out", p(&out)]));
    let m = json(&out.join("metrics.json"));
    assert!(m["truth"]["p_true"].as_f64().unwrap() > 0.95, "{m}");
    let post = std::fs::read_to_string(out.join("posteriors.csv")).unwrap();
    let p_shutdown = |step: usize| -> f64 {
        let line = post.lines().find(|l| l.starts_with(&format!("{step},Heater,shutdown,"))).unwrap();
        line.split(',').nth(3).unwrap().parse().unwrap()
    };
    assert!(p_shutdown(10) < 0.1 && p_shutdown(12) > 0.9, "{} {}", p_shutdown(10), p_shutdown(12));
}

#[test]
fn scenarios_need_the_plant_and_a_known_name() {
    let e = bel(&["sample", "bat", "--scenario", "nominal"]);
    assert!(!e.status.success() && String::from_utf8_lossy(&e.stderr).contains("rwgs"));
    let e = bel(&["sample", "rwgs", "--scenario", "meltdown", "--zones", "2"]);
    assert!(!e.status.success() && String::from_utf8_lossy(&e.stderr).contains("heater_shutdown"));
    let e = bel(&["sample", "rwgs", "--zones", "0"]);
    assert!(!e.status.success() && String::from_utf8_lossy(&e.stderr).contains("zones"));
}

#[test]
fn figure_5_draws_the_tracker_the_particle_filters_and_the_exact_filter() {
    let dir = scratch("figure");
    ok(&bel(&["figure", "diagnosis", "--zones", "5", "--runs", "2", "--method", "hybrid:3:succ=8", "--out", p(&dir)]));
    for f in ["figure5.png", "figure5.svg", "figure5.json"] {
        assert!(std::fs::metadata(dir.join(f)).unwrap().len() > 1000, "{f}");
    }
    let doc = json(&dir.join("figure5.json"));
    let curves = doc["results"].as_array().unwrap();
    // The tracker and two particle filters on the full plant; on the reduced one the exact
    // filter, the tracker and two particle filters.
    assert_eq!(curves.len(), 7);
    let first_alarm = |c: &Value| c["p_shutdown"].as_array().unwrap().iter().position(|p| p.as_f64().unwrap() > 0.5);
    assert_eq!(first_alarm(&curves[0]), Some(12), "{}", curves[0]);
    let exact = curves.iter().find(|c| c["method"] == "exact").unwrap();
    assert_eq!(first_alarm(exact), Some(12));
    assert!(curves.iter().filter(|c| c["particles"].is_u64()).count() == 4);
}

#[test]
fn the_bench_reports_every_method_and_the_cut_loop() {
    let dir = scratch("bench");
    let out = dir.join("scenarios");
    ok(&bel(&[
        "bench",
        "diagnosis",
        "--scenarios",
        "4",
        "--steps",
        "14",
        "--zones",
        "3",
        "--methods",
        "hybrid:3:succ=8,rbpf:20",
        "--lagged",
        "--out",
        p(&out),
    ]));
    let rows = json(&out.join("bench_diagnosis.json"))["results"].as_array().unwrap().clone();
    assert_eq!(rows.len(), 3);
    assert_eq!(rows[2]["time_scales"], "lagged");
    assert!(rows.iter().all(|r| r["scenarios"] == 4 && r["seconds_per_step"].as_f64().unwrap() > 0.0));
    assert!(std::fs::read_to_string(out.join("bench_diagnosis.csv")).unwrap().lines().count() == 4);
    let sizes = dir.join("sizes");
    ok(&bel(&[
        "bench",
        "diagnosis",
        "--sizes",
        "2,6",
        "--steps",
        "12",
        "--methods",
        "hybrid:2:succ=8",
        "--out",
        p(&sizes),
    ]));
    let rows = json(&sizes.join("bench_diagnosis.json"))["results"].as_array().unwrap().clone();
    assert_eq!(rows.iter().map(|r| r["continuous"].as_u64().unwrap()).collect::<Vec<_>>(), [26, 34]);
}

//! `bel sample` and `bel learn` on networks without time, end to end: the README's cases file
//! made and answered by `bel infer`, CLG cases, CPTs learned back from complete and holed
//! data, and the usage errors.

use std::path::{Path, PathBuf};

use serde_json::Value;

mod common;
use common::cli::{bel, ok, p};

fn scratch(name: &str) -> PathBuf {
    common::cli::scratch("cli-network-data", name)
}

fn data(rel: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/bayesian-networks").join(rel).display().to_string()
}

fn rows(path: &Path) -> Vec<Vec<String>> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let mut out = vec![r.headers().unwrap().iter().map(str::to_string).collect()];
    out.extend(r.records().map(|rec| rec.unwrap().iter().map(str::to_string).collect()));
    out
}

/// `bel sample ARGS --out dir/name`, and the samples.csv it wrote there.
fn sample(dir: &Path, name: &str, args: &[&str]) -> std::path::PathBuf {
    let out = dir.join(name);
    let said = ok(&bel(&[&["sample"], args, &["--out", p(&out)]].concat()));
    let csv = out.join("samples.csv");
    assert!(said.contains(p(&csv)), "{said}");
    csv
}

#[test]
fn sampled_cases_with_holes_are_a_batch_for_infer() {
    let dir = scratch("cases");
    let alarm = data("alarm.bif");
    let cases = sample(&dir, "cases", &[&alarm, "--cases", "300", "--missing", "0.7", "--seed", "4"]);
    let table = rows(&cases);
    assert_eq!(table.len(), 301);
    assert_eq!(table[0].len(), 37);
    let cells: Vec<&String> = table[1..].iter().flatten().collect();
    let empty = cells.iter().filter(|c| c.is_empty()).count() as f64 / cells.len() as f64;
    assert!((empty - 0.7).abs() < 0.02, "{empty} of the cells are empty");
    // The same seed draws the same cases.
    let again = sample(&dir, "again", &[&alarm, "--cases", "300", "--missing", "0.7", "--seed", "4"]);
    assert_eq!(std::fs::read(&cases).unwrap(), std::fs::read(&again).unwrap());
    let out = ok(&bel(&["infer", &data("alarm.bif"), "--evidence-file", p(&cases), "--backend", "cpu"]));
    let answers: Vec<Value> = out.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(answers.len(), 300);
    assert!(answers.iter().all(|a| a["log_prob_evidence"].as_f64().is_some_and(|l| l < 0.0 && l.is_finite())));
}

#[test]
fn clg_and_augmented_networks_are_sampled_with_numbers_for_continuous_variables() {
    let dir = scratch("clg");
    for (net, columns) in [("clg/incinerator.json", 9), ("clg/crop.json", 4)] {
        let out = sample(&dir, "out", &[&data(net), "--cases", "2000", "--seed", "1"]);
        let table = rows(&out);
        assert_eq!(table[0].len(), columns, "{net}");
        // Price (crop) and Mout (incinerator) are continuous: every cell a finite number.
        let last = table[0].len() - 1;
        let xs: Vec<f64> = table[1..].iter().map(|r| r[last].parse::<f64>().unwrap()).collect();
        assert!(xs.iter().all(|x| x.is_finite()), "{net}");
    }
    // Crop's Subsidize is a root with P(yes) = 0.3.
    let table = rows(&dir.join("out/samples.csv"));
    let yes = table[1..].iter().filter(|r| r[0] == "yes").count() as f64 / 2000.0;
    assert!((yes - 0.3).abs() < 0.04, "P(Subsidize = yes) sampled {yes}");
}

/// Marginals of every variable of `net` without evidence, by `bel infer`.
fn prior_marginals(net: &str) -> Value {
    serde_json::from_str::<Value>(&ok(&bel(&["infer", net, "--backend", "cpu"]))).unwrap()["marginals"].clone()
}

#[test]
fn learned_cpts_reproduce_the_generating_network() {
    let dir = scratch("learn");
    let want = prior_marginals(&data("asia.bif"));
    for (missing, start) in [("0", "given"), ("0.3", "uniform")] {
        let asia = data("asia.bif");
        let cases = sample(
            &dir,
            &format!("cases-{missing}"),
            &[&asia, "--cases", "20000", "--missing", missing, "--seed", "2"],
        );
        let learned = dir.join(format!("learned-{missing}"));
        let out = ok(&bel(&["learn", &asia, p(&cases), "--out", p(&learned), "--start", start]));
        assert!(out.contains(if missing == "0" { "closed form" } else { "by EM" }), "{out}");
        let metrics: Value =
            serde_json::from_str(&std::fs::read_to_string(learned.join("metrics.json")).unwrap()).unwrap();
        let lls = metrics["log_likelihood"].as_array().unwrap();
        assert!(
            lls.windows(2).all(|w| w[1].as_f64() >= w[0].as_f64().map(|l| l - 1e-6)),
            "EM's log-likelihood falls: {metrics}"
        );
        let got = prior_marginals(p(&learned.join("learned.bif")));
        for (var, states) in want.as_object().unwrap() {
            for (state, w) in states.as_object().unwrap() {
                let g = got[var][state].as_f64().unwrap();
                assert!((g - w.as_f64().unwrap()).abs() < 0.015, "missing {missing}: P({var} = {state}) {g} vs {w}");
            }
        }
    }
    // bel's JSON as the output format.
    let json_out = dir.join("json");
    let cases = dir.join("cases-0/samples.csv");
    ok(&bel(&[
        "learn",
        &data("asia.bif"),
        p(&cases),
        "--out",
        p(&json_out),
        "--pseudo-count",
        "1",
        "--format",
        "json",
    ]));
    assert!(prior_marginals(p(&json_out.join("learned.json")))["smoke"]["yes"].as_f64().is_some());
}

#[test]
fn usage_errors_name_the_problem() {
    let dir = scratch("errors");
    let cases = sample(&dir, "cases", &[&data("asia.bif"), "--cases", "10"]);
    let fails = |args: &[&str], says: &str| {
        let out = bel(args);
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(!out.status.success() && err.contains(says), "{args:?}: {err}");
    };
    fails(&["learn", &data("asia.bif"), p(&cases), "--out", p(&dir.join("x")), "--format", "csv"], "--format");
    fails(&["learn", "water", p(&cases), "--out", p(&dir.join("x")), "--format", "bif"], "learned.json");
    fails(&["learn", &data("asia.bif"), p(&cases), "--out", p(&dir.join("x")), "--start", "flat"], "--start flat");
    fails(&["learn", &data("clg/incinerator.json"), p(&cases), "--out", p(&dir.join("x"))], "discrete");
    fails(&["sample", &data("asia.bif"), "--missing", "1.5"], "--missing");
    // --out is a folder: the file names these commands took before are refused, not made into
    // folders, and exit as usage errors.
    for args in [
        vec!["sample", "bat", "--out", p(&dir.join("obs.csv"))],
        vec!["learn", &data("asia.bif"), p(&cases), "--out", p(&dir.join("learned.bif"))],
        vec!["bench", "dbn", "--out", p(&dir.join("bench.json"))],
    ] {
        let out = bel(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(String::from_utf8_lossy(&out.stderr).contains("names a folder"), "{args:?}");
        assert!(["obs.csv", "learned.bif", "bench.json"].iter().all(|f| !dir.join(f).exists()));
    }
    fails(&["sample", &data("asia.bif"), "--sequences", "3"], "--cases");
    let uai = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/uai2014/Grids_12.uai");
    fails(&["sample", p(&uai)], "Markov");
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "smoke,asia\nyes,maybe\n").unwrap();
    fails(&["learn", &data("asia.bif"), p(&bad), "--out", p(&dir.join("x"))], "maybe");
}

#[test]
fn convert_writes_every_format_and_each_answers_like_the_original() {
    let dir = scratch("convert");
    let want = prior_marginals(&data("alarm.bif"));
    for ext in ["bif", "xml", "net", "json"] {
        let out = dir.join(format!("alarm.{ext}"));
        let said = ok(&bel(&["convert", &data("alarm.bif"), p(&out)]));
        assert!(said.contains("wrote"), "{said}");
        assert_eq!(prior_marginals(p(&out)), want, "alarm through .{ext}");
    }
    // UAI keeps no names: compare by position.
    let uai = dir.join("alarm.uai");
    ok(&bel(&["convert", &data("alarm.bif"), p(&uai)]));
    let got = prior_marginals(p(&uai));
    let net = bel::pgm::io::bif::read(Path::new(&data("alarm.bif"))).unwrap();
    for (i, v) in net.variables.iter().enumerate() {
        for (s, state) in v.states.iter().enumerate() {
            let (g, w) = (got[i.to_string()][s.to_string()].as_f64().unwrap(), want[&v.name][state].as_f64().unwrap());
            assert!((g - w).abs() < 1e-12, "{} = {state}: {g} vs {w}", v.name);
        }
    }
    // A CLG network goes to Hugin and back; BIF cannot hold it (a usage error, exit 2).
    let net_file = dir.join("incinerator.net");
    ok(&bel(&["convert", &data("clg/incinerator.json"), p(&net_file)]));
    assert_eq!(prior_marginals(p(&net_file)), prior_marginals(&data("clg/incinerator.json")));
    let o = bel(&["convert", &data("clg/incinerator.json"), p(&dir.join("x.bif"))]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("can be written as .net, .json"));
}

#[test]
fn structure_learning_writes_the_network_and_its_distance_to_the_truth() {
    let dir = scratch("structure");
    let cases = sample(&dir, "cases", &[&data("cancer.bif"), "--cases", "5000", "--seed", "3"]);
    let out = dir.join("learned");
    let said = ok(&bel(&["learn", &data("cancer.bif"), p(&cases), "--structure", "--out", p(&out)]));
    assert!(said.contains("SHD"), "{said}");
    let m: Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["cases"], 5000);
    // Cancer's five variables: the learned graph is within two arcs of the truth's four and
    // fits the data no worse than the truth does (up to BIC's penalty on extra arcs).
    assert!(m["structural_hamming_distance"].as_u64().unwrap() <= 2, "{m}");
    assert!(m["log_likelihood"].as_f64().unwrap() >= m["true_log_likelihood"].as_f64().unwrap() - 10.0, "{m}");
    let learned = out.join("learned.bif");
    assert!(prior_marginals(p(&learned))["Cancer"]["True"].as_f64().is_some());
    // The graph against the truth's: one line per arc, the SHD's arcs marked.
    let dot = std::fs::read_to_string(out.join("learned.dot")).unwrap();
    assert!(dot.starts_with("digraph") && dot.trim_end().ends_with('}'), "{dot}");
    let marked = dot.lines().filter(|l| l.contains("color=")).count() as u64;
    assert_eq!(marked, m["structural_hamming_distance"].as_u64().unwrap(), "{dot}");
    // The same comparison drawn: the legend's reversed, extra and missed arcs are the SHD.
    let svg = std::fs::read_to_string(out.join("learned.svg")).unwrap();
    let count = |what: &str| -> u64 {
        let at = svg.find(what).unwrap_or_else(|| panic!("{what} not in the picture")) + what.len();
        svg[at..].split(')').next().unwrap().parse().unwrap()
    };
    let drawn = count("reversed (") + count("not in the truth (") + count("missed (");
    assert_eq!(drawn, m["structural_hamming_distance"].as_u64().unwrap());
    assert!(std::fs::read(out.join("learned.png")).unwrap().starts_with(b"\x89PNG"));
}

/// H (two states) -> A, B, C, D, and D -> E; `with_h` false gives the observed variables alone
/// (any tables: `bel learn --structure` takes only their names and states from it).
fn planted_bif(with_h: bool) -> String {
    let var = |n: &str| format!("variable {n} {{\n  type discrete [ 2 ] {{ s0, s1 }};\n}}\n");
    let mut text = String::from("network planted {\n}\n");
    let names: &[&str] = if with_h { &["H", "A", "B", "C", "D", "E"] } else { &["A", "B", "C", "D", "E"] };
    for n in names {
        text.push_str(&var(n));
    }
    if with_h {
        text.push_str("probability ( H ) {\n  table 0.4, 0.6;\n}\n");
        for c in ["A", "B", "C", "D"] {
            text.push_str(&format!("probability ( {c} | H ) {{\n  (s0) 0.9, 0.1;\n  (s1) 0.15, 0.85;\n}}\n"));
        }
    } else {
        for c in ["A", "B", "C", "D"] {
            text.push_str(&format!("probability ( {c} ) {{\n  table 0.5, 0.5;\n}}\n"));
        }
    }
    text.push_str("probability ( E | D ) {\n  (s0) 0.7, 0.3;\n  (s1) 0.2, 0.8;\n}\n");
    text
}

#[test]
fn structure_learning_finds_a_planted_hidden_common_cause() {
    let dir = scratch("hidden");
    let (truth, observed) = (dir.join("planted.bif"), dir.join("observed.bif"));
    std::fs::write(&truth, planted_bif(true)).unwrap();
    std::fs::write(&observed, planted_bif(false)).unwrap();
    let full = sample(&dir, "full", &[p(&truth), "--cases", "4000", "--seed", "4"]);
    // H is never observed: its column goes.
    let table = rows(&full);
    let h = table[0].iter().position(|c| c == "H").unwrap();
    let csv: String = table
        .iter()
        .map(|r| {
            r.iter().enumerate().filter(|(k, _)| *k != h).map(|(_, c)| c.as_str()).collect::<Vec<_>>().join(",") + "\n"
        })
        .collect();
    let cases = dir.join("cases.csv");
    std::fs::write(&cases, csv).unwrap();
    let out = dir.join("learned");
    let said = ok(&bel(&["learn", p(&observed), p(&cases), "--structure", "--hidden", "--out", p(&out)]));
    assert!(said.contains("a hidden parent of"), "{said}");
    let m: Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let found = &m["hidden"];
    assert!(found["observed_bic_with"].as_f64().unwrap() > found["observed_bic_without"].as_f64().unwrap(), "{m}");
    let children: Vec<&str> = found["children"].as_array().unwrap().iter().map(|c| c.as_str().unwrap()).collect();
    assert!(children.len() >= 3 && children.iter().all(|c| ["A", "B", "C", "D"].contains(c)), "{children:?}");
    let learned = std::fs::read_to_string(out.join("learned.bif")).unwrap();
    assert!(learned.contains(found["name"].as_str().unwrap()), "the hidden variable is in learned.bif");
    // Without --hidden nothing is searched; --hidden needs --structure.
    let plain = dir.join("plain");
    ok(&bel(&["learn", p(&observed), p(&cases), "--structure", "--out", p(&plain)]));
    let m: Value = serde_json::from_str(&std::fs::read_to_string(plain.join("metrics.json")).unwrap()).unwrap();
    assert!(m["hidden"].is_null() && m["hidden_searched"] == false, "{m}");
    let bad = bel(&["learn", p(&observed), p(&cases), "--hidden", "--out", p(&dir.join("x"))]);
    assert_eq!(bad.status.code(), Some(2));
}

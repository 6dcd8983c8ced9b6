//! `bel infer` end to end: marginals against the reference file, a CLG network, a UAI problem
//! in the MAR format, a CSV batch with an impossible case, the MPE and errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn bel() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bel"))
}

fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data").join(rel)
}

fn infer(args: &[&str]) -> Output {
    bel().arg("infer").args(args).output().expect("run bel infer")
}

fn ok_stdout(out: &Output) -> String {
    assert!(out.status.success(), "bel infer failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout.clone()).unwrap()
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn reference_case(evidence: &[(&str, &str)]) -> Value {
    let text = std::fs::read_to_string(data("bayesian-networks/bif_reference_marginals.json")).unwrap();
    let doc: Value = serde_json::from_str(&text).unwrap();
    doc["networks"]["asia"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| {
            let e = c["evidence"].as_object().unwrap();
            e.len() == evidence.len() && evidence.iter().all(|(v, s)| e.get(*v).and_then(Value::as_str) == Some(*s))
        })
        .cloned()
        .unwrap_or(Value::Null)
}

fn assert_marginals_match(got: &Value, want: &Value, tol: f64) {
    let want = want.as_object().unwrap();
    let got = got.as_object().unwrap();
    assert_eq!(got.len(), want.len());
    for (var, states) in want {
        for (state, p) in states.as_object().unwrap() {
            let g = got[var][state].as_f64().unwrap_or_else(|| panic!("no marginal for {var}={state}"));
            assert!((g - p.as_f64().unwrap()).abs() < tol, "{var}={state}: {g} vs {p}");
        }
    }
}

#[test]
fn asia_marginals_match_the_reference() {
    let asia = data("bayesian-networks/asia.bif");
    // The case with evidence exactly dysp=yes if the reference has one, else the one without
    // evidence; then smoke=yes,dysp=yes (dysp by state index).
    let want = reference_case(&[("dysp", "yes")]);
    let (args, want) = if want.is_null() {
        (vec![path(&asia)], reference_case(&[]))
    } else {
        (vec![path(&asia), "--evidence", "dysp=yes"], want)
    };
    let doc: Value = serde_json::from_str(&ok_stdout(&infer(&args))).unwrap();
    assert_marginals_match(&doc["marginals"], &want["marginals"], 1e-9);
    let p = doc["log_prob_evidence"].as_f64().unwrap().exp();
    assert!((p - want["prob_evidence"].as_f64().unwrap()).abs() < 1e-9);
    // Variables in the network's order.
    let names: Vec<&String> = doc["marginals"].as_object().unwrap().keys().collect();
    assert_eq!(names, ["asia", "tub", "smoke", "lung", "bronc", "either", "xray", "dysp"]);

    let want = reference_case(&[("smoke", "yes"), ("dysp", "yes")]);
    let doc: Value =
        serde_json::from_str(&ok_stdout(&infer(&[path(&asia), "--evidence", "smoke=yes,dysp=0"]))).unwrap();
    assert_marginals_match(&doc["marginals"], &want["marginals"], 1e-9);
    let p = doc["log_prob_evidence"].as_f64().unwrap().exp();
    assert!((p - want["prob_evidence"].as_f64().unwrap()).abs() < 1e-9);
}

#[test]
fn asia_with_dysp_yes_agrees_with_the_library() {
    let asia = data("bayesian-networks/asia.bif");
    let doc: Value = serde_json::from_str(&ok_stdout(&infer(&[path(&asia), "--evidence", "dysp=yes"]))).unwrap();
    let net = bel::pgm::io::bif::read(&asia).unwrap();
    let cal = bel::pgm::JunctionTree::build(&net).unwrap().calibrate(&[("dysp", "yes")]).unwrap();
    assert!((doc["log_prob_evidence"].as_f64().unwrap() - cal.log_prob_evidence).abs() < 1e-12);
    for (var, p) in net.variables.iter().zip(&cal.marginals) {
        for (s, p) in var.states.iter().zip(p) {
            assert!((doc["marginals"][&var.name][s].as_f64().unwrap() - p).abs() < 1e-12);
        }
    }
}

#[test]
fn incinerator_clg_evidence_and_posterior() {
    let net = data("bayesian-networks/clg/incinerator.json");
    let out = infer(&[path(&net), "--evidence", "W=industrial,C=-0.9,L=1.1"]);
    let doc: Value = serde_json::from_str(&ok_stdout(&out)).unwrap();
    let p = doc["log_prob_evidence"].as_f64().unwrap().exp();
    assert!((p / 0.0220659 - 1.0).abs() < 1e-4, "P(evidence) = {p}");
    let stable = doc["marginals"]["B"]["stable"].as_f64().unwrap();
    assert!((stable - 0.012253).abs() < 1e-6, "P(B=stable | e) = {stable}");
    assert_eq!(doc["continuous"]["C"]["mean"].as_f64(), Some(-0.9));
    assert_eq!(doc["continuous"]["C"]["variance"].as_f64(), Some(0.0));
    assert!(doc["continuous"]["Mout"]["variance"].as_f64().unwrap() > 0.0);

    let csv = ok_stdout(&infer(&[path(&net), "--evidence", "W=industrial,C=-0.9,L=1.1", "--format", "csv"]));
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("variable,state,probability"));
    assert!(csv.lines().any(|l| l.starts_with("B,stable,0.01225")));
    assert!(csv.lines().any(|l| l == "C,mean,-0.9"));
    assert!(csv.lines().any(|l| l == "C,variance,0"));

    let out = infer(&[path(&net), "--mpe"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--mpe"));
}

#[test]
fn uai_mar_round_trips_and_matches_the_reference() {
    let model = data("uai2014/Grids_12.uai");
    let evid = data("uai2014/Grids_12.uai.evid");
    let text = ok_stdout(&infer(&[path(&model), "--evidence-file", path(&evid), "--format", "uai-mar"]));
    assert!(text.starts_with("MAR\n"));
    assert_eq!(text.lines().count(), 2);
    let got = bel::pgm::io::uai::parse_marginals(&text, "stdout").unwrap();
    let want = bel::pgm::io::uai::read_marginals(&data("uai2014/Grids_12.uai.MAR")).unwrap();
    assert_eq!(got.len(), want.len());
    for (v, (g, w)) in got.iter().zip(&want).enumerate() {
        assert_eq!(g.len(), w.len());
        for (a, b) in g.iter().zip(w) {
            assert!((a - b).abs() < 1e-6, "variable {v}: {a} vs {b}");
        }
    }
}

#[test]
fn csv_batch_prints_one_line_per_case() {
    let asia = data("bayesian-networks/asia.bif");
    let cases = std::env::temp_dir().join(format!("bel-cli-infer-{}.csv", std::process::id()));
    std::fs::write(&cases, "tub,either,dysp\nyes,no,\n,,yes\nno,yes,no\n").unwrap();
    let text = ok_stdout(&infer(&[path(&asia), "--evidence-file", path(&cases), "--backend", "cpu"]));
    let lines: Vec<Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 3);
    assert!(lines[0]["error"].as_str().unwrap().contains("impossible"));
    assert_eq!(lines[0]["case"], 0);
    assert!(lines[1]["error"].is_null() && lines[2]["error"].is_null());
    let one: Value = serde_json::from_str(&ok_stdout(&infer(&[path(&asia), "--evidence", "dysp=yes"]))).unwrap();
    assert!(
        (lines[1]["log_prob_evidence"].as_f64().unwrap() - one["log_prob_evidence"].as_f64().unwrap()).abs() < 1e-9
    );
    assert_eq!(lines[2]["marginals"]["tub"]["no"].as_f64(), Some(1.0));

    std::fs::write(&cases, "tub,nosuch\nyes,no\n").unwrap();
    let out = infer(&[path(&asia), "--evidence-file", path(&cases)]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("nosuch") && err.contains(&format!("{}:1", cases.display())), "{err}");

    std::fs::write(&cases, "tub,dysp\nyes,no\nyes\n").unwrap();
    let out = infer(&[path(&asia), "--evidence-file", path(&cases)]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("{}:3", cases.display())), "{err}");
    std::fs::remove_file(&cases).ok();
}

#[test]
fn mpe_matches_the_library() {
    let asia = data("bayesian-networks/asia.bif");
    let doc: Value =
        serde_json::from_str(&ok_stdout(&infer(&[path(&asia), "--mpe", "--evidence", "dysp=yes"]))).unwrap();
    let net = bel::pgm::io::bif::read(&asia).unwrap();
    let e = bel::pgm::most_probable_explanation(&net, &[("dysp", "yes")]).unwrap();
    assert!((doc["mpe"]["log_prob"].as_f64().unwrap() - e.log_prob).abs() < 1e-12);
    for (var, &s) in net.variables.iter().zip(&e.states) {
        assert_eq!(doc["mpe"]["states"][&var.name].as_str(), Some(var.states[s].as_str()));
    }
    assert!(doc["marginals"].is_object());
}

#[test]
fn bad_input_fails_with_a_message() {
    let out = infer(&["model.foo"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(".foo") && err.contains(".bif") && err.contains(".uai"), "{err}");

    let asia = data("bayesian-networks/asia.bif");
    let out = infer(&[path(&asia), "--evidence", "nosuchvar=yes"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nosuchvar"));

    let out = infer(&[path(&asia), "--evidence", "dysp=maybe"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("dysp") && err.contains("maybe"), "{err}");

    let out = infer(&[path(&asia), "--format", "xml"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--format"));
}

#[test]
fn methods_enumerate_and_lw_approach_exact() {
    let net = data("bayesian-networks/clg/incinerator.json");
    let evidence = "E=-3.9,C=2.5";
    let run = |method: &str| -> Value {
        let out = infer(&[path(&net), "--evidence", evidence, "--method", method, "--backend", "cpu"]);
        serde_json::from_str(&ok_stdout(&out)).unwrap()
    };
    let exact = run("exact");
    // The incinerator has 8 discrete hypotheses: enumerating all of them is exact.
    let all = run("enumerate:100");
    assert_eq!(all["exhausted"], Value::Bool(true));
    assert_eq!(all["hypotheses"].as_u64(), Some(8));
    assert_marginals_match(&all["marginals"], &exact["marginals"], 1e-9);
    let lp = |v: &Value| v["log_prob_evidence"].as_f64().unwrap();
    assert!((lp(&all) - lp(&exact)).abs() < 1e-9);
    // Two hypotheses: a lower bound on P(e) and a bound on the mass left out.
    let two = run("enumerate:2");
    assert_eq!(two["hypotheses"].as_u64(), Some(2));
    assert!(lp(&two) <= lp(&exact) + 1e-12);
    let bound = two["posterior_bound"].as_f64().unwrap();
    assert!(bound > 0.0 && bound <= 1.0);
    let lw = run("lw:200000");
    assert_eq!(lw["samples"].as_u64(), Some(200_000));
    assert_marginals_match(&lw["marginals"], &exact["marginals"], 0.02);
    for bad in ["enumerate:0", "lw:", "gibbs:10"] {
        let out = infer(&[path(&net), "--method", bad]);
        assert!(!out.status.success(), "--method {bad} was accepted");
        assert!(String::from_utf8_lossy(&out.stderr).contains("--method"), "{bad}");
    }
    // A discrete network takes the approximations too.
    let asia = data("bayesian-networks/asia.bif");
    let run = |method: &str| -> Value {
        let out = infer(&[path(&asia), "--evidence", "dysp=yes", "--method", method]);
        serde_json::from_str(&ok_stdout(&out)).unwrap()
    };
    assert_marginals_match(&run("enumerate:1000")["marginals"], &run("exact")["marginals"], 1e-9);
}

#[test]
fn figure_enumeration_writes_the_figure_and_its_numbers() {
    let out_dir = std::env::temp_dir().join(format!("bel-figure2-{}", std::process::id()));
    let out = bel()
        .args(["figure", "enumeration", "--networks", "2", "--hypotheses", "1,10,100", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in ["figure2.svg", "figure2.png", "figure2.csv"] {
        assert!(std::fs::metadata(out_dir.join(f)).unwrap().len() > 100, "{f}");
    }
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(out_dir.join("figure2.json")).unwrap()).unwrap();
    let summary = doc["summary"].as_array().unwrap();
    assert_eq!(summary.len(), 3);
    // More hypotheses, closer to exact.
    let l1: Vec<f64> = summary.iter().map(|s| s["enumerate_l1"].as_f64().unwrap()).collect();
    assert!(l1[2] < l1[0], "{l1:?}");
    std::fs::remove_dir_all(&out_dir).ok();
}

#[test]
fn softmax_nodes_by_quadrature_and_by_sampling() {
    let net = data("bayesian-networks/clg/crop.json");
    let run = |extra: &[&str]| -> Value {
        let mut args = vec![path(&net), "--evidence", "Buy=yes", "--backend", "cpu"];
        args.extend_from_slice(extra);
        serde_json::from_str(&ok_stdout(&infer(&args))).unwrap()
    };
    let exact = run(&[]);
    assert_eq!(exact["softmax"]["Buy"]["yes"].as_f64(), Some(1.0));
    let fine = run(&["--rule", "gh:64"]);
    let price = |v: &Value| v["continuous"]["Price"]["mean"].as_f64().unwrap();
    assert!((price(&exact) - price(&fine)).abs() < 1e-3, "{} vs {}", price(&exact), price(&fine));
    // The junction tree (exact) and the enumeration of both hypotheses agree.
    let enumerated = run(&["--method", "enumerate:8"]);
    assert!((price(&exact) - price(&enumerated)).abs() < 1e-9, "{} vs {}", price(&exact), price(&enumerated));
    assert_marginals_match(&exact["marginals"], &enumerated["marginals"], 1e-9);
    let lw = run(&["--method", "lw:200000"]);
    assert!((price(&lw) - price(&fine)).abs() < 0.02);
    assert_marginals_match(&lw["marginals"], &fine["marginals"], 0.01);
    // Buy unobserved: its marginal is E[softmax] under the price's prior mixture.
    let out = infer(&[path(&net), "--backend", "cpu"]);
    let free: Value = serde_json::from_str(&ok_stdout(&out)).unwrap();
    let p_yes = free["softmax"]["Buy"]["yes"].as_f64().unwrap();
    assert!(p_yes > 0.0 && p_yes < 1.0);
    // In one dimension the level-K sparse grid is the (K + 1)-point Gauss-Hermite rule.
    let sparse = run(&["--rule", "smolyak:15"]);
    let gh16 = run(&["--rule", "gh:16"]);
    assert!((price(&sparse) - price(&gh16)).abs() < 1e-12, "{} vs {}", price(&sparse), price(&gh16));
    for bad in ["gh:0", "smolyak:99", "smolyak:x"] {
        let out = infer(&[path(&net), "--rule", bad]);
        assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("rule"), "{bad}");
    }
}

#[test]
fn figure_softmax_writes_the_figure_and_quadrature_converges() {
    let out_dir = std::env::temp_dir().join(format!("bel-figure3-{}", std::process::id()));
    let out = bel()
        .args(["figure", "softmax", "--points", "1,4,16", "--samples", "100,1000", "--runs", "2", "--reps", "2"])
        .args(["--backend", "cpu", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(out_dir.join("figure3.json")).unwrap()).unwrap();
    let rows = doc["results"].as_array().unwrap();
    assert_eq!(rows.len(), 5);
    let err: Vec<f64> = rows.iter().map(|r| r["price_error"].as_f64().unwrap()).collect();
    assert!(err[2] < err[1] && err[1] < err[0], "quadrature errors {err:?}");
    assert!(std::fs::metadata(out_dir.join("figure3.png")).unwrap().len() > 100);
    std::fs::remove_dir_all(&out_dir).ok();
}

#[test]
fn nonlinear_nodes_from_the_json_format() {
    let net = data("bayesian-networks/clg/range_bearing.json");
    let run = |method: &str| -> Value {
        let out = infer(&[path(&net), "--evidence", "Range=3.2,Bearing=0.45", "--method", method, "--backend", "cpu"]);
        serde_json::from_str(&ok_stdout(&out)).unwrap()
    };
    let quad = run("exact");
    let lw = run("lw:200000");
    let range = quad["continuous"]["Range"]["mean"].as_f64().unwrap();
    assert!((range - 3.2).abs() < 1e-12, "an observed node's mean is its value: {range}");
    let x = |v: &Value| v["continuous"]["X"]["mean"].as_f64().unwrap();
    // The Gaussian approximation of a nonlinear sensor is close to sampling, not equal.
    assert!((x(&quad) - x(&lw)).abs() < 0.15, "{} vs {}", x(&quad), x(&lw));
    assert!(quad["marginals"]["Door"]["east"].as_f64().unwrap() > 0.9);
    // Range unobserved, seen through its linear child Logged and its softmax child Near: the
    // tree and the exhaustive enumeration agree, and sampling is close on Range; on Door (0.78
    // against sampling's 0.70) the prior linearisation of two nonlinear sensors shows.
    let run = |method: &str| -> Value {
        let evidence = "Logged=2.4,Bearing=0.6,Near=yes";
        let out = infer(&[path(&net), "--evidence", evidence, "--method", method, "--backend", "cpu"]);
        serde_json::from_str(&ok_stdout(&out)).unwrap()
    };
    let (tree, enumerated, lw) = (run("exact"), run("enumerate:2"), run("lw:400000"));
    let range = |v: &Value| v["continuous"]["Range"]["mean"].as_f64().unwrap();
    assert!((range(&tree) - range(&enumerated)).abs() < 1e-9, "{} vs {}", range(&tree), range(&enumerated));
    assert_marginals_match(&tree["marginals"], &enumerated["marginals"], 1e-9);
    assert!((range(&tree) - range(&lw)).abs() < 0.1, "{} vs {}", range(&tree), range(&lw));
    assert!(range(&tree) < 2.4, "the light pulls the range below the logged value: {}", range(&tree));
    assert_marginals_match(&tree["marginals"], &lw["marginals"], 0.12);
    // Re-linearised under the parents' posterior, the approximation meets sampling.
    let out = infer(&[path(&net), "--evidence", "Logged=2.4,Bearing=0.6,Near=yes", "--relinearize", "3"]);
    let iterated: Value = serde_json::from_str(&ok_stdout(&out)).unwrap();
    assert_marginals_match(&iterated["marginals"], &lw["marginals"], 0.01);
    let x = |v: &Value| v["continuous"]["X"]["mean"].as_f64().unwrap();
    assert!((x(&iterated) - x(&lw)).abs() < 0.03, "X: {} vs {}", x(&iterated), x(&lw));
    assert!((x(&tree) - x(&lw)).abs() > 0.1, "the prior linearisation is this far off: {}", x(&tree));
    let out = infer(&[path(&net), "--relinearize", "2", "--method", "lw:100"]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("--relinearize"));
}

#[test]
fn figure_registration_scores_both_methods() {
    let out_dir = std::env::temp_dir().join(format!("bel-registration-{}", std::process::id()));
    let out = bel()
        .args(["figure", "registration", "--seeds", "12", "--cpd-points", "300", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("registration.json")).unwrap()).unwrap();
    let rows = doc["results"].as_array().unwrap();
    assert_eq!(rows.len(), 8, "two pairs x whole and partial x two methods");
    let cc = |scan: &str| {
        rows.iter()
            .find(|r| r["pair"] == "finger" && r["scan"] == scan && r["method"] == "correlated correspondence")
            .unwrap()
    };
    assert!(cc("whole")["within_010"].as_f64().unwrap() > 0.9, "{}", cc("whole"));
    // The partial finger: most kept vertices matched, the cut tip filled in near the truth.
    assert!(cc("partial")["within_010"].as_f64().unwrap() > 0.8, "{}", cc("partial"));
    assert!(cc("partial")["fill_error"].as_f64().unwrap() < 0.3, "{}", cc("partial"));
    assert!(std::fs::metadata(out_dir.join("registration.png")).unwrap().len() > 100);
    std::fs::remove_dir_all(&out_dir).ok();
}

/// `--format uai-pr` and `uai-map` answer UAI 2014 problems as the reference files do: log10
/// Z(e) within the printed rounding, and an assignment that scores as the reference MAP.
#[test]
fn uai_pr_and_map_answers_match_the_reference_files() {
    use bel::pgm::io::uai;
    for name in ["Grids_12", "DBN_11", "CSP_11"] {
        let model = data(&format!("uai2014/{name}.uai"));
        let evid = data(&format!("uai2014/{name}.uai.evid"));
        let run = |format: &str| ok_stdout(&infer(&[path(&model), "--evidence-file", path(&evid), "--format", format]));
        let pr = uai::parse_pr(&run("uai-pr"), name).unwrap();
        let want = uai::read_pr(&data(&format!("uai2014/{name}.uai.PR"))).unwrap();
        assert!(
            (pr.log10_z - want.log10_z).abs() <= want.rounding + 1e-9,
            "{name}: {} vs {}",
            pr.log10_z,
            want.log10_z
        );
        let states = uai::parse_map(&run("uai-map"), name).unwrap();
        let reference = uai::read_map(&data(&format!("uai2014/{name}.uai.MAP"))).unwrap();
        let net = uai::read_model(&model).unwrap();
        let (got, best) = (net.log_score(&states).unwrap(), net.log_score(&reference).unwrap());
        assert!((got - best).abs() <= 1e-9 * best.abs().max(1.0), "{name}: MAP scores {got} vs {best}");
    }
    // A Bayesian network answers PR too: log10 P(evidence).
    let out =
        ok_stdout(&infer(&[path(&data("bayesian-networks/asia.bif")), "--evidence", "dysp=yes", "--format", "uai-pr"]));
    let pr = uai::parse_pr(&out, "asia").unwrap();
    assert!((pr.log10_z - (-0.8301804690993484f64 / std::f64::consts::LN_10)).abs() < 1e-12, "{}", pr.log10_z);
}

//! The hostile inputs of the hardening issue, one test per kind: each got a panic, an abort, a
//! runaway allocation or a silent wrong answer before its fix, and must now get a typed error
//! (exit 1, a message naming the problem and, for a limit, the variable that raises it) or the
//! right answer.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bel() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bel"))
}

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A fresh scratch directory for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bel-hardening-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts a clean refusal: exit 1 (not a panic's 101 or a signal) with `says` on stderr.
fn refused(o: &Output, says: &str) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(1), "expected exit 1, got {:?}; stderr: {err}", o.status);
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains(says), "stderr lacks {says:?}: {err}");
}

fn json_out(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "{}", stderr(o));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn empty_models_are_refused_in_every_format_and_a_purely_continuous_clg_enumerates() {
    let dir = scratch("empty");
    let files = [
        ("e.bif", "network x {\n}\n"),
        ("e.xml", "<?xml version=\"1.0\"?>\n<BIF VERSION=\"0.3\"><NETWORK><NAME>x</NAME></NETWORK></BIF>\n"),
        ("e.net", "net {}\n"),
        ("e.uai", "BAYES\n0\n\n0\n"),
        ("e.json", "{}"),
    ];
    for (name, text) in files {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        refused(&bel().arg("infer").arg(&path).output().unwrap(), "no variables");
    }
    // No discrete variables: one hypothesis, the empty assignment.
    let clg = dir.join("c.json");
    std::fs::write(
        &clg,
        r#"{"name": "c", "discrete": {}, "continuous": {
             "X": {"discrete_parents": [], "continuous_parents": [],
                   "table": [{"given": {}, "intercept": 1.0, "coefficients": {}, "variance": 2.0}]},
             "Y": {"discrete_parents": [], "continuous_parents": ["X"],
                   "table": [{"given": {}, "intercept": 0.0, "coefficients": {"X": 1.0}, "variance": 2.0}]}}}"#,
    )
    .unwrap();
    for method in ["enumerate:1", "exact"] {
        let o = bel().arg("infer").arg(&clg).args(["--method", method, "--evidence", "Y=3"]).output().unwrap();
        let v = json_out(&o);
        // X | Y = 3: prior N(1, 2), Y = X + N(0, 2): mean 1 + (3 - 1) / 2 = 2, variance 1.
        let x = &v["continuous"]["X"];
        assert!((x["mean"].as_f64().unwrap() - 2.0).abs() < 1e-12, "{method}: {v}");
        assert!((x["variance"].as_f64().unwrap() - 1.0).abs() < 1e-12, "{method}: {v}");
    }
}

/// A BIF variable with `parents` parents of `states` states and a ten-number table.
fn wide_bif(parents: usize, states: usize) -> String {
    let names: Vec<String> = (0..states).map(|s| format!("s{s}")).collect();
    let mut text = String::from("network wide {\n}\n");
    for p in 0..=parents {
        text += &format!("variable v{p} {{\n  type discrete [ {states} ] {{ {} }};\n}}\n", names.join(", "));
    }
    let uniform = vec![format!("{}", 1.0 / states as f64); states].join(", ");
    for p in 1..=parents {
        text += &format!("probability ( v{p} ) {{\n  table {uniform};\n}}\n");
    }
    let given: Vec<String> = (1..=parents).map(|p| format!("v{p}")).collect();
    let first = vec!["s0"; parents].join(", ");
    text += &format!("probability ( v0 | {} ) {{\n  ({first}) {uniform};\n}}\n", given.join(", "));
    text
}

#[test]
fn huge_tables_are_refused_before_they_are_allocated() {
    let dir = scratch("tables");
    // 40 parents of 10 states: a count past 64 bits (a capacity-overflow panic before);
    // 12 parents: 10^13 entries (an abort asking for 80 TB before); 7 parents: 10^8 entries,
    // under the limit but given one row of 10^7 (787 MB allocated before the error).
    for (parents, says) in [
        (40, "more entries in one table than a 64-bit count holds"),
        (12, "BEL_MAX_TABLE_ENTRIES"),
        (7, "v0 has no row for parent states (s0, s0, s0, s0, s0, s0, s1)"),
    ] {
        let path = dir.join(format!("wide{parents}.bif"));
        std::fs::write(&path, wide_bif(parents, 10)).unwrap();
        refused(&bel().arg("infer").arg(&path).output().unwrap(), says);
    }
}

#[test]
fn deeply_nested_and_very_long_expressions_are_an_error_or_an_answer_not_an_abort() {
    let dir = scratch("expressions");
    let network = |f: &str| {
        format!(
            r#"{{"name": "n", "discrete": {{}}, "continuous": {{
                 "X": {{"discrete_parents": [], "continuous_parents": [],
                        "table": [{{"given": {{}}, "intercept": 1.0, "coefficients": {{}}, "variance": 1.0}}]}}}},
               "nonlinear": {{"R": {{"discrete_parents": [], "continuous_parents": ["X"],
                        "table": [{{"given": {{}}, "f": "{f}", "variance": 0.5}}]}}}}}}"#
        )
    };
    let nested = dir.join("nested.json");
    std::fs::write(&nested, network(&format!("{}X{}", "(".repeat(20_000), ")".repeat(20_000)))).unwrap();
    refused(&bel().arg("infer").arg(&nested).output().unwrap(), "BEL_MAX_EXPRESSION_DEPTH");
    // A flat sum of 60,000 terms of X / 60000: R = X + noise, so E[R] = E[X] = 1.
    let long = dir.join("long.json");
    std::fs::write(&long, network(&vec!["X / 60000"; 60_000].join(" + "))).unwrap();
    let v = json_out(&bel().arg("infer").arg(&long).output().unwrap());
    let r = v["continuous"]["R"]["mean"].as_f64().unwrap();
    assert!((r - 1.0).abs() < 1e-9, "{v}");
}

#[test]
fn clg_posteriors_stay_right_under_evidence_a_million_standard_deviations_out() {
    let net = root().join("data/bayesian-networks/clg/incinerator.json");
    let run = |method: &str| {
        json_out(&bel().arg("infer").arg(&net).args(["--evidence", "E=1e6", "--method", method]).output().unwrap())
    };
    let (exact, enumerated) = (run("exact"), run("enumerate:100"));
    for v in [&exact, &enumerated] {
        // B is independent of E (D, their common child, is unobserved): its prior 0.85/0.15.
        let b = &v["marginals"]["B"];
        assert!((b["stable"].as_f64().unwrap() - 0.85).abs() < 1e-9, "{v}");
        assert!((b["unstable"].as_f64().unwrap() - 0.15).abs() < 1e-9, "{v}");
        assert!(v["log_prob_evidence"].as_f64().unwrap() < -1e15);
    }
    // D's mean against likelihood weighting (1,000,006.644 with 200,000 samples; before the
    // fix the tree said 1,135,343).
    let lw = run("lw:200000");
    let d = |v: &serde_json::Value| v["continuous"]["D"]["mean"].as_f64().unwrap();
    assert!((d(&exact) - d(&lw)).abs() < 0.05, "exact {} vs lw {}", d(&exact), d(&lw));
    assert!((d(&exact) - d(&enumerated)).abs() < 1e-6);
}

#[test]
fn slam_refuses_non_finite_parameters_and_readings_instead_of_answering_nan() {
    let dir = scratch("slam");
    let o =
        bel().args(["slam", "--laser-a=nan", "--scans", "20", "--backend", "cpu", "--out"]).arg(&dir).output().unwrap();
    refused(&o, "the laser offset a is NaN");
    // A copy of Victoria Park with one odometry row at 1e300 m/s.
    let park = dir.join("park");
    std::fs::create_dir_all(&park).unwrap();
    for entry in std::fs::read_dir(root().join("data/victoria-park")).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), park.join(entry.file_name())).unwrap();
    }
    let odometry = std::fs::read_to_string(park.join("odometry.csv")).unwrap();
    let mut lines: Vec<String> = odometry.lines().map(str::to_string).collect();
    let cells: Vec<&str> = lines[50].split(',').collect();
    lines[50] = format!("{},1e300,{}", cells[0], cells[2]);
    std::fs::write(park.join("odometry.csv"), lines.join("\n") + "\n").unwrap();
    let o = bel()
        .args(["slam", "--scans", "20", "--backend", "cpu", "--dataset"])
        .arg(&park)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    refused(&o, "is not a reading");
}

#[test]
fn counts_beyond_the_limits_are_refused_at_once() {
    let dir = scratch("counts");
    let o = bel().args(["sample", "bat", "--steps", "50", "--out"]).arg(&dir).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let obs = dir.join("samples.csv");
    let cases: [(Vec<&str>, &str); 3] = [
        (vec!["slam", "--particles", "100000000", "--backend", "cpu"], "BEL_MAX_PARTICLES"),
        (
            vec!["track", "bat", obs.to_str().unwrap(), "--method", "pf:100000000", "--backend", "cpu"],
            "BEL_MAX_PARTICLES",
        ),
        (vec!["sample", "bat", "--steps", "100000000000"], "BEL_MAX_STEPS"),
    ];
    for (i, (args, says)) in cases.into_iter().enumerate() {
        let o = bel().args(&args).arg("--out").arg(dir.join(format!("out{i}"))).output().unwrap();
        refused(&o, says);
    }
    let net = root().join("data/bayesian-networks/clg/incinerator.json");
    refused(&bel().arg("infer").arg(&net).args(["--method", "lw:1000000000000"]).output().unwrap(), "BEL_MAX_SAMPLES");
}

#[test]
fn inputs_are_read_with_a_cap_on_their_decompressed_size() {
    let dir = scratch("input");
    // A gzip of 4 MiB of blanks inflates past a 1 MiB limit: stopped while it inflates.
    let bomb = dir.join("bomb.bif.gz");
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    std::io::Write::write_all(&mut enc, &vec![b' '; 4 << 20]).unwrap();
    std::fs::write(&bomb, enc.finish().unwrap()).unwrap();
    let o = bel().arg("infer").arg(&bomb).env("BEL_MAX_INPUT_BYTES", "1048576").output().unwrap();
    refused(&o, "larger than the limit of 1048576 bytes");
    // An endless device behind a network's name was read until the memory ran out.
    let zero = dir.join("zero.bif");
    std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
    let o = bel().arg("infer").arg(&zero).env("BEL_MAX_INPUT_BYTES", "1048576").output().unwrap();
    refused(&o, "BEL_MAX_INPUT_BYTES");
}

#[test]
fn a_streamed_track_equals_the_library_track_across_chunks_and_checks_out_first() {
    let dir = scratch("track");
    // More slices than one chunk, so the stream crosses chunk boundaries.
    let steps = bel::dbn::run::CHUNK + 700;
    let o = bel()
        .args(["sample", "bat", "--seed", "3", "--steps", &steps.to_string(), "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let obs = dir.join("samples.csv");
    let out = dir.join("out");
    let o = bel().args(["track", "bat"]).arg(&obs).args(["--method", "bk", "--out"]).arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();

    let dbn = bel::dbn::builders::bat(2024).unwrap();
    let seqs = bel::dbn::sequences::read_sequences(&dbn, &obs).unwrap();
    let method = bel::dbn::Method::Bk(bel::dbn::Clusters::Auto { max_entries: 16 });
    let t = bel::dbn::track(&dbn, &seqs[0], &method).unwrap();
    let kl = t.kl.as_ref().unwrap();
    let mean = kl.iter().sum::<f64>() / kl.len() as f64;
    assert_eq!(metrics["steps"].as_u64(), Some(steps as u64));
    assert!((metrics["mean_kl"].as_f64().unwrap() - mean).abs() < 1e-12, "{metrics} vs {mean}");
    assert!((metrics["log_likelihood"].as_f64().unwrap() - t.log_likelihood).abs() < 1e-9);
    let text = std::fs::read_to_string(out.join("posteriors.csv")).unwrap();
    let rows: Vec<&str> = text.lines().skip(1).collect();
    let per_step: usize = t.marginals[0].iter().map(Vec::len).sum();
    assert_eq!(rows.len(), steps * per_step);
    // The last slice's first entries, as written, against the library's.
    let last = &rows[(steps - 1) * per_step..];
    for (row, want) in last.iter().zip(t.marginals[steps - 1].iter().flatten()) {
        let p: f64 = row.rsplit(',').next().unwrap().parse().unwrap();
        assert!((p - want).abs() < 1e-15, "{row} vs {want}");
    }

    // An --out that cannot be written fails before any work.
    let blocked = dir.join("file");
    std::fs::write(&blocked, "").unwrap();
    let o = bel().args(["track", "bat"]).arg(&obs).arg("--out").arg(blocked.join("sub")).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(!dir.join("file/sub/metrics.json").exists());
}

#[test]
fn csv_output_and_evidence_files_cover_softmax_and_nonlinear_nodes() {
    let clg = root().join("data/bayesian-networks/clg");
    let o = bel()
        .arg("infer")
        .arg(clg.join("range_bearing.json"))
        .args(["--evidence", "Logged=2.4", "--format", "csv"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = String::from_utf8(o.stdout).unwrap();
    for row in ["Near,yes,", "Range,mean,", "Bearing,variance,", "Door,west,"] {
        assert!(csv.contains(row), "the CSV lacks {row:?}:\n{csv}");
    }
    // A softmax node named in an evidence file (quoted cells, RFC 4180) answers as on the
    // command line.
    let dir = scratch("evidence");
    let cases = dir.join("buy.csv");
    std::fs::write(&cases, "\"Buy\"\n\"yes\"\n").unwrap();
    let o = bel().arg("infer").arg(clg.join("crop.json")).arg("--evidence-file").arg(&cases).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let line: serde_json::Value = serde_json::from_slice(o.stdout.split(|&b| b == b'\n').next().unwrap()).unwrap();
    let single =
        json_out(&bel().arg("infer").arg(clg.join("crop.json")).args(["--evidence", "Buy=yes"]).output().unwrap());
    assert_eq!(line["marginals"], single["marginals"], "{line} vs {single}");
    assert_eq!(line["continuous"], single["continuous"]);
}

#[test]
fn a_run_that_probes_the_gpu_prints_nothing_but_its_answer_on_stderr() {
    // Mesa's device-select layer made libwayland print "XDG_RUNTIME_DIR is invalid" twice.
    let net = root().join("data/bayesian-networks/clg/crop.json");
    let o = bel()
        .arg("infer")
        .arg(net)
        .args(["--method", "lw:1000", "--backend", "auto"])
        .env_remove("XDG_RUNTIME_DIR")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("XDG_RUNTIME_DIR"), "{}", stderr(&o));
}

#[test]
fn every_limit_is_documented_in_the_readme_with_its_variable() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    for limit in bel::runtime::limits::ALL {
        assert!(readme.contains(&format!("`{}`", limit.var)), "README lacks the limit {}", limit.var);
    }
}

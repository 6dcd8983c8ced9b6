//! `bel sample`, `bel track` and `bel learn` end to end: a sampled BAT sequence filtered
//! exactly and by Boyen-Koller, the files and their headers, KL 0 for one whole cluster, a
//! particle filter, EM writing a model that reads back, and bad input.

use std::path::{Path, PathBuf};

use serde_json::Value;

mod common;
use common::cli::{bel, ok, p};

fn scratch(name: &str) -> PathBuf {
    common::cli::scratch("cli-track", name)
}

fn metrics(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap()
}

/// `bel sample ARGS --out dir/name`: the samples.csv it wrote there.
fn sample_into(dir: &Path, name: &str, args: &[&str]) -> PathBuf {
    let out = dir.join(name);
    ok(&bel(&[&["sample"], args, &["--out", p(&out)]].concat()));
    out.join("samples.csv")
}

/// A 60-slice BAT sequence of the sensors.
fn sampled(dir: &Path) -> PathBuf {
    sample_into(dir, "obs", &["bat", "--steps", "60", "--seed", "3"])
}

#[test]
fn sample_then_track_exact_and_factored() {
    let dir = scratch("track");
    let obs = sampled(&dir);
    let text = std::fs::read_to_string(&obs).unwrap();
    let header = text.lines().next().unwrap();
    assert_eq!(header.split(',').count(), 10, "the 10 sensors only: {header}");
    assert!(header.starts_with("LeftClrSens,"), "{header}");
    assert_eq!(text.lines().count(), 61);
    let all = ok(&bel(&["sample", "bat", "--steps", "5", "--all"]));
    assert_eq!(all.lines().next().unwrap().split(',').count(), 28);

    for method in ["exact", "bk:ff"] {
        let out = dir.join(method.replace(':', "_"));
        ok(&bel(&["track", "bat", p(&obs), "--method", method, "--out", p(&out)]));
        let posteriors = std::fs::read_to_string(out.join("posteriors.csv")).unwrap();
        let mut lines = posteriors.lines();
        assert_eq!(lines.next(), Some("step,variable,state,probability"));
        // 60 slices x 28 binary variables.
        assert_eq!(lines.clone().count(), 60 * 28 * 2);
        let first: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(&first[..3], ["0", "LeftClr", "s0"]);
        let m = metrics(&out);
        for key in ["seconds", "steps", "mean_kl", "max_kl", "seconds_exact"] {
            assert!(m.get(key).is_some(), "{method}: metrics.json lacks {key}: {m}");
        }
        assert_eq!(m["steps"], 60);
        for f in ["kl.svg", "kl.png"] {
            assert!(std::fs::metadata(out.join(f)).unwrap().len() > 100, "{method}: {f}");
        }
        let (mean, max) = (m["mean_kl"].as_f64().unwrap(), m["max_kl"].as_f64().unwrap());
        if method == "exact" {
            assert_eq!((mean, max), (0.0, 0.0));
        } else {
            assert!(mean > 0.0 && max < 0.5, "{mean} {max}");
        }
    }
    // One cluster holding the whole interface is exact filtering.
    let whole = "LeftClr+RightClr+LatAct+Xdot+InLane+FwdAct+Ydot+Stopped+EngStatus+FBStatus";
    for method in ["bk:whole".to_string(), format!("bk:{whole}")] {
        let out = dir.join("whole");
        ok(&bel(&["track", "bat", p(&obs), "--method", &method, "--out", p(&out)]));
        let m = metrics(&out);
        assert!(m["max_kl"].as_f64().unwrap().abs() < 1e-9, "{method}: {m}");
    }
    // A particle filter's marginals approach the exact ones as the particles grow.
    let pf = |n: &str| {
        let out = dir.join(format!("pf{n}"));
        let method = format!("pf:{n}");
        ok(&bel(&["track", "bat", p(&obs), "--method", &method, "--backend", "cpu", "--seed", "2", "--out", p(&out)]));
        metrics(&out)["mean_kl"].as_f64().unwrap()
    };
    let (few, many) = (pf("200"), pf("5000"));
    assert!(many < few / 2.0, "{few} -> {many}");
}

#[test]
fn figure_one_writes_the_three_curves() {
    let dir = scratch("figure");
    let stdout = ok(&bel(&["track", "bat", "--figure", "--steps", "80", "--out", p(&dir)]));
    assert!(stdout.contains("fully factored"), "{stdout}");
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("figure1.json")).unwrap()).unwrap();
    let reps = doc["representations"].as_array().unwrap();
    assert_eq!(reps.len(), 3);
    // Larger clusters approximate better.
    let means: Vec<f64> = reps.iter().map(|r| r["mean_kl"].as_f64().unwrap()).collect();
    assert!(means[0] > means[1] && means[1] > means[2], "{means:?}");
    assert!(reps.iter().all(|r| r["speedup"].as_f64().unwrap() > 1.0), "{reps:?}");
    for f in ["figure1.svg", "figure1.png"] {
        assert!(std::fs::metadata(dir.join(f)).unwrap().len() > 1000, "{f}");
    }
}

#[test]
fn learn_writes_a_model_that_tracks() {
    let dir = scratch("learn");
    let data = sample_into(&dir, "water", &["water", "--steps", "300", "--seed", "5", "--all"]);
    let learned = dir.join("learned");
    let stdout = ok(&bel(&["learn", "water", p(&data), "--out", p(&learned), "--iterations", "5"]));
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    let model = learned.join("learned.json");
    let report: Value = serde_json::from_str(&std::fs::read_to_string(learned.join("metrics.json")).unwrap()).unwrap();
    let ll: Vec<f64> = report["log_likelihood"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert!(ll.windows(2).all(|w| w[1] >= w[0] - 1e-9), "{ll:?}");
    let obs = sample_into(&dir, "obs", &["water", "--steps", "20"]);
    ok(&bel(&["track", p(&model), p(&obs), "--method", "exact", "--out", p(&dir.join("t"))]));
    let online = dir.join("online");
    ok(&bel(&["learn", "water", p(&data), "--out", p(&online), "--iterations", "2", "--online"]));
    assert!(online.join("learned.json").exists());
    // A DBN is written as JSON: --format json is its own format, bif a usage error.
    ok(&bel(&["learn", "water", p(&data), "--out", p(&dir.join("j")), "--iterations", "1", "--format", "json"]));
    assert!(dir.join("j/learned.json").exists());
    // Boyen-Koller E-steps: the same climb; a particle filter is no E-step.
    let bk = dir.join("bk");
    ok(&bel(&["learn", "water", p(&data), "--out", p(&bk), "--iterations", "5", "--e-step", "bk:ff"]));
    let ll: Vec<f64> = metrics(&bk)["log_likelihood"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert!(ll.last().unwrap() > &(ll[0] + 100.0), "{ll:?}");
    let o = bel(&["learn", "water", p(&data), "--out", p(&dir.join("pf")), "--e-step", "pf:10"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--e-step pf:10"), "{o:?}");
}

#[test]
fn dbn_structure_learning_writes_a_model_that_tracks_and_its_distance_to_the_truth() {
    let dir = scratch("structure");
    let data = sample_into(
        &dir,
        "water",
        &["water", "--steps", "100", "--sequences", "40", "--seed", "5", "--all", "--missing", "0.2"],
    );
    let out = dir.join("learned");
    let said = ok(&bel(&["learn", "water", p(&data), "--structure", "--max-parents", "5", "--out", p(&out)]));
    assert!(said.contains("transition arcs") && said.contains("SHD"), "{said}");
    let m = metrics(&out);
    assert_eq!((m["sequences"].as_u64(), m["slices"].as_u64()), (Some(40), Some(4000)), "{m}");
    assert!((m["missing_share"].as_f64().unwrap() - 0.2).abs() < 0.01, "{m}");
    assert_eq!((m["true_transition_arcs"].as_u64(), m["true_prior_arcs"].as_u64()), (Some(26), Some(4)), "{m}");
    // Holed data: no true score (it would need the E-step's completions), and the learned
    // 2TBN fits the data about as well as the one that made it.
    assert!(m["true_score_value"].is_null(), "{m}");
    let (ll, true_ll) = (m["log_likelihood"].as_f64().unwrap(), m["true_log_likelihood"].as_f64().unwrap());
    assert!(ll > true_ll - 0.01 * true_ll.abs(), "{m}");
    // The two-slice graph against WATER's: a line per arc, the SHD's arcs marked.
    let dot = std::fs::read_to_string(out.join("learned.dot")).unwrap();
    let marked = dot.lines().filter(|l| l.contains("color=")).count() as u64;
    let shd = m["prior_structural_hamming_distance"].as_u64().unwrap()
        + m["transition_structural_hamming_distance"].as_u64().unwrap();
    assert_eq!(marked, shd, "{dot}");
    // The learned model is a DBN bel tracks with.
    let obs = sample_into(&dir, "obs", &["water", "--steps", "20"]);
    ok(&bel(&["track", p(&out.join("learned.json")), p(&obs), "--method", "exact", "--out", p(&dir.join("t"))]));
}

/// `data/dbn/planted_hidden.json`'s H is never written by `bel sample`: learned over A-E, the
/// 2TBN gains a persistent hidden parent of A-D, which fits held-out sequences almost as well
/// as the true model and better than the 2TBN without it.
#[test]
fn dbn_structure_learning_finds_a_planted_hidden_process() {
    let dir = scratch("hidden");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/dbn/planted_hidden.json");
    let sample = |name: &str, count: &str, seed: &str| {
        sample_into(&dir, name, &[p(&model), "--steps", "60", "--sequences", count, "--seed", seed])
    };
    let (data, test) = (sample("train", "60", "100"), sample("test", "30", "500"));
    let learn = |name: &str, hidden: &[&str]| {
        let out = dir.join(name);
        let args =
            [&["learn", p(&model), p(&data), "--structure", "--test", p(&test), "--out", p(&out)], hidden].concat();
        (ok(&bel(&args)), metrics(&out), out)
    };
    let (said, m, out) = learn("with", &["--hidden"]);
    assert!(said.contains("a hidden variable over A, B, C, D"), "{said}");
    assert_eq!(m["left_out"], serde_json::json!(["H"]), "{m}");
    assert_eq!(m["hidden"]["children"], serde_json::json!(["A", "B", "C", "D"]), "{m}");
    assert!(m["hidden"]["observed_bic_with"].as_f64() > m["hidden"]["observed_bic_without"].as_f64(), "{m}");
    // The graphs' distances need the same variables on both sides.
    assert!(m["transition_structural_hamming_distance"].is_null(), "{m}");
    let (with, truth) =
        (m["held_out_log_likelihood"].as_f64().unwrap(), m["true_held_out_log_likelihood"].as_f64().unwrap());
    assert!(with > truth - 0.01 * truth.abs(), "held out: {with} with the hidden variable, {truth} under the truth");
    let (_, m0, _) = learn("without", &[]);
    let without = m0["held_out_log_likelihood"].as_f64().unwrap();
    assert!(with > without + 50.0, "held out: {with} with the hidden variable, {without} without");
    // The learned model reads back and tracks a sensors' sequence, its hidden variable too.
    let obs = sample_into(&dir, "obs", &[p(&model), "--steps", "30"]);
    let t = dir.join("t");
    ok(&bel(&["track", p(&out.join("learned.json")), p(&obs), "--method", "exact", "--out", p(&t)]));
    let posteriors = std::fs::read_to_string(t.join("posteriors.csv")).unwrap();
    assert!(posteriors.contains("Hidden0"), "{}", &posteriors[..200.min(posteriors.len())]);
}

#[test]
fn bad_input_is_an_error() {
    let dir = scratch("bad");
    let obs = sampled(&dir);
    let fails = |args: &[&str], want: &str| {
        let out = bel(args);
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(err.contains(want), "{args:?}: expected {want:?} in {err:?}");
    };
    let out = p(&dir);
    fails(&["track", "nope", p(&obs), "--out", out], "unknown model");
    fails(&["sample", "missing.json"], "missing.json");
    fails(&["track", "bat", p(&obs), "--method", "magic", "--out", out], "unknown method");
    fails(&["track", "bat", p(&obs), "--method", "bk:LeftClr+Nope", "--out", out], "Nope is not a variable");
    let bad = |name: &str, text: &str| {
        let f = dir.join(name);
        std::fs::write(&f, text).unwrap();
        f
    };
    let short = bad("short.csv", "LeftClrSens,RightClrSens\ns0\n");
    fails(&["track", "bat", p(&short), "--out", out], "short.csv:2: 1 fields, the header has 2");
    let state = bad("state.csv", "LeftClrSens\nmaybe\n");
    fails(&["track", "bat", p(&state), "--out", out], "\"maybe\" is not a state of LeftClrSens");
    let var = bad("var.csv", "Wheels\ns0\n");
    fails(&["track", "bat", p(&var), "--out", out], "\"Wheels\" is not a variable");
    fails(&["track", "bat", p(&bad("empty.csv", "")), "--out", out], "empty file");
}

#[test]
fn a_file_of_sequences_is_tracked_as_one_batch() {
    let dir = scratch("batch");
    let many = sample_into(&dir, "many", &["bat", "--steps", "15", "--seed", "7", "--sequences", "4"]);
    let out = dir.join("batch");
    ok(&bel(&["track", "bat", p(&many), "--method", "bk:ff", "--backend", "cpu", "--out", p(&out)]));
    let m = metrics(&out);
    assert_eq!(m["sequences"].as_u64(), Some(4));
    assert_eq!(m["steps"].as_u64(), Some(15));
    assert_eq!(m["log_likelihood"].as_array().map(Vec::len), Some(4));
    // Sequence 2 of the batch is the sequence of seed 9 tracked alone.
    let one = sample_into(&dir, "one", &["bat", "--steps", "15", "--seed", "9"]);
    let single = dir.join("single");
    ok(&bel(&["track", "bat", p(&one), "--method", "bk:ff", "--out", p(&single)]));
    let batch_rows: Vec<String> = std::fs::read_to_string(out.join("posteriors.csv"))
        .unwrap()
        .lines()
        .filter_map(|l| l.strip_prefix("2,").map(str::to_string))
        .collect();
    let single_rows: Vec<String> =
        std::fs::read_to_string(single.join("posteriors.csv")).unwrap().lines().skip(1).map(str::to_string).collect();
    assert_eq!(batch_rows.len(), single_rows.len());
    for (b, s) in batch_rows.iter().zip(&single_rows) {
        let (b, s): (Vec<&str>, Vec<&str>) = (b.split(',').collect(), s.split(',').collect());
        assert_eq!(b[..3], s[..3]);
        let (x, y): (f64, f64) = (b[3].parse().unwrap(), s[3].parse().unwrap());
        assert!((x - y).abs() < 1e-9, "{b:?} vs {s:?}");
    }
    let err = bel(&["track", "bat", p(&many), "--method", "exact", "--out", p(&dir.join("x"))]);
    assert!(!err.status.success());
    assert!(String::from_utf8_lossy(&err.stderr).contains("Boyen-Koller only"));
}

#[test]
fn sample_writes_a_hybrid_dbn_s_sensors_or_with_all_its_truth() {
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/data/bayesian-networks/dbn/manoeuvring_target.json");
    let sampled = ok(&bel(&["sample", model, "--steps", "5", "--seed", "2"]));
    let lines: Vec<&str> = sampled.lines().collect();
    assert_eq!(lines[0], "Measured,true:Mode,true:Velocity,true:Position");
    assert_eq!(lines.len(), 6);
    let sensors: Vec<&str> = lines.iter().map(|l| l.split(',').next().unwrap()).collect();
    assert!(sensors[1..].iter().all(|l| l.parse::<f64>().is_ok_and(f64::is_finite)), "{sampled}");
    let all = ok(&bel(&["sample", model, "--steps", "5", "--seed", "2", "--all", "--sequences", "2"]));
    let lines: Vec<&str> = all.lines().collect();
    assert_eq!(lines[0], "sequence,Mode,Velocity,Position,Measured");
    assert_eq!(lines.len(), 11);
    // The same seed draws the same run: the sensor column of sequence 0 is the first run's.
    let measured: Vec<&str> = lines[1..6].iter().map(|l| l.rsplit(',').next().unwrap()).collect();
    assert_eq!(measured, sensors[1..]);
    assert!(lines[1..].iter().all(|l| ["cruise", "accelerate", "brake"].contains(&l.split(',').nth(1).unwrap())));
}

#[test]
fn track_runs_the_hybrid_filters_on_a_sampled_sequence() {
    let dir = scratch("hybrid");
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/data/bayesian-networks/dbn/manoeuvring_target.json");
    let obs = sample_into(&dir, "obs", &[model, "--steps", "6", "--seed", "4"]);
    for (method, most) in
        [("exact", 729), ("collapse:3", 3), ("prune:2", 2), ("hybrid:3:lag=2", 3), ("imm", 3), ("rbpf:50", 50)]
    {
        let out = dir.join(method.replace(':', "_"));
        ok(&bel(&["track", model, p(&obs), "--method", method, "--out", p(&out)]));
        let m = metrics(&out);
        assert_eq!(m["max_hypotheses"], most, "{method}: {m}");
        assert_eq!(m["steps"], 6);
        // Held to the exact filter and to the sampled truth: exact agrees with itself.
        let l1 = m["exact"]["mean_l1"].as_f64().unwrap();
        // (pruning to 2 of 3 modes loses much; the others keep a hypothesis per mode.)
        let bound = if method == "prune:2" { 2.0 } else { 0.3 };
        assert!(if method == "exact" { l1 == 0.0 } else { l1 > 0.0 && l1 < bound }, "{method}: {m}");
        assert!(m["truth"]["p_true"].as_f64().is_some_and(|p| p > 0.0 && p <= 1.0), "{m}");
        assert!(out.join("tracking.png").exists());
        let text = std::fs::read_to_string(out.join("posteriors.csv")).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "step,variable,state,probability,mean,variance");
        assert_eq!(lines.len(), 1 + 6 * (3 + 3), "{method}");
        for t in 0..6 {
            let p: f64 =
                lines[1 + 6 * t..4 + 6 * t].iter().map(|l| l.split(',').nth(3).unwrap().parse::<f64>().unwrap()).sum();
            assert!((p - 1.0).abs() < 1e-9, "{method} step {t}: {p}");
        }
    }
    // Fixed-lag smoothing: a row per mode of each step with 2 steps after it, summing to 1.
    let out = dir.join("smoothed");
    ok(&bel(&["track", model, p(&obs), "--method", "hybrid:3", "--smooth-lag", "2", "--out", p(&out)]));
    let text = std::fs::read_to_string(out.join("smoothed.csv")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "step,variable,state,probability");
    assert_eq!(lines.len(), 1 + 4 * 3);
    for t in 0..4 {
        let p: f64 =
            lines[1 + 3 * t..4 + 3 * t].iter().map(|l| l.rsplit(',').next().unwrap().parse::<f64>().unwrap()).sum();
        assert!((p - 1.0).abs() < 1e-9, "step {t}: {p}");
    }
    let out = bel(&["track", model, p(&obs), "--method", "bk:ff", "--out", p(&dir)]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("unknown hybrid method \"bk:ff\""));
}

/// A softmax sensor is a column of `bel sample` like any sensor, read back by `bel track`,
/// whose exact filter then tells the sampled leak.
#[test]
fn a_softmax_sensor_is_sampled_and_tracked() {
    let dir = scratch("float_switch");
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/data/bayesian-networks/dbn/float_switch.json");
    let obs = sample_into(&dir, "obs", &[model, "--steps", "40", "--seed", "5"]);
    let text = std::fs::read_to_string(&obs).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "HighSwitch,Outflow,true:Leak,true:Level");
    assert!(lines[1..].iter().all(|l| ["off", "on"].contains(&l.split(',').next().unwrap())), "{text}");
    for method in ["exact", "hybrid:5:lag=2", "rbpf:200"] {
        let out = dir.join(method.replace(':', "_"));
        ok(&bel(&["track", model, p(&obs), "--method", method, "--out", p(&out)]));
        let m = metrics(&out);
        assert!(m["truth"]["p_true"].as_f64().is_some_and(|p| p > 0.8), "{method}: {m}");
    }
    // With every third reading blank, posteriors.csv predicts the switch there and repeats
    // the reading elsewhere.
    let blanked: Vec<String> = lines
        .iter()
        .enumerate()
        .map(|(i, l)| if i > 0 && i % 3 == 0 { l.replacen(l.split(',').next().unwrap(), "", 1) } else { l.to_string() })
        .collect();
    let gaps = dir.join("gaps.csv");
    std::fs::write(&gaps, blanked.join("\n") + "\n").unwrap();
    let out = dir.join("gaps");
    ok(&bel(&["track", model, p(&gaps), "--method", "exact", "--out", p(&out)]));
    let posteriors = std::fs::read_to_string(out.join("posteriors.csv")).unwrap();
    let on: Vec<(usize, f64)> = posteriors
        .lines()
        .filter(|l| l.contains(",HighSwitch,on,"))
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].parse().unwrap(), f[3].parse().unwrap())
        })
        .collect();
    assert_eq!(on.len(), 40, "one HighSwitch=on row per step: {posteriors}");
    for (t, p) in on {
        let read = lines[t + 1].split(',').next().unwrap();
        if (t + 1) % 3 == 0 {
            assert!((0.0..=1.0).contains(&p), "step {t}: {p}");
        } else {
            assert_eq!(p, if read == "on" { 1.0 } else { 0.0 }, "step {t} read {read}");
        }
    }
}

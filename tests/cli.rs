//! The `bel` binary end to end: `bel slam` writes its files, `bel info` lists lavapipe, bad
//! arguments fail with a message.

use std::path::Path;
use std::process::Command;

fn bel() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bel"))
}

#[test]
fn slam_writes_trajectory_landmarks_metrics_and_pictures() {
    let out = std::env::temp_dir().join(format!("bel-cli-slam-{}", std::process::id()));
    let status =
        bel().args(["slam", "--backend", "cpu", "--scans", "400", "--out"]).arg(&out).status().expect("run bel");
    assert!(status.success());
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert!(traj.starts_with("time,x,y,heading\n"));
    assert_eq!(traj.lines().count(), 401, "one row per scan");
    let lms = std::fs::read_to_string(out.join("landmarks.csv")).unwrap();
    assert!(lms.starts_with("x,y,cov_xx,cov_xy,cov_yy\n") && lms.lines().count() > 10);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    for key in ["rms_gps_m", "landmarks", "seconds", "steps_per_second", "algo", "particles", "backend"] {
        assert!(!m[key].is_null(), "metrics.json lacks {key}");
    }
    assert_eq!(m["algo"], "fastslam2");
    assert!(m["rms_gps_m"].as_f64().unwrap() < 5.0, "{m}");
    let svg = std::fs::read_to_string(out.join("map.svg")).unwrap();
    assert!(svg.contains("<svg"));
    let png = std::fs::read(out.join("map.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn the_thin_junction_tree_filter_runs_on_victoria_park() {
    let out = std::env::temp_dir().join(format!("bel-cli-tjtf-{}", std::process::id()));
    let args = ["slam", "--algo", "tjtf:width=6", "--scans", "400", "--out"];
    assert!(bel().args(args).arg(&out).status().unwrap().success());
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["algo"], "tjtf");
    assert_eq!(m["tjtf_width"], 6.0);
    let largest = m["tjtf_largest_cluster"].as_f64().unwrap();
    assert!((1.0..=6.0).contains(&largest) && m["tjtf_clusters"].as_f64().unwrap() >= 1.0, "{m}");
    assert!(m["tjtf_thinning_kl"].as_f64().unwrap() > 0.0, "400 scans thin a width-6 tree: {m}");
    assert!(m["rms_gps_m"].as_f64().unwrap() < 5.0, "{m}");
    assert_eq!(std::fs::read_to_string(out.join("trajectory.csv")).unwrap().lines().count(), 401);
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn measurements_are_written_for_peers_with_the_simulators_sources() {
    let out = std::env::temp_dir().join(format!("bel-cli-measurements-{}", std::process::id()));
    // --method is --algo's other name, as --algo is --method's in `bel infer` and `bel track`.
    let args = ["slam", "--dataset", "sim:1", "--method", "ekf", "--scans", "50", "--measurements", "--out"];
    assert!(bel().args(args).arg(&out).status().unwrap().success());
    let read = |f: &str| std::fs::read_to_string(out.join(f)).unwrap();
    let truth = read("truth.csv");
    assert!(truth.starts_with("scan,t,x,y,theta,robot\n"));
    assert_eq!(truth.lines().count(), 51, "one true pose per scan");
    let det = read("detections.csv");
    assert!(det.starts_with("scan,t,range,bearing,source,robot\n"));
    let sources: Vec<&str> = det.lines().skip(1).map(|l| l.split(',').nth(4).unwrap()).collect();
    assert!(sources.iter().filter(|s| !s.is_empty()).count() > 100, "detections of true landmarks");
    assert!(sources.iter().all(|s| s.is_empty() || s.parse::<u32>().is_ok()));
    let odometry = read("odometry.csv");
    assert!(odometry.starts_with("t,u1,u2,dt,robot\n") && odometry.lines().count() > 50 * 8);
    let setup: serde_json::Value = serde_json::from_str(&read("setup.json")).unwrap();
    assert_eq!(setup["motion"], "velocity");
    assert_eq!(setup["robot_starts"].as_array().unwrap().len(), 1);
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn measurements_of_several_robots_name_each_rows_robot() {
    let out = std::env::temp_dir().join(format!("bel-cli-measurements-robots-{}", std::process::id()));
    let args = ["slam", "--dataset", "robots:3:1", "--algo", "ekf", "--scans", "60", "--measurements", "--out"];
    assert!(bel().args(args).arg(&out).status().unwrap().success());
    let read = |f: &str| std::fs::read_to_string(out.join(f)).unwrap();
    let robots = |f: &str| -> Vec<usize> {
        read(f).lines().skip(1).map(|l| l.rsplit(',').next().unwrap().parse().unwrap()).collect()
    };
    let setup: serde_json::Value = serde_json::from_str(&read("setup.json")).unwrap();
    let starts = setup["robot_starts"].as_array().unwrap();
    assert_eq!(starts.len(), 3);
    assert_eq!(starts[0], setup["start_pose"]);
    // Every robot drives, scans and has its truth; the scans alternate between them.
    for f in ["odometry.csv", "detections.csv", "truth.csv"] {
        let r = robots(f);
        assert!((0..3).all(|k| r.contains(&k)) && r.iter().all(|&k| k < 3), "{f}");
    }
    assert_eq!(read("truth.csv").lines().count(), 61, "one true pose per scan of any robot");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn info_lists_the_lavapipe_adapter() {
    let out = bel().args(["info", "--json"]).output().expect("run bel info");
    assert!(out.status.success());
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let names: Vec<String> =
        doc["adapters"].as_array().unwrap().iter().map(|a| a["name"].as_str().unwrap().to_lowercase()).collect();
    assert!(
        names.iter().any(|n| n.contains("llvmpipe")),
        "bel info found {names:?}; is mesa-vulkan-drivers installed?"
    );
}

#[test]
fn bad_arguments_fail_with_a_message() {
    let out = bel().args(["slam", "--algo", "particle-magic", "--scans", "1"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown SLAM algorithm"));
    let out = bel().args(["slam", "--dataset", "/no/such/dir", "--scans", "1"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("odometry.csv"));
    // BEL_BACKEND is --backend's default, checked as strictly as the flag.
    let out = bel().env("BEL_BACKEND", "quantum").args(["slam", "--scans", "1"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("quantum"), "{}", String::from_utf8_lossy(&out.stderr));
    for bad in ["tjtf:width=2", "tjtf:width=eight"] {
        let out = bel().args(["slam", "--algo", bad, "--scans", "1"]).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{bad}: a usage error");
        assert!(String::from_utf8_lossy(&out.stderr).contains("width"), "{bad}");
    }
    for bad in ["world:1.5:1", "world:0.5", "world:x:1", "world:0.5:-1"] {
        let out = bel().args(["slam", "--dataset", bad, "--scans", "1"]).output().unwrap();
        assert!(!out.status.success(), "{bad}");
        assert!(String::from_utf8_lossy(&out.stderr).contains("world:<difficulty"), "{bad}");
    }
}

#[test]
fn a_graded_world_of_the_slam_bench_runs_by_name() {
    let out = std::env::temp_dir().join(format!("bel-cli-world-{}", std::process::id()));
    // The backend from BEL_BACKEND, set but empty: auto, as the library reads it.
    let args = ["slam", "--dataset", "world:0.5:3", "--algo", "ekf", "--scans", "200", "--out"];
    assert!(bel().env("BEL_BACKEND", "").args(args).arg(&out).status().unwrap().success());
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["dataset"], "world:0.5:3");
    // The world's truth is carried, so the error against it is reported.
    assert!(m["rms_truth_m"].as_f64().unwrap() < 2.0, "{m}");
    std::fs::remove_dir_all(&out).ok();
}

/// Usage errors exit 2 (clap's convention), whether clap or a subcommand finds them; a failure
/// of the work itself (here an unreadable file) exits 1.
#[test]
fn usage_errors_exit_2_and_failures_exit_1() {
    let net = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/bayesian-networks/asia.bif");
    let net = net.to_str().unwrap();
    for args in [
        vec!["infer", net, "--format", "xml"],
        vec!["infer", net, "--evidence", "smoke"],
        vec!["slam", "--algo", "bogus"],
        vec!["slam", "--particles", "0"],
        vec!["track", "bat", net, "--method", "pf:0"],
        vec!["sample", net, "--missing", "2"],
        vec!["bench", "--no-such-flag"],
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_bel")).args(&args).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
    }
    let o = Command::new(env!("CARGO_BIN_EXE_bel")).args(["infer", "no-such-file.bif"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn completions_are_printed_for_each_shell() {
    for (shell, marker) in [("bash", "_bel()"), ("zsh", "#compdef bel"), ("fish", "complete -c bel")] {
        let o = Command::new(env!("CARGO_BIN_EXE_bel")).args(["completions", shell]).output().unwrap();
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success() && text.contains(marker) && text.contains("learn"), "{shell}: {text:.200}");
    }
}

/// Bundled data is found from any working folder (the checkout above the executable), and
/// `--data` / `BEL_DATA` override where it is looked for.
#[test]
fn bundled_data_is_found_from_any_folder_and_bel_data_overrides_it() {
    let dir = std::env::temp_dir().join(format!("bel-cli-paths-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = |env: Option<&Path>| {
        let mut c = bel();
        c.current_dir(&dir).args(["slam", "--backend", "cpu", "--scans", "30", "--out", "out"]);
        if let Some(d) = env {
            c.env("BEL_DATA", d);
        }
        c.output().unwrap()
    };
    let o = run(None);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(Some(&dir.join("nowhere")));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("nowhere"), "{err}");
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("data");
    assert!(run(Some(&data)).status.success());
}

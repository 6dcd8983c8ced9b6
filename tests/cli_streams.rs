//! Standard input and `--quiet` from the command line: `-` reads a network, a sequence file
//! or a case file from standard input with the answer a file gives, and `--quiet` leaves
//! stdout empty where the plain run prints its summary.

mod common;

use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

use common::cli::{bel, ok, p, scratch};

fn data(rel: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data").join(rel).display().to_string()
}

/// `bel args..` with `input` on its standard input.
fn bel_with_stdin(args: &[&str], input: &[u8]) -> std::process::Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_bel"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run bel");
    child.stdin.take().unwrap().write_all(input).unwrap();
    child.wait_with_output().unwrap()
}

/// A network piped in, in each format bel reads, gives the answer its file gives; text that
/// is no known format is refused with a message that says so.
#[test]
fn a_network_is_read_from_standard_input_in_any_format() {
    let dir = scratch("streams", "formats");
    let asia = data("bayesian-networks/asia.bif");
    let want = ok(&bel(&["infer", &asia, "--evidence", "xray=yes"]));
    for ext in ["bif", "xml", "net", "uai", "json"] {
        let file = dir.join(format!("asia.{ext}"));
        ok(&bel(&["convert", &asia, p(&file)]));
        let text = std::fs::read(&file).unwrap();
        if ext == "uai" {
            // UAI names no variables: its evidence is by index, so compare with its own file.
            let got = ok(&bel_with_stdin(&["infer", "-", "--evidence", "5=0"], &text));
            assert_eq!(got, ok(&bel(&["infer", p(&file), "--evidence", "5=0"])), "{ext}");
        } else {
            let got = ok(&bel_with_stdin(&["infer", "-", "--evidence", "xray=yes"], &text));
            assert_eq!(got, want, "{ext}");
        }
    }
    let out = bel_with_stdin(&["infer", "-"], b"hello world\n");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("standard input: cannot tell the network format"));
}

/// `bel sample | bel learn NET -` learns what the sampled file teaches, and `bel track` reads
/// its observations from standard input.
#[test]
fn cases_and_sequences_are_read_from_standard_input() {
    let dir = scratch("streams", "data");
    let asia = data("bayesian-networks/asia.bif");
    let cases = ok(&bel(&["sample", &asia, "--cases", "500", "--seed", "3"]));
    let from_file = dir.join("cases.csv");
    std::fs::write(&from_file, &cases).unwrap();
    let (a, b) = (dir.join("a"), dir.join("b"));
    ok(&bel(&["learn", &asia, p(&from_file), "--out", p(&a)]));
    ok(&bel_with_stdin(&["learn", &asia, "-", "--out", p(&b)], cases.as_bytes()));
    let learned = |d: &Path| std::fs::read_to_string(d.join("learned.bif")).unwrap();
    assert_eq!(learned(&a), learned(&b));

    let tanks = data("bayesian-networks/dbn/two_tanks.json");
    let obs = ok(&bel(&["sample", &tanks, "--steps", "6", "--seed", "2"]));
    let (t1, t2) = (dir.join("t1"), dir.join("t2"));
    let obs_file = dir.join("obs.csv");
    std::fs::write(&obs_file, &obs).unwrap();
    ok(&bel(&["track", &tanks, p(&obs_file), "--method", "hybrid:5", "--out", p(&t1)]));
    ok(&bel_with_stdin(&["track", &tanks, "-", "--method", "hybrid:5", "--out", p(&t2)], obs.as_bytes()));
    let posteriors = |d: &Path| std::fs::read_to_string(d.join("posteriors.csv")).unwrap();
    assert_eq!(posteriors(&t1), posteriors(&t2));
}

/// `--quiet` (or `-q`, before or after the subcommand) prints nothing where the plain run
/// prints its summary, and still writes the files.
#[test]
fn quiet_runs_print_nothing_but_write_their_files() {
    let dir = scratch("streams", "quiet");
    let asia = data("bayesian-networks/asia.bif");
    let out = dir.join("asia.xml");
    assert!(ok(&bel(&["convert", &asia, p(&out)])).contains("wrote"));
    std::fs::remove_file(&out).unwrap();
    assert_eq!(ok(&bel(&["--quiet", "convert", &asia, p(&out)])), "");
    assert!(out.exists());
    let learned = dir.join("learned");
    let cases = dir.join("cases.csv");
    std::fs::write(&cases, ok(&bel(&["sample", &asia, "--cases", "200"]))).unwrap();
    assert!(!ok(&bel(&["learn", &asia, p(&cases), "--out", p(&learned)])).is_empty());
    std::fs::remove_dir_all(&learned).unwrap();
    assert_eq!(ok(&bel(&["learn", &asia, p(&cases), "--out", p(&learned), "-q"])), "");
    assert!(learned.join("learned.bif").exists() && learned.join("metrics.json").exists());
    // A sample written to --out says where; with -q it does not.
    let samples = dir.join("samples");
    assert!(ok(&bel(&["sample", &asia, "--cases", "5", "--out", p(&samples)])).contains("samples.csv"));
    assert_eq!(ok(&bel(&["sample", &asia, "--cases", "5", "--out", p(&samples), "-q"])), "");
    // The answer of `bel infer` is its output, not a summary: --quiet keeps it.
    assert!(ok(&bel(&["-q", "infer", &asia])).contains("marginals"));
}

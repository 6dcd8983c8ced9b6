//! Every concrete command in the README's code blocks runs, in the README's order, from a
//! temporary folder outside the checkout (with `data` linked to the checkout's, so the
//! README's relative paths resolve): a flag renamed or a file moved breaks this test rather
//! than a reader's first try.
//!
//! Synopses run without their `[optional]` parts; lines that still hold `a|b` alternatives,
//! `...` or `<placeholders>` are skipped. Long jobs are shrunk, never skipped: SLAM runs stop after 50
//! scans, maps of logs after 100 scans, EM after 2 iterations, sampled data sets are smaller, and benchmarks and figures are
//! only parsed (`--help` after their arguments, which still rejects an unknown flag or a bad
//! value): they take minutes each and have tests of their own.

use std::path::Path;
use std::process::Command;

/// The README's commands: code lines starting with `bel ` or `cargo run --release -- `, joined
/// across `\` continuations, comments cut, as argument lists for `bel`.
fn readme_commands() -> Vec<(usize, Vec<String>)> {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    let mut out = Vec::new();
    let mut in_code = false;
    let mut lines = text.lines().enumerate();
    while let Some((i, line)) = lines.next() {
        if line.trim_start().starts_with("```") {
            in_code = !in_code;
            continue;
        }
        if !in_code {
            continue;
        }
        let mut cmd = line.trim().to_string();
        while cmd.ends_with('\\') {
            cmd.pop();
            cmd.push_str(lines.next().map_or("", |(_, l)| l.trim()));
        }
        let cmd = cmd.split(" # ").next().unwrap_or("").trim();
        let Some(args) = cmd.strip_prefix("cargo run --release -- ").or_else(|| cmd.strip_prefix("bel ")) else {
            continue;
        };
        let args = without_optional(args);
        if ["|", "...", "<"].iter().any(|s| args.contains(s)) {
            continue;
        }
        out.push((i + 1, split(&args)));
    }
    out
}

/// A synopsis with its `[optional]` parts left out.
fn without_optional(s: &str) -> String {
    let mut depth = 0usize;
    let mut out = String::new();
    for c in s.chars() {
        match c {
            '[' => depth += 1,
            ']' => depth = depth.saturating_sub(1),
            c if depth == 0 => out.push(c),
            _ => {}
        }
    }
    out
}

/// Shell-like splitting: whitespace separates, single quotes group.
fn split(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    for c in s.chars() {
        match c {
            '\'' => quoted = !quoted,
            c if c.is_whitespace() && !quoted => {
                if !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
            }
            c => cur.push(c),
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// The value of `flag` replaced by `value`, or both appended.
fn set(args: &mut Vec<String>, flag: &str, value: &str) {
    match args.iter().position(|a| a == flag) {
        Some(k) if k + 1 < args.len() => args[k + 1] = value.into(),
        _ => args.extend([flag.to_string(), value.to_string()]),
    }
}

/// The shrink rules (see the module doc).
fn shrink(mut args: Vec<String>) -> Vec<String> {
    match args[0].as_str() {
        "bench" | "figure" | "register" => args.push("--help".into()),
        "slam" => set(&mut args, "--scans", "50"),
        "learn" => set(&mut args, "--iterations", "2"),
        "map" if !args.iter().any(|a| a.starts_with("sim:")) => set(&mut args, "--scans", "100"),
        "sample" if args.iter().any(|a| a == "--cases") => set(&mut args, "--cases", "200"),
        "sample" if args.iter().any(|a| a == "--sequences") => set(&mut args, "--sequences", "3"),
        "track" if args.iter().any(|a| a == "--figure") => set(&mut args, "--steps", "100"),
        _ => {}
    }
    args
}

#[test]
fn every_readme_command_runs_from_outside_the_checkout() {
    let commands = readme_commands();
    assert!(commands.len() >= 20, "found only {} README commands", commands.len());
    let dir = std::env::temp_dir().join(format!("bel-readme-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::os::unix::fs::symlink(Path::new(env!("CARGO_MANIFEST_DIR")).join("data"), dir.join("data")).unwrap();
    for (line, args) in commands {
        let args = shrink(args);
        let out = Command::new(env!("CARGO_BIN_EXE_bel"))
            .args(&args)
            .current_dir(&dir)
            .env("BEL_BACKEND", "cpu")
            // The README's `--backend gpu` commands run on lavapipe unless another adapter is named.
            .env("BEL_ADAPTER", std::env::var("BEL_ADAPTER").unwrap_or_else(|_| "llvmpipe".into()))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "README line {line}: bel {} failed:\n{}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

//! Running the `bel` binary from the end-to-end tests.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// `bel args..`, waited for.
pub fn bel(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bel")).args(args).output().expect("run bel")
}

/// Its standard output, after asserting it succeeded (its standard error in the failure).
pub fn ok(out: &Output) -> String {
    assert!(out.status.success(), "bel failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout.clone()).unwrap()
}

/// An empty scratch folder of this test process, `prefix` and `name` in its name.
pub fn scratch(prefix: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bel-{prefix}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

pub fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

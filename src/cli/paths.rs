//! Where the command line finds the files the repository bundles: `data/` (networks, meshes,
//! Victoria Park) and `benches/peers/` (the peer scripts). No path is compiled in, so an
//! installed or copied `bel` does not reach into the folder it was built in.
//!
//! Data: `--data DIR` or `BEL_DATA` when given (the `data` folder itself), else the first of
//! `./data`, the checkout above a `target/<profile>/bel` executable, `data/` beside the
//! executable and `../share/bel/data` from it (an installed layout) that holds the file.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

static DATA: OnceLock<Option<PathBuf>> = OnceLock::new();

/// Records `--data` / `BEL_DATA` (once, from `main`).
pub fn set_data_dir(dir: Option<PathBuf>) {
    let _ = DATA.set(dir);
}

/// Folders that may hold the repository's `rel` folder (`data` or `benches`), most specific
/// first.
fn roots(rel: &str) -> Vec<PathBuf> {
    let mut out = vec![PathBuf::from(rel)];
    if let Some(exe_dir) = std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf)) {
        // target/release/bel (or target/release/deps/<test>) -> the checkout.
        for up in [2, 3] {
            if let Some(root) = exe_dir.ancestors().nth(up) {
                out.push(root.join(rel));
            }
        }
        out.push(exe_dir.join(rel));
        out.push(exe_dir.join("../share/bel").join(rel));
    }
    out
}

/// The bundled file or folder `data/<rel>`. When none of the places holds it, the path under
/// the first of them, so that the error that follows names where it was looked for.
pub fn data(rel: impl AsRef<Path>) -> PathBuf {
    let rel = rel.as_ref();
    if let Some(Some(dir)) = DATA.get() {
        return dir.join(rel);
    }
    let candidates: Vec<PathBuf> = roots("data").into_iter().map(|r| r.join(rel)).collect();
    candidates.iter().find(|p| p.exists()).cloned().unwrap_or_else(|| candidates[0].clone())
}

/// A peer under `benches/peers/<rel>`, found as [`data`] finds data.
pub fn peer(rel: impl AsRef<Path>) -> PathBuf {
    let candidates: Vec<PathBuf> = roots("benches").into_iter().map(|r| r.join("peers").join(rel.as_ref())).collect();
    candidates.iter().find(|p| p.exists()).cloned().unwrap_or_else(|| candidates[0].clone())
}

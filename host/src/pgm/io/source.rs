//! Reading model and data files: the text of a file, gunzipped on the fly when its name ends in
//! `.gz` (so the large bnlearn networks can be kept compressed as the repository ships them),
//! `-` for standard input, every stream capped at [`limits::INPUT_BYTES`].

use std::io::Read;
use std::path::Path;

use crate::runtime::{Result, invalid, limits};

/// The name inputs give for standard input.
pub const STDIN: &str = "-";

/// Whether `path` names standard input (`-`).
pub fn is_stdin(path: &Path) -> bool {
    path.as_os_str() == STDIN
}

/// How errors name `path`: the file, or "standard input" for `-`.
pub fn display_name(path: &Path) -> String {
    if is_stdin(path) { "standard input".into() } else { path.display().to_string() }
}

/// The whole text of `path` (`-`: standard input); errors name the file and say whether it
/// was missing, not gzip, not UTF-8 or larger than [`limits::INPUT_BYTES`] (after
/// decompression: the cap is applied to the stream, so a gzip bomb or an endless device stops
/// at the limit instead of filling the memory). A leading byte-order mark is dropped.
pub fn read_text(path: &Path) -> Result<String> {
    read_text_within(path, limits::INPUT_BYTES.value()?)
}

/// A reader of `path` (`-`: standard input), gunzipped when the name ends in `.gz`, that
/// stops after [`limits::INPUT_BYTES`] bytes: what the CSV readers read cases and sequences
/// through.
pub fn open(path: &Path) -> Result<Box<dyn Read + Send>> {
    let limit = limits::INPUT_BYTES.value()?;
    Ok(Box::new(open_within(path, limit)?.take(limit)))
}

fn too_large(path: &Path, limit: u64) -> crate::runtime::BelError {
    invalid(format!(
        "{}: larger than the limit of {limit} bytes of input; set {} to raise it",
        display_name(path),
        limits::INPUT_BYTES.var
    ))
}

/// A reader of `path` (`-`: standard input) that yields at most `limit + 1` bytes, so that a
/// caller can tell a stream past the limit; errors name the file.
fn open_within(path: &Path, limit: u64) -> Result<Box<dyn Read + Send>> {
    if is_stdin(path) {
        return Ok(Box::new(std::io::stdin().take(limit + 1)));
    }
    let name = path.display();
    let file = std::fs::File::open(path).map_err(|e| invalid(format!("{name}: {e}")))?;
    if file.metadata().is_ok_and(|m| m.is_file() && m.len() > limit) && !is_gzip(path) {
        return Err(too_large(path, limit));
    }
    let buffered = std::io::BufReader::new(file);
    Ok(if is_gzip(path) {
        Box::new(flate2::read::GzDecoder::new(buffered).take(limit + 1))
    } else {
        Box::new(buffered.take(limit + 1))
    })
}

/// [`read_text`] with a cap of `limit` bytes.
fn read_text_within(path: &Path, limit: u64) -> Result<String> {
    let name = display_name(path);
    let mut bytes = Vec::new();
    open_within(path, limit)?.read_to_end(&mut bytes).map_err(|e| {
        if is_gzip(path) {
            invalid(format!("{name}: not a readable gzip file: {e}"))
        } else {
            invalid(format!("{name}: {e}"))
        }
    })?;
    if bytes.len() as u64 > limit {
        return Err(too_large(path, limit));
    }
    let text = String::from_utf8(bytes).map_err(|e| invalid(format!("{name}: not UTF-8 text: {e}")))?;
    Ok(match text.strip_prefix('\u{feff}') {
        Some(rest) => rest.to_string(),
        None => text,
    })
}

fn is_gzip(path: &Path) -> bool {
    path.extension().is_some_and(|e| e == "gz")
}

/// The path without a trailing `.gz`, whose extension then names the format.
pub fn format_extension(path: &Path) -> Option<String> {
    let name = path.file_name()?.to_str()?;
    let name = name.strip_suffix(".gz").unwrap_or(name);
    Path::new(name).extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gzip_and_plain_files_read_the_same() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bayesian-networks");
        let plain = read_text(&dir.join("asia.bif")).unwrap();
        let tmp = std::env::temp_dir().join(format!("bel-source-{}.bif.gz", std::process::id()));
        let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        std::io::Write::write_all(&mut enc, plain.as_bytes()).unwrap();
        std::fs::write(&tmp, enc.finish().unwrap()).unwrap();
        assert_eq!(read_text(&tmp).unwrap(), plain);
        assert_eq!(format_extension(&tmp).as_deref(), Some("bif"));
        std::fs::write(&tmp, b"not gzip").unwrap();
        let err = read_text(&tmp).unwrap_err().to_string();
        assert!(err.contains("gzip") && err.contains("bel-source"), "{err}");
        std::fs::remove_file(&tmp).unwrap();
        assert!(read_text(&dir.join("missing.bif")).unwrap_err().to_string().contains("missing.bif"));
    }

    #[test]
    fn a_byte_order_mark_is_dropped_and_endless_input_stops_at_the_limit() {
        let tmp = std::env::temp_dir().join(format!("bel-source-bom-{}.bif", std::process::id()));
        std::fs::write(&tmp, "\u{feff}network x {\n}\n").unwrap();
        assert_eq!(read_text(&tmp).unwrap(), "network x {\n}\n");
        std::fs::remove_file(&tmp).unwrap();
        // Before the cap, /dev/zero was read until the memory ran out.
        let err = read_text_within(Path::new("/dev/zero"), 1 << 16).unwrap_err().to_string();
        assert!(err.contains("BEL_MAX_INPUT_BYTES") && err.contains("65536"), "{err}");
        // A small gzip that inflates past the limit is stopped while it inflates.
        let bomb = std::env::temp_dir().join(format!("bel-source-bomb-{}.bif.gz", std::process::id()));
        let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
        std::io::Write::write_all(&mut enc, &vec![b' '; 1 << 20]).unwrap();
        std::fs::write(&bomb, enc.finish().unwrap()).unwrap();
        assert!(std::fs::metadata(&bomb).unwrap().len() < 1 << 16);
        assert!(read_text_within(&bomb, 1 << 16).unwrap_err().to_string().contains("larger than the limit"));
        std::fs::remove_file(&bomb).unwrap();
    }
}

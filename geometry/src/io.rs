//! Choosing a mesh format by file extension, and the helpers the readers share.

use std::path::Path;

use crate::error::{GeometryError, Result};
use crate::mesh::TriMesh;
use crate::{obj, off, ply, stl};

/// Reads `.ply`, `.obj`, `.off` or `.stl` (case-insensitive extension).
pub fn read_mesh(path: impl AsRef<Path>) -> Result<TriMesh> {
    let path = path.as_ref();
    match extension(path).as_str() {
        "ply" => ply::read(path),
        "obj" => obj::read(path),
        "off" => off::read(path),
        "stl" => stl::read(path),
        other => Err(unsupported(path, other)),
    }
}

/// Writes by extension; PLY is written as binary little-endian, the compact choice for caches.
pub fn write_mesh(path: impl AsRef<Path>, mesh: &TriMesh) -> Result<()> {
    let path = path.as_ref();
    let bytes = match extension(path).as_str() {
        "ply" => ply::to_bytes(mesh, ply::Encoding::BinaryLittleEndian),
        "obj" => obj::to_string(mesh).into_bytes(),
        "off" => off::to_string(mesh).into_bytes(),
        "stl" => stl::to_bytes(mesh),
        other => return Err(unsupported(path, other)),
    };
    std::fs::write(path, bytes).map_err(|e| GeometryError::io(path, e))
}

fn extension(path: &Path) -> String {
    path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase()
}

fn unsupported(path: &Path, ext: &str) -> GeometryError {
    GeometryError::Unsupported {
        file: path.display().to_string(),
        what: format!("mesh extension {ext:?} (expected ply, obj, off or stl)"),
    }
}

/// The environment variable that caps the bytes one input file may hold; `bel` lists it with
/// its other limits (the host's `runtime::limits::INPUT_BYTES` is built from these two).
pub const INPUT_LIMIT_VAR: &str = "BEL_MAX_INPUT_BYTES";
/// The cap when [`INPUT_LIMIT_VAR`] is unset: 1 GiB.
pub const INPUT_LIMIT_DEFAULT: u64 = 1 << 30;

/// The input cap in force: [`INPUT_LIMIT_VAR`] when set to a positive number, else the default.
fn input_limit() -> Result<u64> {
    match std::env::var(INPUT_LIMIT_VAR) {
        Err(_) => Ok(INPUT_LIMIT_DEFAULT),
        Ok(text) => text.trim().parse::<u64>().ok().filter(|&n| n > 0).ok_or_else(|| {
            GeometryError::Invalid(format!("{INPUT_LIMIT_VAR}={text:?} is not a positive whole number"))
        }),
    }
}

/// Reads a whole file, refusing one larger than the input cap. The read itself is capped, so a
/// device file or a pipe that never ends stops at the cap instead of filling the memory.
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    read_bytes_within(path, input_limit()?)
}

fn read_bytes_within(path: &Path, limit: u64) -> Result<Vec<u8>> {
    use std::io::Read;
    let too_large = || {
        GeometryError::Invalid(format!(
            "{}: larger than the limit of {limit} bytes of input; set {INPUT_LIMIT_VAR} to raise it",
            path.display()
        ))
    };
    let file = std::fs::File::open(path).map_err(|e| GeometryError::io(path, e))?;
    if file.metadata().is_ok_and(|m| m.is_file() && m.len() > limit) {
        return Err(too_large());
    }
    let mut bytes = Vec::new();
    file.take(limit.saturating_add(1)).read_to_end(&mut bytes).map_err(|e| GeometryError::io(path, e))?;
    if bytes.len() as u64 > limit {
        return Err(too_large());
    }
    Ok(bytes)
}

/// [`read_bytes`] as UTF-8 text.
pub(crate) fn read_text(path: &Path) -> Result<String> {
    String::from_utf8(read_bytes(path)?)
        .map_err(|e| GeometryError::Invalid(format!("{}: not UTF-8 text: {e}", path.display())))
}

/// Reads a text mesh format with its `parse(text, file name)`.
pub(crate) fn read_with(path: &Path, parse: fn(&str, &str) -> Result<TriMesh>) -> Result<TriMesh> {
    parse(&read_text(path)?, &path.display().to_string())
}

pub(crate) fn write_text(path: &Path, text: String) -> Result<()> {
    std::fs::write(path, text).map_err(|e| GeometryError::io(path, e))
}

/// Fans a polygon into triangles around its first corner: exact for convex polygons, which is
/// what mesh files hold in practice.
pub(crate) fn fan(poly: &[u32], out: &mut Vec<[u32; 3]>) {
    for k in 1..poly.len().saturating_sub(1) {
        out.push([poly[0], poly[k], poly[k + 1]]);
    }
}

/// Parses a coordinate and refuses NaN and infinities, which would poison every later sum.
pub(crate) fn coordinate(tok: &str, file: &str, line: usize, what: &str) -> Result<f32> {
    match tok.parse::<f32>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(GeometryError::parse(file, line, format!("{what}: non-finite value {tok:?}"))),
        Err(_) => Err(GeometryError::parse(file, line, format!("{what}: {tok:?} is not a number"))),
    }
}

/// A vertex index checked against the vertex count while the line number is still at hand.
pub(crate) fn index_in_range(index: i64, vertices: usize, file: &str, line: usize) -> Result<u32> {
    if index < 0 || index as u64 >= vertices as u64 {
        return Err(GeometryError::parse(
            file,
            line,
            format!("vertex index {index} out of range (the file has {vertices} vertices)"),
        ));
    }
    Ok(index as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_over_the_cap_and_an_endless_device_are_refused_without_reading_them_whole() {
        let dir = std::env::temp_dir().join(format!("bel-geometry-cap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("big.off");
        std::fs::write(&file, vec![b'#'; 4096]).unwrap();
        assert!(read_bytes_within(&file, 4096).is_ok());
        let err = read_bytes_within(&file, 4095).unwrap_err().to_string();
        assert!(err.contains("4095") && err.contains(INPUT_LIMIT_VAR), "{err}");
        let err = read_bytes_within(Path::new("/dev/zero"), 1 << 20).unwrap_err().to_string();
        assert!(err.contains("limit"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

//! STL (stereolithography), ASCII and binary, parsed by the `stl_io` crate. STL keeps each
//! triangle's three corners apart, so corners with identical coordinates are welded into one
//! vertex: geodesics, the Laplacian and the registration's adjacency need a connected mesh.
//! Normals are recomputed from the corners; the file's own are read past.

use std::borrow::Cow;
use std::io::Cursor;
use std::path::Path;

use glam::Vec3;

use crate::error::{GeometryError, Result};
use crate::io::read_bytes;
use crate::mesh::TriMesh;

/// A binary STL's fixed part: the 80-byte header and the triangle count.
const HEADER: usize = 84;
/// One binary triangle: a normal, three corners (12 f32) and a 2-byte attribute count.
const TRIANGLE: usize = 50;

pub fn read(path: impl AsRef<Path>) -> Result<TriMesh> {
    let path = path.as_ref();
    parse(&read_bytes(path)?, &path.display().to_string())
}

pub fn write(path: impl AsRef<Path>, mesh: &TriMesh) -> Result<()> {
    let path = path.as_ref();
    std::fs::write(path, to_bytes(mesh)).map_err(|e| GeometryError::io(path, e))
}

/// Binary STL (the only encoding `stl_io` writes), one facet per face with its unit normal.
pub fn to_bytes(mesh: &TriMesh) -> Vec<u8> {
    let normals = mesh.face_normals();
    let triangles: Vec<stl_io::Triangle> = (0..mesh.faces.len())
        .map(|f| stl_io::Triangle {
            normal: stl_io::Normal::new(normals[f].to_array()),
            vertices: mesh.corners(f).map(|c| stl_io::Vertex::new(c.to_array())),
        })
        .collect();
    let mut out = Vec::with_capacity(HEADER + TRIANGLE * triangles.len());
    stl_io::write_stl(&mut out, triangles.iter()).expect("writing to memory does not fail");
    out
}

/// The triangle count a binary STL declares, when `bytes` hold exactly that many triangles.
fn binary_count(bytes: &[u8]) -> Option<usize> {
    let count = u32::from_le_bytes(bytes.get(80..HEADER)?.try_into().ok()?) as usize;
    (bytes.len() as u64 == HEADER as u64 + TRIANGLE as u64 * count as u64).then_some(count)
}

/// Why `bytes` are neither STL encoding.
fn neither(bytes: &[u8]) -> String {
    match bytes.get(80..HEADER) {
        None => format!("{} bytes: too short for a binary STL header and not ASCII STL", bytes.len()),
        Some(c) => {
            let count = u64::from(u32::from_le_bytes(c.try_into().expect("4 bytes")));
            format!(
                "{} bytes, but the binary header declares {count} triangles ({} bytes), and the file does not start with \"solid \"",
                bytes.len(),
                HEADER as u64 + TRIANGLE as u64 * count
            )
        }
    }
}

pub fn parse(bytes: &[u8], file: &str) -> Result<TriMesh> {
    let bad = |what: String| GeometryError::Invalid(format!("{file}: {what}"));
    let says_solid = bytes.starts_with(b"solid") && bytes.get(5).is_some_and(u8::is_ascii_whitespace);
    // What `stl_io` is handed. A file whose size is exactly its binary layout's is binary; many
    // binary writers start the free-text header with "solid" too, which would send `stl_io` down
    // its ASCII path, so that word is blanked (the header carries no data). An ASCII file needs
    // a name after "solid" for `stl_io`; a nameless `solid` line (common) gets one.
    let input: Cow<[u8]> = match (binary_count(bytes).is_some(), says_solid) {
        (true, false) => Cow::Borrowed(bytes),
        (true, true) => Cow::Owned([b"     ".as_slice(), &bytes[5..]].concat()),
        (false, true) if bytes.starts_with(b"solid ") => Cow::Borrowed(bytes),
        (false, true) => Cow::Owned([b"solid unnamed".as_slice(), &bytes[5..]].concat()),
        (false, false) => return Err(bad(neither(bytes))),
    };
    let mesh = stl_io::read_stl(&mut Cursor::new(&input[..])).map_err(|e| bad(format!("not readable as STL: {e}")))?;
    let vertices: Vec<Vec3> = mesh.vertices.iter().map(|v| Vec3::from_array(v.0)).collect();
    let faces = mesh
        .faces
        .iter()
        .map(|f| f.vertices.map(|i| u32::try_from(i).map_err(|_| bad(format!("vertex {i} does not fit 32 bits")))))
        .map(|[a, b, c]| Ok([a?, b?, c?]))
        .collect::<Result<Vec<_>>>()?;
    if faces.is_empty() {
        return Err(bad("no triangles".into()));
    }
    if let Some(i) = vertices.iter().position(|v| !v.is_finite()) {
        return Err(bad(format!("vertex {i} has a non-finite coordinate")));
    }
    TriMesh::new(vertices, faces)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetrahedron() -> TriMesh {
        let v = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]].map(Vec3::from_array).to_vec();
        TriMesh::new(v, vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]).unwrap()
    }

    #[test]
    fn binary_round_trip_welds_shared_corners_back_into_four_vertices() {
        let t = tetrahedron();
        let bytes = to_bytes(&t);
        assert_eq!(bytes.len(), HEADER + 4 * TRIANGLE);
        let back = parse(&bytes, "t.stl").unwrap();
        assert_eq!(back.vertices.len(), 4);
        assert_eq!(back.faces.len(), 4);
        for f in 0..4 {
            assert_eq!(back.corners(f), t.corners(f));
        }
    }

    #[test]
    fn ascii_and_a_binary_header_that_says_solid_both_read() {
        let text = "solid t\nfacet normal 0 0 1\n outer loop\n  vertex 0 0 0\n  vertex 1 0 0\n  vertex 0 1 0\n endloop\nendfacet\n\
                    facet normal 0 0 1\n outer loop\n  vertex 1 0 0\n  vertex 1 1 0\n  vertex 0 1 0\n endloop\nendfacet\nendsolid t\n";
        let m = parse(text.as_bytes(), "a.stl").unwrap();
        assert_eq!((m.vertices.len(), m.faces.len()), (4, 2));
        // A `solid` line without a name, as many writers leave it.
        let nameless = text.replacen("solid t\n", "solid\n", 1);
        assert_eq!(parse(nameless.as_bytes(), "c.stl").unwrap(), m);
        let mut bytes = to_bytes(&tetrahedron());
        bytes[..6].copy_from_slice(b"solid ");
        assert_eq!(parse(&bytes, "b.stl").unwrap().faces.len(), 4);
    }

    #[test]
    fn a_short_file_a_lying_count_and_non_finite_corners_are_errors() {
        assert!(parse(b"", "e.stl").unwrap_err().to_string().contains("too short"));
        let mut bytes = to_bytes(&tetrahedron());
        bytes[80..84].copy_from_slice(&u32::MAX.to_le_bytes());
        let err = parse(&bytes, "c.stl").unwrap_err().to_string();
        assert!(err.contains("c.stl") && err.contains("4294967295 triangles"), "{err}");
        let mut bytes = to_bytes(&tetrahedron());
        bytes[HEADER + 12..HEADER + 16].copy_from_slice(&f32::NAN.to_le_bytes());
        let err = parse(&bytes, "n.stl").unwrap_err().to_string();
        assert!(err.contains("n.stl") && err.contains("non-finite"), "{err}");
        let text = "solid t\nfacet normal 0 0 1\n outer loop\n  vertex 0 0\n endloop\nendfacet\nendsolid t\n";
        assert!(parse(text.as_bytes(), "bad.stl").unwrap_err().to_string().contains("bad.stl"));
    }
}

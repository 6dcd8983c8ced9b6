//! Object File Format (OFF): the `OFF` keyword, `vertices faces edges` counts, one vertex and one
//! polygon per line. Per-face or per-vertex colours after the declared values are ignored, since
//! many OFF writers append them.

use std::fmt::Write;
use std::path::Path;

use glam::Vec3;

use crate::error::{GeometryError, Result};
use crate::io::{coordinate, fan, index_in_range, read_with, write_text};
use crate::mesh::TriMesh;

pub fn read(path: impl AsRef<Path>) -> Result<TriMesh> {
    read_with(path.as_ref(), parse)
}

pub fn write(path: impl AsRef<Path>, mesh: &TriMesh) -> Result<()> {
    write_text(path.as_ref(), to_string(mesh))
}

pub fn to_string(mesh: &TriMesh) -> String {
    let mut s = format!("OFF\n{} {} 0\n", mesh.vertices.len(), mesh.faces.len());
    for v in &mesh.vertices {
        let _ = writeln!(s, "{} {} {}", v.x, v.y, v.z);
    }
    for [a, b, c] in &mesh.faces {
        let _ = writeln!(s, "3 {a} {b} {c}");
    }
    s
}

pub fn parse(text: &str, file: &str) -> Result<TriMesh> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.split('#').next().unwrap_or("").trim()))
        .filter(|(_, l)| !l.is_empty());
    let mut last = 0;
    let mut next_line = |what: &str| {
        let r = lines.next().ok_or_else(|| GeometryError::truncated(file, last + 1, format!("expected {what}")));
        if let Ok((l, _)) = r {
            last = l;
        }
        r
    };
    let (line, first) = next_line("the OFF keyword")?;
    let rest = first
        .strip_prefix("OFF")
        .ok_or_else(|| GeometryError::parse(file, line, format!("expected \"OFF\", found {first:?}")))?
        .trim();
    // Some writers put the counts on the keyword's line.
    let (line, counts) = if rest.is_empty() { next_line("the vertex, face and edge counts")? } else { (line, rest) };
    let counts: Vec<usize> =
        counts.split_whitespace().map(|t| t.parse::<usize>()).collect::<Result<_, _>>().map_err(|_| {
            GeometryError::parse(file, line, format!("counts {counts:?} are not non-negative integers"))
        })?;
    let [nv, nf, ..] = counts[..] else {
        return Err(GeometryError::parse(file, line, "expected vertex, face and edge counts"));
    };
    // The counts are untrusted: reserve no more than the text could hold.
    let cap = text.len() / 6;
    let mut mesh = TriMesh { vertices: Vec::with_capacity(nv.min(cap)), faces: Vec::with_capacity(nf.min(cap)) };
    for k in 0..nv {
        let (line, text) = next_line(&format!("vertex {k} of {nv}"))?;
        let toks: Vec<&str> = text.split_whitespace().collect();
        if toks.len() < 3 {
            return Err(GeometryError::parse(file, line, format!("vertex {k}: expected x y z, found {text:?}")));
        }
        let mut p = Vec3::ZERO;
        for axis in 0..3 {
            p[axis] = coordinate(toks[axis], file, line, &format!("vertex {k}"))?;
        }
        mesh.vertices.push(p);
    }
    let mut poly = Vec::new();
    for k in 0..nf {
        let (line, text) = next_line(&format!("face {k} of {nf}"))?;
        let toks: Vec<&str> = text.split_whitespace().collect();
        let n: usize = toks
            .first()
            .and_then(|t| t.parse().ok())
            .ok_or_else(|| GeometryError::parse(file, line, format!("face {k}: no vertex count")))?;
        if n < 3 {
            return Err(GeometryError::parse(
                file,
                line,
                format!("face {k}: a face needs 3 or more vertices, found {n}"),
            ));
        }
        // `n` is untrusted: `toks.len() - 1 < n`, not `toks.len() < n + 1`, which overflows on a
        // count of 2^64 - 1 (found by the meshes fuzz target).
        if toks.len() - 1 < n {
            return Err(GeometryError::parse(
                file,
                line,
                format!("face {k}: declares {n} vertices, lists {}", toks.len() - 1),
            ));
        }
        poly.clear();
        for t in &toks[1..=n] {
            let i: i64 =
                t.parse().map_err(|_| GeometryError::parse(file, line, format!("face {k}: {t:?} is not an index")))?;
            poly.push(index_in_range(i, nv, file, line)?);
        }
        fan(&poly, &mut mesh.faces);
    }
    if let Some((line, _)) = lines.next() {
        return Err(GeometryError::parse(file, line, format!("data after the {nf} faces the counts declare")));
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::grid_plane;

    #[test]
    fn round_trip() {
        let mut m = grid_plane(3, 1, 0.1);
        m.vertices[0].z = 0.25;
        assert_eq!(parse(&to_string(&m), "m.off").unwrap(), m);
    }

    #[test]
    fn a_face_count_of_u64_max_is_an_error() {
        let err = parse("OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n018446744073709551615\n0 \n4.0", "f.off").unwrap_err();
        assert!(err.to_string().contains("declares 18446744073709551615 vertices"), "{err}");
    }

    #[test]
    fn quads_comments_colours() {
        let t = "OFF # cube side\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3 255 0 0\n";
        assert_eq!(parse(t, "q.off").unwrap().faces, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(parse("OFF 3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "q.off").unwrap().faces.len(), 1);
    }

    #[test]
    fn bad_files_name_the_line() {
        let e = |t: &str| parse(t, "bad.off").unwrap_err().to_string();
        assert_eq!(e("OFF\n3 1 0\n0 0 0\n1 0 0\n"), "bad.off:5: file ends early: expected vertex 2 of 3");
        assert_eq!(
            e("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n"),
            "bad.off:6: vertex index 3 out of range (the file has 3 vertices)"
        );
        assert_eq!(e("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n4 0 1 2\n"), "bad.off:6: face 0: declares 4 vertices, lists 3");
        assert_eq!(
            e("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 2\n"),
            "bad.off:7: data after the 1 faces the counts declare"
        );
        assert_eq!(e("PLY\n"), "bad.off:1: expected \"OFF\", found \"PLY\"");
        assert!(e("OFF\n3 x 0\n").starts_with("bad.off:2: counts"));
    }
}

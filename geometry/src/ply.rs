//! Stanford PLY in its three encodings: ASCII, binary little-endian and binary big-endian. Only `x y z` of the `vertex` element and the
//! `vertex_indices` (or `vertex_index`) list of the `face` element are kept; other properties and
//! elements are read past, so files with normals, colours or custom data still load.

use std::path::Path;

use glam::Vec3;

use crate::error::{GeometryError, Result};
use crate::io::{fan, index_in_range, read_bytes};
use crate::mesh::TriMesh;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    Ascii,
    BinaryLittleEndian,
    BinaryBigEndian,
}

pub fn read(path: impl AsRef<Path>) -> Result<TriMesh> {
    let path = path.as_ref();
    parse(&read_bytes(path)?, &path.display().to_string())
}

pub fn write(path: impl AsRef<Path>, mesh: &TriMesh, encoding: Encoding) -> Result<()> {
    let path = path.as_ref();
    std::fs::write(path, to_bytes(mesh, encoding)).map_err(|e| GeometryError::io(path, e))
}

/// [`write`] with an RGB colour per vertex (`uchar red green blue`, which MeshLab, Blender and
/// Open3D show). Errors when there is not one colour per vertex.
pub fn write_coloured(path: impl AsRef<Path>, mesh: &TriMesh, colours: &[[u8; 3]], encoding: Encoding) -> Result<()> {
    let path = path.as_ref();
    if colours.len() != mesh.vertices.len() {
        return Err(GeometryError::Degenerate(format!(
            "{} colours for {} vertices",
            colours.len(),
            mesh.vertices.len()
        )));
    }
    std::fs::write(path, encode(mesh, Some(colours), encoding)).map_err(|e| GeometryError::io(path, e))
}

/// Vertices as `float x y z`, faces as `list uchar int vertex_indices`: the layout most tools
/// read.
pub fn to_bytes(mesh: &TriMesh, encoding: Encoding) -> Vec<u8> {
    encode(mesh, None, encoding)
}

fn encode(mesh: &TriMesh, colours: Option<&[[u8; 3]]>, encoding: Encoding) -> Vec<u8> {
    let format = match encoding {
        Encoding::Ascii => "ascii",
        Encoding::BinaryLittleEndian => "binary_little_endian",
        Encoding::BinaryBigEndian => "binary_big_endian",
    };
    let colour_props =
        if colours.is_some() { "property uchar red\nproperty uchar green\nproperty uchar blue\n" } else { "" };
    let mut out = format!(
        "ply\nformat {format} 1.0\ncomment written by bel-geometry\nelement vertex {}\nproperty float x\n\
         property float y\nproperty float z\n{colour_props}element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.vertices.len(),
        mesh.faces.len()
    )
    .into_bytes();
    match encoding {
        Encoding::Ascii => {
            use std::fmt::Write;
            let mut s = String::new();
            for (i, v) in mesh.vertices.iter().enumerate() {
                // `{}` on f32 prints the shortest string that reads back to the same bits.
                let _ = write!(s, "{} {} {}", v.x, v.y, v.z);
                if let Some(c) = colours {
                    let _ = write!(s, " {} {} {}", c[i][0], c[i][1], c[i][2]);
                }
                s.push('\n');
            }
            for [a, b, c] in &mesh.faces {
                let _ = writeln!(s, "3 {a} {b} {c}");
            }
            out.extend_from_slice(s.as_bytes());
        }
        Encoding::BinaryLittleEndian | Encoding::BinaryBigEndian => {
            let big = encoding == Encoding::BinaryBigEndian;
            let f32_bytes = |v: f32| if big { v.to_be_bytes() } else { v.to_le_bytes() };
            let i32_bytes = |v: i32| if big { v.to_be_bytes() } else { v.to_le_bytes() };
            for (i, v) in mesh.vertices.iter().enumerate() {
                for c in v.to_array() {
                    out.extend_from_slice(&f32_bytes(c));
                }
                if let Some(c) = colours {
                    out.extend_from_slice(&c[i]);
                }
            }
            for f in &mesh.faces {
                out.push(3);
                for &i in f {
                    out.extend_from_slice(&i32_bytes(i as i32));
                }
            }
        }
    }
    out
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn from_name(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn is_integer(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }

    /// Every PLY scalar fits an f64 exactly, so one decoder serves coordinates and indices.
    /// `b` holds the scalar's bytes in the file's order; big-endian ones are reversed first.
    fn decode(self, b: &[u8], big_endian: bool) -> f64 {
        let mut w = [0u8; 8];
        w[..b.len()].copy_from_slice(b);
        if big_endian {
            w[..b.len()].reverse();
        }
        let [b0, b1, b2, b3, ..] = w;
        match self {
            Scalar::I8 => f64::from(b0 as i8),
            Scalar::U8 => f64::from(b0),
            Scalar::I16 => f64::from(i16::from_le_bytes([b0, b1])),
            Scalar::U16 => f64::from(u16::from_le_bytes([b0, b1])),
            Scalar::I32 => f64::from(i32::from_le_bytes([b0, b1, b2, b3])),
            Scalar::U32 => f64::from(u32::from_le_bytes([b0, b1, b2, b3])),
            Scalar::F32 => f64::from(f32::from_le_bytes([b0, b1, b2, b3])),
            Scalar::F64 => f64::from_le_bytes(w),
        }
    }
}

#[derive(Clone, Debug)]
enum Property {
    Scalar { name: String, ty: Scalar },
    List { name: String, count: Scalar, item: Scalar },
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

/// What a property means to us.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
    Coord(usize),
    Indices,
    Skip,
}

struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    /// Byte offset of the body and the number of header lines, so body lines keep file numbering.
    body: usize,
    lines: usize,
}

fn parse_header(bytes: &[u8], file: &str) -> Result<Header> {
    let mut pos = 0;
    let mut line_no = 0;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        if pos >= bytes.len() {
            return Err(GeometryError::truncated(file, line_no, "the header has no end_header line"));
        }
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map_or(bytes.len(), |e| pos + e);
        line_no += 1;
        let raw = &bytes[pos..end];
        pos = (end + 1).min(bytes.len());
        let text = std::str::from_utf8(raw)
            .map_err(|_| GeometryError::parse(file, line_no, "header line is not text"))?
            .trim_end_matches('\r');
        let toks: Vec<&str> = text.split_whitespace().collect();
        if line_no == 1 {
            if toks != ["ply"] {
                return Err(GeometryError::parse(file, 1, format!("expected \"ply\", found {text:?}")));
            }
            continue;
        }
        let bad = |what: String| GeometryError::parse(file, line_no, what);
        match toks.as_slice() {
            [] | ["comment", ..] | ["obj_info", ..] => {}
            ["format", fmt, _version] => {
                encoding = Some(match *fmt {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::BinaryLittleEndian,
                    "binary_big_endian" => Encoding::BinaryBigEndian,
                    other => return Err(bad(format!("unknown PLY format {other:?}"))),
                })
            }
            ["element", name, count] => {
                let count = count.parse().map_err(|_| bad(format!("element count {count:?} is not a number")))?;
                elements.push(Element { name: (*name).to_owned(), count, properties: Vec::new() });
            }
            ["property", "list", count, item, name] => {
                let el = elements.last_mut().ok_or_else(|| bad("property before any element".into()))?;
                let count = Scalar::from_name(count).ok_or_else(|| bad(format!("unknown type {count:?}")))?;
                let item = Scalar::from_name(item).ok_or_else(|| bad(format!("unknown type {item:?}")))?;
                if !count.is_integer() {
                    return Err(bad(format!("list count type {count:?} is not an integer")));
                }
                el.properties.push(Property::List { name: (*name).to_owned(), count, item });
            }
            ["property", ty, name] => {
                let el = elements.last_mut().ok_or_else(|| bad("property before any element".into()))?;
                let ty = Scalar::from_name(ty).ok_or_else(|| bad(format!("unknown type {ty:?}")))?;
                el.properties.push(Property::Scalar { name: (*name).to_owned(), ty });
            }
            ["end_header"] => break,
            _ => return Err(bad(format!("unrecognised header line {text:?}"))),
        }
    }
    let encoding = encoding.ok_or_else(|| GeometryError::parse(file, line_no, "the header has no format line"))?;
    Ok(Header { encoding, elements, body: pos, lines: line_no })
}

fn roles(el: &Element, file: &str) -> Result<Vec<Role>> {
    let roles: Vec<Role> = el
        .properties
        .iter()
        .map(|p| match (el.name.as_str(), p) {
            ("vertex", Property::Scalar { name, .. }) => match name.as_str() {
                "x" => Role::Coord(0),
                "y" => Role::Coord(1),
                "z" => Role::Coord(2),
                _ => Role::Skip,
            },
            ("face", Property::List { name, .. }) if name == "vertex_indices" || name == "vertex_index" => {
                Role::Indices
            }
            _ => Role::Skip,
        })
        .collect();
    if el.name == "vertex" {
        for (axis, n) in ["x", "y", "z"].iter().enumerate() {
            if !roles.contains(&Role::Coord(axis)) {
                return Err(GeometryError::Invalid(format!("{file}: the vertex element has no property {n}")));
            }
        }
    }
    if el.name == "face" && !roles.contains(&Role::Indices) {
        return Err(GeometryError::Invalid(format!("{file}: the face element has no vertex_indices list")));
    }
    Ok(roles)
}

pub fn parse(bytes: &[u8], file: &str) -> Result<TriMesh> {
    let header = parse_header(bytes, file)?;
    let nv = header
        .elements
        .iter()
        .find(|e| e.name == "vertex")
        .map(|e| e.count)
        .ok_or_else(|| GeometryError::Invalid(format!("{file}: the header declares no vertex element")))?;
    // The header's count is untrusted: reserve no more than the file could hold.
    let mut mesh = TriMesh { vertices: Vec::with_capacity(nv.min(bytes.len() / 6)), faces: Vec::new() };
    match header.encoding {
        Encoding::Ascii => parse_ascii(bytes, &header, nv, file, &mut mesh)?,
        Encoding::BinaryLittleEndian | Encoding::BinaryBigEndian => parse_binary(bytes, &header, nv, file, &mut mesh)?,
    }
    Ok(mesh)
}

/// One element instance per line, as every ASCII PLY writer does; that lets a short or long line
/// be reported where it is instead of shifting every value after it.
fn parse_ascii(bytes: &[u8], header: &Header, nv: usize, file: &str, mesh: &mut TriMesh) -> Result<()> {
    let body = std::str::from_utf8(&bytes[header.body..])
        .map_err(|_| GeometryError::parse(file, header.lines + 1, "the ASCII body is not UTF-8 text"))?;
    let mut lines =
        body.lines().enumerate().map(|(i, l)| (header.lines + 1 + i, l)).filter(|(_, l)| !l.trim().is_empty());
    let mut last_line = header.lines;
    let mut poly = Vec::new();
    for el in &header.elements {
        let roles = roles(el, file)?;
        for k in 0..el.count {
            let Some((line, text)) = lines.next() else {
                return Err(GeometryError::truncated(
                    file,
                    last_line + 1,
                    format!("expected {} {} of {}", el.name, k, el.count),
                ));
            };
            last_line = line;
            let mut toks = text.split_whitespace();
            let mut next = |what: &str| {
                toks.next().ok_or_else(|| {
                    GeometryError::parse(file, line, format!("{} {k}: too few values (missing {what})", el.name))
                })
            };
            let mut p = Vec3::ZERO;
            for (prop, role) in el.properties.iter().zip(&roles) {
                match prop {
                    Property::Scalar { name, .. } => {
                        let tok = next(name)?;
                        let v: f64 = tok.parse().map_err(|_| {
                            GeometryError::parse(file, line, format!("{name}: {tok:?} is not a number"))
                        })?;
                        if let Role::Coord(axis) = role {
                            if !v.is_finite() {
                                return Err(GeometryError::parse(file, line, format!("{name}: non-finite value")));
                            }
                            p[*axis] = v as f32;
                        }
                    }
                    Property::List { name, .. } => {
                        let tok = next(name)?;
                        let n: usize = tok.parse().map_err(|_| {
                            GeometryError::parse(file, line, format!("{name}: list length {tok:?} is not a count"))
                        })?;
                        poly.clear();
                        for _ in 0..n {
                            let tok = next(name)?;
                            if *role == Role::Indices {
                                let i: i64 = tok.parse().map_err(|_| {
                                    GeometryError::parse(file, line, format!("{name}: {tok:?} is not an index"))
                                })?;
                                poly.push(index_in_range(i, nv, file, line)?);
                            }
                        }
                        if *role == Role::Indices {
                            push_polygon(&poly, file, line, mesh)?;
                        }
                    }
                }
            }
            if toks.next().is_some() {
                return Err(GeometryError::parse(
                    file,
                    line,
                    format!("{} {k}: more values than the header's {} properties", el.name, el.properties.len()),
                ));
            }
            if el.name == "vertex" {
                mesh.vertices.push(p);
            }
        }
    }
    if let Some((line, _)) = lines.next() {
        return Err(GeometryError::parse(file, line, "data after the last element the header declares"));
    }
    Ok(())
}

fn push_polygon(poly: &[u32], file: &str, line: usize, mesh: &mut TriMesh) -> Result<()> {
    if poly.len() < 3 {
        return Err(GeometryError::parse(file, line, format!("a face needs 3 or more vertices, found {}", poly.len())));
    }
    fan(poly, &mut mesh.faces);
    Ok(())
}

fn parse_binary(bytes: &[u8], header: &Header, nv: usize, file: &str, mesh: &mut TriMesh) -> Result<()> {
    let mut pos = header.body;
    let big_endian = header.encoding == Encoding::BinaryBigEndian;
    let binary = |offset: usize, what: String| GeometryError::Binary { file: file.to_owned(), offset, what };
    let mut poly = Vec::new();
    for el in &header.elements {
        let roles = roles(el, file)?;
        for k in 0..el.count {
            let take = |pos: &mut usize, ty: Scalar, name: &str| -> Result<f64> {
                let end = *pos + ty.size();
                if end > bytes.len() {
                    return Err(binary(*pos, format!("file ends inside {} {k} of {} ({name})", el.name, el.count)));
                }
                let v = ty.decode(&bytes[*pos..end], big_endian);
                *pos = end;
                Ok(v)
            };
            let mut p = Vec3::ZERO;
            for (prop, role) in el.properties.iter().zip(&roles) {
                match prop {
                    Property::Scalar { name, ty } => {
                        let at = pos;
                        let v = take(&mut pos, *ty, name)?;
                        if let Role::Coord(axis) = role {
                            if !v.is_finite() {
                                return Err(binary(at, format!("{} {k}: {name} is not finite", el.name)));
                            }
                            p[*axis] = v as f32;
                        }
                    }
                    Property::List { name, count, item } => {
                        let at = pos;
                        let n = take(&mut pos, *count, name)?;
                        if n < 0.0 {
                            return Err(binary(at, format!("{} {k}: negative list length {n}", el.name)));
                        }
                        poly.clear();
                        for _ in 0..n as usize {
                            let at = pos;
                            let i = take(&mut pos, *item, name)?;
                            if *role == Role::Indices {
                                if i.fract() != 0.0 || i < 0.0 || i >= nv as f64 {
                                    return Err(binary(
                                        at,
                                        format!("{} {k}: vertex index {i} out of range ({nv} vertices)", el.name),
                                    ));
                                }
                                poly.push(i as u32);
                            }
                        }
                        if *role == Role::Indices && poly.len() < 3 {
                            return Err(binary(at, format!("{} {k}: a face needs 3 or more vertices", el.name)));
                        }
                        if *role == Role::Indices {
                            fan(&poly, &mut mesh.faces);
                        }
                    }
                }
            }
            if el.name == "vertex" {
                mesh.vertices.push(p);
            }
        }
    }
    if pos != bytes.len() {
        return Err(binary(pos, format!("{} bytes after the last element the header declares", bytes.len() - pos)));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::grid_plane;

    fn sample() -> TriMesh {
        let mut m = grid_plane(3, 2, 0.3);
        m.vertices[4].z = 1.0 / 3.0;
        m
    }

    #[test]
    fn round_trips_ascii_and_binary() {
        let m = sample();
        for enc in [Encoding::Ascii, Encoding::BinaryLittleEndian, Encoding::BinaryBigEndian] {
            let back = parse(&to_bytes(&m, enc), "mem.ply").unwrap();
            assert_eq!(back, m, "{enc:?}");
        }
    }

    /// A coloured file reads back to the same mesh (the colours are read past), in both
    /// encodings, and names its colours in the header.
    #[test]
    fn coloured_files_round_trip() {
        let m = sample();
        let colours: Vec<[u8; 3]> = (0..m.vertices.len()).map(|i| [i as u8, 255 - i as u8, 7]).collect();
        for enc in [Encoding::Ascii, Encoding::BinaryLittleEndian, Encoding::BinaryBigEndian] {
            let bytes = encode(&m, Some(&colours), enc);
            assert!(String::from_utf8_lossy(&bytes).contains("property uchar red\nproperty uchar green"));
            assert_eq!(parse(&bytes, "mem.ply").unwrap(), m, "{enc:?}");
        }
        let dir = std::env::temp_dir().join(format!("bel-ply-colour-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert!(write_coloured(dir.join("x.ply"), &m, &colours[1..], Encoding::Ascii).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn big_endian_files_of_mixed_scalar_types_read_as_their_little_endian_twins() {
        let head = |fmt: &str| {
            format!(
                "ply\nformat {fmt} 1.0\nelement vertex 3\nproperty double x\nproperty float y\n\
                 property short z\nelement face 1\nproperty list uchar uint vertex_indices\nend_header\n"
            )
            .into_bytes()
        };
        let (mut be, mut le) = (head("binary_big_endian"), head("binary_little_endian"));
        for (x, y, z) in [(0.5f64, -1.25f32, 3i16), (2.0, 0.0, -7), (1e3, 4.5, 0)] {
            be.extend(x.to_be_bytes().iter().chain(&y.to_be_bytes()).chain(&z.to_be_bytes()));
            le.extend(x.to_le_bytes().iter().chain(&y.to_le_bytes()).chain(&z.to_le_bytes()));
        }
        be.push(3);
        le.push(3);
        for i in [2u32, 0, 1] {
            be.extend(i.to_be_bytes());
            le.extend(i.to_le_bytes());
        }
        let m = parse(&be, "be.ply").unwrap();
        assert_eq!(m, parse(&le, "le.ply").unwrap());
        assert_eq!(m.vertices[0], Vec3::new(0.5, -1.25, 3.0));
        assert_eq!(m.vertices[1].z, -7.0);
        assert_eq!(m.faces, vec![[2, 0, 1]]);
    }

    #[test]
    fn extra_properties_elements_and_polygons() {
        let text = "ply\nformat ascii 1.0\ncomment x\nelement vertex 4\nproperty double x\nproperty float nx\n\
                    property float y\nproperty float z\nproperty uchar red\nelement face 1\n\
                    property list uchar uint vertex_index\nproperty int flags\nelement edge 1\nproperty int a\n\
                    property int b\nend_header\n0 9 0 0 1\n1 9 0 0 2\n1 9 1 0 3\n0 9 1 0 4\n4 0 1 2 3 7\n0 1\n";
        let m = parse(text.as_bytes(), "x.ply").unwrap();
        assert_eq!(m.vertices[2], Vec3::new(1.0, 1.0, 0.0));
        assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
    }

    fn err(text: &str) -> String {
        parse(text.as_bytes(), "bad.ply").unwrap_err().to_string()
    }

    const HEAD: &str = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                        property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";

    #[test]
    fn bad_ascii_files_name_the_line() {
        assert_eq!(err(&format!("{HEAD}0 0 0\n1 0 0\n")), "bad.ply:12: file ends early: expected vertex 2 of 3");
        assert_eq!(
            err(&format!("{HEAD}0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n")),
            "bad.ply:13: vertex index 3 out of range (the file has 3 vertices)"
        );
        assert_eq!(
            err(&format!("{HEAD}0 0 0\n1 0\n0 1 0\n3 0 1 2\n")),
            "bad.ply:11: vertex 1: too few values (missing z)"
        );
        assert_eq!(
            err(&format!("{HEAD}0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 2\n")),
            "bad.ply:14: data after the last element the header declares"
        );
        assert!(err(&format!("{HEAD}0 0 0\n1 0 0 5\n")).starts_with("bad.ply:11: vertex 1: more values"));
        assert!(err(&format!("{HEAD}0 x 0\n")).starts_with("bad.ply:10: y: \"x\" is not a number"));
        assert!(err("ply\nformat ascii 1.0\nelement vertex 1\n").contains("no end_header"));
        assert!(err("ply\nformat binary_middle_endian 1.0\nend_header\n").contains("unknown PLY format"));
        let huge = "ply\nformat ascii 1.0\nelement vertex 99999999999999\nproperty float x\nproperty float y\n\
                    property float z\nend_header\n0 0 0\n";
        assert_eq!(err(huge), "bad.ply:9: file ends early: expected vertex 1 of 99999999999999");
    }

    #[test]
    fn bad_binary_files_name_the_offset() {
        let m = sample();
        let good = to_bytes(&m, Encoding::BinaryLittleEndian);
        let short = &good[..good.len() - 2];
        let e = parse(short, "b.ply").unwrap_err().to_string();
        assert!(e.starts_with("b.ply: byte ") && e.contains("file ends inside face 11 of 12"), "{e}");
        let mut bad = good.clone();
        let n = bad.len();
        bad[n - 4..].copy_from_slice(&99i32.to_le_bytes());
        let e = parse(&bad, "b.ply").unwrap_err().to_string();
        assert!(e.contains("vertex index 99 out of range"), "{e}");
        let mut long = good;
        long.push(0);
        assert!(parse(&long, "b.ply").unwrap_err().to_string().contains("1 bytes after"));
    }
}

//! Point sets from CSV (`x,y` or `x,y,z` per row, an optional header row), in f64 because the
//! registration sets are stored at full double precision.

use std::path::Path;

use glam::{DVec2, DVec3};

use crate::error::{GeometryError, Result};
use crate::io::read_text;

pub fn read_points_2d(path: impl AsRef<Path>) -> Result<Vec<DVec2>> {
    let path = path.as_ref();
    Ok(parse_csv::<2>(&read_text(path)?, &path.display().to_string())?.into_iter().map(DVec2::from_array).collect())
}

pub fn read_points_3d(path: impl AsRef<Path>) -> Result<Vec<DVec3>> {
    let path = path.as_ref();
    Ok(parse_csv::<3>(&read_text(path)?, &path.display().to_string())?.into_iter().map(DVec3::from_array).collect())
}

/// Rows of exactly `D` finite numbers. The first non-empty row is taken as a header when none of
/// its fields is a number; anywhere else a non-number is an error, so a stray header in the middle
/// of a file is not silently skipped.
/// Read as RFC 4180 through the `csv` crate (quoted fields, a byte order mark, blank lines).
pub fn parse_csv<const D: usize>(text: &str, file: &str) -> Result<Vec<[f64; D]>> {
    let mut out = Vec::new();
    let mut first = true;
    let mut reader =
        csv::ReaderBuilder::new().has_headers(false).flexible(true).trim(csv::Trim::All).from_reader(text.as_bytes());
    for record in reader.records() {
        let record = record
            .map_err(|e| GeometryError::parse(file, e.position().map_or(0, |p| p.line() as usize), e.to_string()))?;
        let line = record.position().map_or(0, |p| p.line() as usize);
        let fields: Vec<&str> = record.iter().collect();
        if std::mem::take(&mut first) && fields.iter().all(|f| f.parse::<f64>().is_err()) {
            continue;
        }
        if fields.len() != D {
            return Err(GeometryError::parse(file, line, format!("expected {D} columns, found {}", fields.len())));
        }
        let mut p = [0.0; D];
        for (k, f) in fields.iter().enumerate() {
            p[k] = match f.parse::<f64>() {
                Ok(v) if v.is_finite() => v,
                Ok(_) => return Err(GeometryError::parse(file, line, format!("column {}: non-finite {f:?}", k + 1))),
                Err(_) => {
                    return Err(GeometryError::parse(file, line, format!("column {}: {f:?} is not a number", k + 1)));
                }
            };
        }
        out.push(p);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_optional_and_errors_name_the_line() {
        assert_eq!(parse_csv::<2>("x,y\n1,2\n\n3, 4\n", "a.csv").unwrap(), vec![[1.0, 2.0], [3.0, 4.0]]);
        assert_eq!(parse_csv::<3>("1,2,3\n", "a.csv").unwrap(), vec![[1.0, 2.0, 3.0]]);
        let e = |t: &str| parse_csv::<2>(t, "a.csv").unwrap_err().to_string();
        assert_eq!(e("x,y\n1,2\n3\n"), "a.csv:3: expected 2 columns, found 1");
        assert_eq!(e("1,2\nx,y\n"), "a.csv:2: column 1: \"x\" is not a number");
        assert_eq!(e("1,inf\n"), "a.csv:1: column 2: non-finite \"inf\"");
        // A byte order mark, quoted fields and CRLF line ends, as spreadsheets write them.
        assert_eq!(parse_csv::<2>("\u{feff}\"x\",\"y\"\r\n\"1\",2\r\n", "a.csv").unwrap(), vec![[1.0, 2.0]]);
    }

    #[test]
    fn reads_the_cpd_fish() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/registration/pointsets-2d");
        let x = read_points_2d(format!("{dir}/cpd_fish_X.csv")).unwrap();
        let y = read_points_2d(format!("{dir}/cpd_fish_Y.csv")).unwrap();
        assert_eq!((x.len(), y.len()), (91, 91));
        assert!((x[0] - DVec2::new(-0.9154191606171814, -0.16535078775508855)).length() < 1e-15);
        assert!(read_points_3d(format!("{dir}/cpd_fish_X.csv")).is_err());
    }
}

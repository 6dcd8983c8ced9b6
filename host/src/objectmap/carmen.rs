//! CARMEN logs (`.log` or `.log.gz`): the `FLASER` lines, each a front laser scan with its
//! (corrected) pose. Other messages (`ODOM`, `PARAM`, `NEFF`, comments) are read past.
//!
//! `FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta ...`: beams cover 180 degrees from
//! the robot's right; for odd `n` (181, 361) the step is `pi / (n - 1)`, for even `n` (180, 360)
//! `pi / n`. A reading at the log's largest range is the sensor's "no return".

use std::io::Read;
use std::path::Path;

use super::{Observations, Scan};
use crate::runtime::{Result, invalid};

/// Reads one log as one visit (`visit`), every scan of it.
pub fn read(path: &Path, visit: usize) -> Result<Observations> {
    let bytes = std::fs::read(path).map_err(|e| invalid(format!("{}: {e}", path.display())))?;
    let text = if path.extension().is_some_and(|e| e == "gz") {
        let mut s = String::new();
        flate2::read::GzDecoder::new(&bytes[..])
            .read_to_string(&mut s)
            .map_err(|e| invalid(format!("{}: not a gzip text file: {e}", path.display())))?;
        s
    } else {
        String::from_utf8(bytes).map_err(|_| invalid(format!("{}: not UTF-8 text", path.display())))?
    };
    parse(&text, &path.display().to_string(), visit)
}

/// Parses the text of a log; `name` labels errors.
pub fn parse(text: &str, name: &str, visit: usize) -> Result<Observations> {
    let mut scans = Vec::new();
    let mut beams = None;
    for (k, line) in text.lines().enumerate() {
        let mut f = line.split_whitespace();
        if f.next() != Some("FLASER") {
            continue;
        }
        let at = |what: &str| invalid(format!("{name} line {}: {what}", k + 1));
        let n: usize = f.next().and_then(|s| s.parse().ok()).ok_or_else(|| at("FLASER without a beam count"))?;
        if !(2..=100_000).contains(&n) {
            return Err(at(&format!("{n} beams")));
        }
        if *beams.get_or_insert(n) != n {
            return Err(at(&format!("{n} beams where earlier scans have {}", beams.unwrap_or(0))));
        }
        let mut num = |what: &str| -> Result<f64> {
            let s = f.next().ok_or_else(|| at(&format!("missing {what}")))?;
            let x: f64 = s.parse().map_err(|_| at(&format!("{what} {s:?} is not a number")))?;
            if x.is_finite() { Ok(x) } else { Err(at(&format!("{what} is not finite"))) }
        };
        let ranges = (0..n).map(|_| num("range")).collect::<Result<Vec<_>>>()?;
        if let Some(r) = ranges.iter().find(|&&r| r < 0.0) {
            return Err(at(&format!("negative range {r}")));
        }
        let pose = [num("x")?, num("y")?, num("theta")?];
        scans.push(Scan { visit, pose, ranges, colours: None });
    }
    let n = beams.ok_or_else(|| invalid(format!("{name}: no FLASER line")))?;
    let step = if n % 2 == 1 { std::f64::consts::PI / (n - 1) as f64 } else { std::f64::consts::PI / n as f64 };
    let max = scans.iter().flat_map(|s| s.ranges.iter().copied()).fold(0.0, f64::max);
    Observations::new(scans, n, step, max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flaser_lines_are_read_and_bad_ones_named() {
        let text = "# comment\nPARAM x 1\nFLASER 3 1.0 2.0 50.0 0.5 -1 0.1 0.5 -1 0.1 12.0 host 12.0\nODOM 0 0 0 0 0 0 1 h 1\n\
                    FLASER 3 1.5 50.0 2.5 1 2 3 1 2 3 13.0 host 13.0\n";
        let o = parse(text, "t.log", 2).unwrap();
        assert_eq!(o.scans.len(), 2);
        assert_eq!(o.scans[1].pose, [1.0, 2.0, 3.0]);
        assert!((o.step - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(o.max_range, 50.0);
        // The 50 m readings are no return: 4 points of 6.
        assert_eq!(o.points().len(), 4);
        let e = parse("FLASER 3 1.0 x 2.0 0 0 0\n", "t.log", 0).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("\"x\""), "{e}");
        let e = parse("FLASER 3 1.0 2.0\n", "t.log", 0).unwrap_err().to_string();
        assert!(e.contains("missing"), "{e}");
        let e = parse("FLASER 2 1 1 0 0 0\nFLASER 3 1 1 1 0 0 0\n", "t.log", 0).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("earlier"), "{e}");
        assert!(parse("ODOM 1 2 3\n", "t.log", 0).unwrap_err().to_string().contains("no FLASER"));
        assert!(parse("FLASER 2 -1 1 0 0 0\n", "t.log", 0).unwrap_err().to_string().contains("negative"));
    }
}

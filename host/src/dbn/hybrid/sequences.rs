//! One observed sequence of a hybrid 2TBN as CSV (RFC 4180, through the `csv` crate), the
//! shape `bel sample` writes: a header of variable names (discrete or continuous, any subset,
//! any order), then one row per slice; a discrete cell is a state name, a continuous cell a
//! finite number, an empty cell unobserved. Errors give the file and line. The input is read
//! up to [`limits::INPUT_BYTES`].

use std::io::Read;
use std::path::Path;

use super::model::{HybridDbn, HybridSlice};
use crate::dbn::sequences::csv_problem;
use crate::runtime::{Result, invalid, limits};

/// A column: a discrete variable or a continuous one.
#[derive(Clone, Copy, PartialEq)]
enum Column {
    Discrete(usize),
    Continuous(usize),
}

/// Reads every slice of `path`.
pub fn read(net: &HybridDbn, path: &Path) -> Result<Vec<HybridSlice>> {
    let file = std::fs::File::open(path).map_err(|e| invalid(format!("{}: {e}", path.display())))?;
    let limit = limits::INPUT_BYTES.value()?;
    parse(net, std::io::BufReader::new(file).take(limit), &path.display().to_string())
}

/// Reads every slice from `reader`; `source` names it in errors.
pub fn parse(net: &HybridDbn, reader: impl Read, source: &str) -> Result<Vec<HybridSlice>> {
    let mut csv = csv::ReaderBuilder::new().has_headers(true).trim(csv::Trim::All).from_reader(reader);
    let bad = |line: u64, what: String| invalid(format!("{source}:{line}: {what}"));
    let header = csv.headers().map_err(|e| bad(1, csv_problem(&e)))?.clone();
    if header.is_empty() || header.iter().all(str::is_empty) {
        return Err(bad(1, "empty file, expected a header of variable names".into()));
    }
    let mut columns = Vec::with_capacity(header.len());
    for name in header.iter() {
        let column = match (net.discrete.variable_index(name), net.continuous_index(name)) {
            (Some(v), _) => Column::Discrete(v),
            (None, Some(c)) => Column::Continuous(c),
            (None, None) => return Err(bad(1, format!("{name:?} is not a variable of {}", net.discrete.name))),
        };
        if columns.contains(&column) {
            return Err(bad(1, format!("{name} appears twice")));
        }
        columns.push(column);
    }
    let (nd, nc) = (net.discrete.variables.len(), net.continuous.len());
    let mut slices = Vec::new();
    for (i, record) in csv.records().enumerate() {
        let line = i as u64 + 2;
        let record = record.map_err(|e| bad(line, csv_problem(&e)))?;
        limits::STEPS.check_usize(slices.len() + 1, "a hybrid sequence")?;
        let mut slice = HybridSlice { discrete: vec![None; nd], continuous: vec![None; nc] };
        for (cell, column) in record.iter().zip(&columns) {
            if cell.is_empty() {
                continue;
            }
            match *column {
                Column::Discrete(v) => {
                    let var = &net.discrete.variables[v];
                    let s = var
                        .states
                        .iter()
                        .position(|s| s == cell)
                        .ok_or_else(|| bad(line, format!("{cell:?} is not a state of {}", var.name)))?;
                    slice.discrete[v] = Some(s);
                }
                Column::Continuous(c) => {
                    let x: f64 = cell.parse().ok().filter(|x: &f64| x.is_finite()).ok_or_else(|| {
                        bad(line, format!("{cell:?} is not a finite number for {}", net.continuous[c].name))
                    })?;
                    slice.continuous[c] = Some(x);
                }
            }
        }
        slices.push(slice);
    }
    Ok(slices)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::builders::manoeuvring_target;

    #[test]
    fn a_sampled_sequence_reads_back_and_bad_cells_are_located() {
        let net = manoeuvring_target();
        let text = "Mode,Measured\ncruise,0.5\n,1.25\nbrake,\n";
        let slices = parse(&net, text.as_bytes(), "s.csv").unwrap();
        assert_eq!(slices.len(), 3);
        assert_eq!(slices[0], HybridSlice { discrete: vec![Some(0)], continuous: vec![None, None, Some(0.5)] });
        assert_eq!(slices[1].discrete, vec![None]);
        assert_eq!(slices[2].continuous[2], None);
        for (bad, want) in [
            ("Mode,Speed\n", "s.csv:1: \"Speed\" is not a variable"),
            ("Mode,Mode\n", "s.csv:1: Mode appears twice"),
            ("Mode\nfly\n", "s.csv:2: \"fly\" is not a state of Mode"),
            ("Measured\n1\nNaN\n", "s.csv:3: \"NaN\" is not a finite number for Measured"),
            ("Mode,Measured\ncruise\n", "s.csv:2: 1 fields, the header has 2"),
            ("", "s.csv:1: empty file"),
        ] {
            let err = parse(&net, bad.as_bytes(), "s.csv").unwrap_err().to_string();
            assert!(err.contains(want), "expected {want:?} in {err:?}");
        }
    }
}

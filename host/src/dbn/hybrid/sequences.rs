//! Observed sequences of a hybrid 2TBN as CSV (RFC 4180, through the `csv` crate), the shape
//! `bel sample` writes: a header of variable names (discrete or continuous, any subset, any
//! order), optionally `true:NAME` columns holding a hidden variable's sampled truth (read
//! apart from the evidence, to score a tracker against) and a `sequence` column that splits
//! several sequences (keyed in order of first appearance, as the discrete reader does); then
//! one row per slice. A discrete cell is a state name, a continuous cell a finite number, an
//! empty cell unobserved. Errors give the file and line. The input is read up to
//! [`limits::INPUT_BYTES`].

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use super::model::{HybridDbn, HybridSlice};
use crate::dbn::sequences::csv_problem;
use crate::runtime::{Result, invalid, limits};

/// One sequence: the evidence per slice, and the truth the file gives (`None` where it gives
/// none; every entry `None` without `true:` columns).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HybridSequence {
    pub evidence: Vec<HybridSlice>,
    pub truth: Vec<HybridSlice>,
}

impl HybridSequence {
    /// Whether any cell of truth was given.
    pub fn has_truth(&self) -> bool {
        self.truth.iter().any(|t| t.discrete.iter().any(Option::is_some) || t.continuous.iter().any(Option::is_some))
    }
}

/// A column: a discrete variable or a continuous one, as evidence or as truth, or the key.
#[derive(Clone, Copy, PartialEq)]
enum Column {
    Discrete(usize, bool),
    Continuous(usize, bool),
    Sequence,
}

/// Reads every sequence of `path`.
pub fn read(net: &HybridDbn, path: &Path) -> Result<Vec<HybridSequence>> {
    parse(net, crate::pgm::io::source::open(path)?, &crate::pgm::io::source::display_name(path))
}

/// Reads every sequence from `reader`; `source` names it in errors. Errors on a file without
/// rows.
pub fn parse(net: &HybridDbn, reader: impl Read, source: &str) -> Result<Vec<HybridSequence>> {
    let mut csv = csv::ReaderBuilder::new().has_headers(true).trim(csv::Trim::All).from_reader(reader);
    let bad = |line: u64, what: String| invalid(format!("{source}:{line}: {what}"));
    let header = csv.headers().map_err(|e| bad(1, csv_problem(&e)))?.clone();
    if header.is_empty() || header.iter().all(str::is_empty) {
        return Err(bad(1, "empty file, expected a header of variable names".into()));
    }
    let mut columns = Vec::with_capacity(header.len());
    for name in header.iter() {
        let (var, truth) = match name.strip_prefix("true:") {
            Some(var) => (var, true),
            None => (name, false),
        };
        let column = match (net.evidence_index(var), net.continuous_index(var)) {
            _ if name == "sequence" => Column::Sequence,
            (Some(v), _) => Column::Discrete(v, truth),
            (None, Some(c)) => Column::Continuous(c, truth),
            (None, None) => return Err(bad(1, format!("{var:?} is not a variable of {}", net.discrete.name))),
        };
        if columns.contains(&column) {
            return Err(bad(1, format!("{name} appears twice")));
        }
        columns.push(column);
    }
    let (nd, nc) = (net.evidence_cardinalities().len(), net.continuous.len());
    let empty = HybridSlice { discrete: vec![None; nd], continuous: vec![None; nc] };
    let mut sequences: Vec<HybridSequence> = Vec::new();
    let mut index: HashMap<String, usize> = HashMap::new();
    let mut rows = 0usize;
    for (i, record) in csv.records().enumerate() {
        let line = i as u64 + 2;
        let record = record.map_err(|e| bad(line, csv_problem(&e)))?;
        rows += 1;
        limits::STEPS.check_usize(rows, "a hybrid sequence file")?;
        let (mut slice, mut truth) = (empty.clone(), empty.clone());
        let mut key = String::new();
        for (cell, column) in record.iter().zip(&columns) {
            if cell.is_empty() {
                continue;
            }
            match *column {
                Column::Sequence => key = cell.to_string(),
                Column::Discrete(v, is_truth) => {
                    let (name, states, _) = net.evidence_entry(v);
                    let s = states
                        .iter()
                        .position(|s| s == cell)
                        .ok_or_else(|| bad(line, format!("{cell:?} is not a state of {name}")))?;
                    if is_truth { &mut truth } else { &mut slice }.discrete[v] = Some(s);
                }
                Column::Continuous(c, is_truth) => {
                    let x: f64 = cell.parse().ok().filter(|x: &f64| x.is_finite()).ok_or_else(|| {
                        bad(line, format!("{cell:?} is not a finite number for {}", net.continuous[c].name))
                    })?;
                    if is_truth { &mut truth } else { &mut slice }.continuous[c] = Some(x);
                }
            }
        }
        let next = index.len();
        let at = *index.entry(key).or_insert(next);
        if at == sequences.len() {
            sequences.push(HybridSequence::default());
        }
        sequences[at].evidence.push(slice);
        sequences[at].truth.push(truth);
    }
    if sequences.is_empty() {
        return Err(bad(2, "no rows, expected one per slice".into()));
    }
    Ok(sequences)
}

/// Slices from dense arrays, the shape the C ABI and Python hand in: `discrete` holds `steps x`
/// the discrete evidence entries' state indices row by row (the 2TBN's variables, then the
/// softmax sensors; -1 unobserved), `continuous` `steps x` the
/// continuous variables' values (NaN unobserved). Errors name the step and the variable: a
/// state out of range, an infinite value, arrays of the wrong length.
pub fn from_arrays(net: &HybridDbn, steps: usize, discrete: &[i64], continuous: &[f64]) -> Result<Vec<HybridSlice>> {
    let cards = net.evidence_cardinalities();
    let (nd, nc) = (cards.len(), net.continuous.len());
    limits::STEPS.check_usize(steps, "a hybrid sequence")?;
    let need = |per: usize| steps.checked_mul(per).ok_or_else(|| invalid(format!("{steps} steps overflow")));
    if discrete.len() != need(nd)? || continuous.len() != need(nc)? {
        return Err(invalid(format!(
            "{steps} steps of {} need {} discrete and {} continuous entries; got {} and {}",
            net.discrete.name,
            need(nd)?,
            need(nc)?,
            discrete.len(),
            continuous.len()
        )));
    }
    (0..steps)
        .map(|t| {
            let states = discrete[t * nd..(t + 1) * nd]
                .iter()
                .enumerate()
                .map(|(v, &s)| match s {
                    -1 => Ok(None),
                    s if s >= 0 && (s as u64) < cards[v] as u64 => Ok(Some(s as usize)),
                    s => Err(invalid(format!(
                        "step {t}: state {s} of {} is out of range (it has {} states; -1 is unobserved)",
                        net.evidence_entry(v).0,
                        cards[v]
                    ))),
                })
                .collect::<Result<_>>()?;
            let values = continuous[t * nc..(t + 1) * nc]
                .iter()
                .enumerate()
                .map(|(c, &x)| match x {
                    x if x.is_nan() => Ok(None),
                    x if x.is_finite() => Ok(Some(x)),
                    x => Err(invalid(format!("step {t}: {x} is not a finite value for {}", net.continuous[c].name))),
                })
                .collect::<Result<_>>()?;
            Ok(HybridSlice { discrete: states, continuous: values })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::builders::manoeuvring_target;

    #[test]
    fn a_sampled_sequence_reads_back_and_bad_cells_are_located() {
        let net = manoeuvring_target();
        let text = "Mode,Measured\ncruise,0.5\n,1.25\nbrake,\n";
        let sequences = parse(&net, text.as_bytes(), "s.csv").unwrap();
        assert_eq!(sequences.len(), 1);
        assert!(!sequences[0].has_truth());
        let slices = &sequences[0].evidence;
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
            ("Mode\n", "s.csv:2: no rows"),
            ("true:Speed\n", "s.csv:1: \"Speed\" is not a variable"),
            ("true:Mode,Mode,true:Mode\n", "s.csv:1: true:Mode appears twice"),
            ("true:Mode\nfly\n", "s.csv:2: \"fly\" is not a state of Mode"),
        ] {
            let err = parse(&net, bad.as_bytes(), "s.csv").unwrap_err().to_string();
            assert!(err.contains(want), "expected {want:?} in {err:?}");
        }
    }

    /// Dense arrays give the slices the CSV gives; bad entries name the step and variable.
    #[test]
    fn arrays_read_as_the_csv_does() {
        let net = manoeuvring_target();
        let text = "Mode,Measured\ncruise,0.5\n,1.25\nbrake,\n";
        let csv = parse(&net, text.as_bytes(), "s.csv").unwrap().remove(0).evidence;
        let nan = f64::NAN;
        let arrays = from_arrays(&net, 3, &[0, -1, 2], &[nan, nan, 0.5, nan, nan, 1.25, nan, nan, nan]).unwrap();
        assert_eq!(arrays, csv);
        for (d, c, want) in [
            (vec![3i64], vec![nan; 3], "step 0: state 3 of Mode is out of range"),
            (vec![-2], vec![nan; 3], "step 0: state -2 of Mode"),
            (vec![0], vec![nan, f64::INFINITY, nan], "step 0: inf is not a finite value for Position"),
            (vec![0, 1], vec![nan; 3], "need 1 discrete and 3 continuous entries; got 2 and 3"),
        ] {
            let err = from_arrays(&net, 1, &d, &c).unwrap_err().to_string();
            assert!(err.contains(want), "expected {want:?} in {err:?}");
        }
    }

    /// Truth columns are read apart from the evidence; a `sequence` column splits the rows
    /// into sequences in order of first appearance.
    #[test]
    fn truth_columns_and_several_sequences() {
        let net = manoeuvring_target();
        let text = "sequence,Measured,true:Mode,true:Position\nb,0.5,brake,0.4\na,1.0,cruise,\nb,0.7,brake,0.6\n";
        let sequences = parse(&net, text.as_bytes(), "s.csv").unwrap();
        assert_eq!(sequences.len(), 2);
        let (b, a) = (&sequences[0], &sequences[1]);
        assert_eq!(b.evidence.len(), 2);
        assert_eq!(a.evidence.len(), 1);
        assert!(b.has_truth());
        assert_eq!(b.evidence[1], HybridSlice { discrete: vec![None], continuous: vec![None, None, Some(0.7)] });
        assert_eq!(b.truth[1], HybridSlice { discrete: vec![Some(2)], continuous: vec![None, Some(0.6), None] });
        assert_eq!(a.truth[0].continuous, vec![None; 3]);
    }
}

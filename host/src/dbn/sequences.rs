//! Observation sequences as CSV (RFC 4180, through the `csv` crate): a header of variable names
//! (any subset of a slice's variables, plus an optional `sequence` column that splits several
//! sequences), then one row per slice; a cell is a state name, or a state index when no state
//! has that name; an empty cell is a missing value. Cells may be quoted.
//!
//! [`SequenceReader`] hands the rows out one at a time, so a tracker can stream a file of
//! millions of rows in constant memory; [`read_sequences`] collects them per sequence for the
//! jobs that need them all at once (EM, batches).

use std::io::Read;
use std::path::Path;

use super::model::Dbn;
use crate::runtime::{Result, invalid};

/// One slice's observations: a state or `None` per variable of the slice.
pub type Slice = Vec<Option<usize>>;

/// A streaming reader of the format above; errors name the source and the line.
pub struct SequenceReader<'a, R: Read> {
    dbn: &'a Dbn,
    source: String,
    records: csv::StringRecordsIntoIter<R>,
    /// The variable of each column, `None` for the `sequence` column.
    columns: Vec<Option<usize>>,
}

impl<'a> SequenceReader<'a, Box<dyn Read>> {
    /// Opens `path` (`-`: standard input), reading at most [`crate::runtime::limits::INPUT_BYTES`] bytes of it (an endless device is
    /// cut off there), and reads its header.
    pub fn open(dbn: &'a Dbn, path: &Path) -> Result<Self> {
        let reader: Box<dyn Read> = crate::pgm::io::source::open(path)?;
        SequenceReader::new(dbn, reader, &crate::pgm::io::source::display_name(path))
    }
}

impl<'a, R: Read> SequenceReader<'a, R> {
    /// Reads the header from `reader`; `source` names it in errors.
    pub fn new(dbn: &'a Dbn, reader: R, source: &str) -> Result<Self> {
        let mut csv = csv::ReaderBuilder::new().has_headers(true).trim(csv::Trim::All).from_reader(reader);
        let bad = |line: u64, what: String| invalid(format!("{source}:{line}: {what}"));
        let header = csv.headers().map_err(|e| bad(1, csv_problem(&e)))?.clone();
        if header.is_empty() || header.iter().all(str::is_empty) {
            return Err(bad(1, "empty file, expected a header of variable names".into()));
        }
        let mut columns: Vec<Option<usize>> = Vec::new();
        for name in header.iter() {
            if name == "sequence" && !columns.contains(&None) {
                columns.push(None);
                continue;
            }
            let v = dbn
                .variable_index(name)
                .ok_or_else(|| bad(1, format!("{name:?} is not a variable of {}", dbn.name)))?;
            if columns.contains(&Some(v)) {
                return Err(bad(1, format!("{name} appears twice")));
            }
            columns.push(Some(v));
        }
        Ok(SequenceReader { dbn, source: source.to_string(), records: csv.into_records(), columns })
    }

    /// Whether the header has a `sequence` column (the rows may then belong to several).
    pub fn has_sequence_column(&self) -> bool {
        self.columns.contains(&None)
    }

    /// The next row as its `sequence` key (empty without that column) and its slice; `None`
    /// at the end of the input.
    pub fn next_row(&mut self) -> Result<Option<(String, Slice)>> {
        let Some(record) = self.records.next() else { return Ok(None) };
        let line = |r: &csv::StringRecord| r.position().map_or(0, csv::Position::line);
        let record = record.map_err(|e| {
            let at = e.position().map_or(0, csv::Position::line);
            invalid(format!("{}:{at}: {}", self.source, csv_problem(&e)))
        })?;
        let bad = |what: String| invalid(format!("{}:{}: {what}", self.source, line(&record)));
        let mut obs = vec![None; self.dbn.variables.len()];
        let mut key = String::new();
        for (cell, column) in record.iter().zip(&self.columns) {
            match column {
                None => key = cell.to_string(),
                Some(_) if cell.is_empty() => {}
                &Some(v) => {
                    let states = &self.dbn.variables[v].states;
                    let s = states
                        .iter()
                        .position(|s| s == cell)
                        .or_else(|| cell.parse::<usize>().ok().filter(|&s| s < states.len()))
                        .ok_or_else(|| {
                            bad(format!(
                                "{cell:?} is not a state of {} ({})",
                                self.dbn.variables[v].name,
                                states.join(", ")
                            ))
                        })?;
                    obs[v] = Some(s);
                }
            }
        }
        Ok(Some((key, obs)))
    }
}

impl<R: Read> Iterator for SequenceReader<'_, R> {
    type Item = Result<(String, Slice)>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_row().transpose()
    }
}

/// What the `csv` crate found wrong, in words (its own display carries the position twice).
pub(crate) fn csv_problem(e: &csv::Error) -> String {
    match e.kind() {
        csv::ErrorKind::UnequalLengths { expected_len, len, .. } => {
            format!("{len} fields, the header has {expected_len}")
        }
        csv::ErrorKind::Utf8 { .. } => "not UTF-8 text".to_string(),
        csv::ErrorKind::Io(io) => io.to_string(),
        _ => e.to_string(),
    }
}

/// Every sequence of a reader, keyed by the `sequence` column in order of first appearance
/// (one sequence without it). Errors on a file with no rows.
pub fn collect_sequences<R: Read>(reader: SequenceReader<'_, R>) -> Result<Vec<Vec<Slice>>> {
    let source = reader.source.clone();
    // Sequence id -> index in first-seen order; a map, so that many sequences stay linear.
    let mut index: std::collections::HashMap<String, usize> = std::collections::HashMap::new();
    let mut seqs: Vec<Vec<Slice>> = Vec::new();
    for row in reader {
        let (key, obs) = row?;
        let next = seqs.len();
        let at = *index.entry(key).or_insert(next);
        if at == next {
            seqs.push(Vec::new());
        }
        seqs[at].push(obs);
    }
    if seqs.is_empty() {
        return Err(invalid(format!("{source}:2: no rows after the header")));
    }
    Ok(seqs)
}

/// [`collect_sequences`] of the file at `path`.
pub fn read_sequences(dbn: &Dbn, path: &Path) -> Result<Vec<Vec<Slice>>> {
    collect_sequences(SequenceReader::open(dbn, path)?)
}

/// [`collect_sequences`] of CSV text; `source` names it in errors.
pub fn parse_sequences(dbn: &Dbn, text: &str, source: &str) -> Result<Vec<Vec<Slice>>> {
    collect_sequences(SequenceReader::new(dbn, text.as_bytes(), source)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbn::model::tests::umbrella;

    #[test]
    fn reads_quoted_cells_indices_missing_values_and_several_sequences() {
        let dbn = umbrella();
        let names: Vec<&str> = dbn.variables.iter().map(|v| v.name.as_str()).collect();
        let observed = dbn.variables.iter().position(|v| v.observed).unwrap();
        let name = names[observed];
        let state = &dbn.variables[observed].states[1];
        let text = format!("sequence,\"{name}\"\n\"a\",\"{state}\"\n\nb,0\na,\n");
        let seqs = parse_sequences(&dbn, &text, "t.csv").unwrap();
        assert_eq!(seqs.len(), 2);
        assert_eq!(seqs[0].len(), 2);
        assert_eq!(seqs[0][0][observed], Some(1));
        assert_eq!(seqs[0][1][observed], None);
        assert_eq!(seqs[1][0][observed], Some(0));
    }

    #[test]
    fn errors_name_the_line_and_the_fault() {
        let dbn = umbrella();
        let observed = dbn.variables.iter().position(|v| v.observed).unwrap();
        let name = &dbn.variables[observed].name;
        for (text, says) in [
            (String::new(), "t.csv:1: empty file".to_string()),
            ("nope\nx\n".into(), "t.csv:1: \"nope\" is not a variable".into()),
            (format!("{name},{name}\n"), "appears twice".into()),
            (format!("{name}\n0\n9\n"), "t.csv:3: \"9\" is not a state".into()),
            (format!("{name}\n0\n0,1\n"), "t.csv:3: 2 fields, the header has 1".into()),
            (format!("{name}\n"), "no rows after the header".into()),
        ] {
            let err = parse_sequences(&dbn, &text, "t.csv").unwrap_err().to_string();
            assert!(err.contains(&says), "{text:?}: {err}");
        }
    }
}

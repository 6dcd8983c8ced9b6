//! Evidence cases by name, the form `bel infer` and the batch APIs take them in: `NAME=VALUE`
//! pairs sorted against a network's [`Vocabulary`] into discrete states (by name or index),
//! soft evidence and continuous values, and the evidence CSV (`--evidence-file`, RFC 4180 through
//! the `csv` crate) read one case at a time so that memory stays flat however many there are.

use std::io::Read;
use std::path::Path;

use crate::pgm::AugmentedClg;
use crate::pgm::{BayesNet, ClgNet};
use crate::runtime::{Result, invalid};

/// One evidence case by name.
#[derive(Clone, Debug, Default)]
pub struct Case {
    pub hard: Vec<(String, String)>,
    pub soft: Vec<(String, Vec<f64>)>,
    pub continuous: Vec<(String, f64)>,
}

impl Case {
    pub fn hard_refs(&self) -> Vec<(&str, &str)> {
        self.hard.iter().map(|(v, s)| (v.as_str(), s.as_str())).collect()
    }

    pub fn soft_refs(&self) -> Vec<(&str, Vec<f64>)> {
        self.soft.iter().map(|(v, l)| (v.as_str(), l.clone())).collect()
    }

    /// Adds `other`'s evidence to this case's (a file's case on top of the command line's).
    pub fn extend(&mut self, other: &Case) {
        self.hard.extend(other.hard.iter().cloned());
        self.soft.extend(other.soft.iter().cloned());
        self.continuous.extend(other.continuous.iter().cloned());
    }
}

/// What evidence may name: each discrete variable (softmax nodes included) with its states,
/// and the continuous variables (nonlinear nodes included).
pub struct Vocabulary {
    discrete: Vec<(String, Vec<String>)>,
    continuous: Vec<String>,
}

impl Vocabulary {
    pub fn of_discrete(net: &BayesNet) -> Vocabulary {
        let discrete = net.variables.iter().map(|v| (v.name.clone(), v.states.clone())).collect();
        Vocabulary { discrete, continuous: Vec::new() }
    }

    pub fn of_clg(net: &ClgNet) -> Vocabulary {
        let mut v = Vocabulary::of_discrete(&net.discrete);
        v.continuous = net.continuous.iter().map(|c| c.name.clone()).collect();
        v
    }

    pub fn of_augmented(net: &AugmentedClg) -> Vocabulary {
        let mut v = Vocabulary::of_clg(&net.clg);
        v.discrete.extend(net.softmax.iter().map(|s| (s.name.clone(), s.states.clone())));
        v.continuous = (0..net.continuous_len()).map(|j| net.continuous_name(j).to_string()).collect();
        v
    }

    pub fn states(&self, name: &str) -> Option<&[String]> {
        self.discrete.iter().find(|(n, _)| n == name).map(|(_, s)| s.as_slice())
    }

    pub fn is_continuous(&self, name: &str) -> bool {
        self.continuous.iter().any(|c| c == name)
    }

    /// A discrete value as the variable's state name: the name itself, or the state with that
    /// index when no state is called so. Unknown variables and states are left to the
    /// library's errors.
    fn state_name(&self, name: &str, value: &str) -> String {
        if let Some(states) = self.states(name)
            && !states.iter().any(|s| s == value)
            && let Ok(i) = value.parse::<usize>()
            && i < states.len()
        {
            return states[i].clone();
        }
        value.to_string()
    }

    /// Sorts `NAME=VALUE` pairs into discrete states and continuous values.
    pub fn case(&self, items: Vec<(String, String)>) -> Result<Case> {
        let mut case = Case::default();
        for (name, value) in items {
            if self.is_continuous(&name) {
                let x = value.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| {
                    invalid(format!("evidence {name}={value}: {name} is continuous and {value:?} is not a number"))
                })?;
                case.continuous.push((name, x));
            } else {
                let state = self.state_name(&name, &value);
                case.hard.push((name, state));
            }
        }
        Ok(case)
    }
}

/// The cases of a CSV file (RFC 4180, through the `csv` crate), each with its line number,
/// read one at a time: the header must name variables of the network, each state must be
/// one of its variable's (by name or index), an empty cell is unobserved.
pub struct CaseReader<'a, R: Read> {
    file: String,
    names: &'a Vocabulary,
    header: Vec<String>,
    records: csv::StringRecordsIntoIter<R>,
}

impl<'a> CaseReader<'a, Box<dyn Read>> {
    /// The cases of the file at `path`, read through the input cap ([`crate::runtime::limits::INPUT_BYTES`]).
    pub fn open(path: &Path, names: &'a Vocabulary) -> Result<Self> {
        let file = super::source::display_name(path);
        let reader: Box<dyn Read> = super::source::open(path)?;
        CaseReader::new(reader, &file, names)
    }
}

impl<'a, R: Read> CaseReader<'a, R> {
    /// The cases of `reader`; `file` names it in errors.
    pub fn new(reader: R, file: &str, names: &'a Vocabulary) -> Result<Self> {
        let file = file.to_string();
        let mut csv = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(reader);
        let header: Vec<String> =
            csv.headers().map_err(|e| invalid(format!("{file}:1: {e}")))?.iter().map(str::to_string).collect();
        if header.iter().all(String::is_empty) {
            return Err(invalid(format!("{file}: empty; expected a header of variable names")));
        }
        for (i, name) in header.iter().enumerate() {
            if names.states(name).is_none() && !names.is_continuous(name) {
                return Err(invalid(format!("{file}:1: unknown column {name:?}: the network has no variable {name}")));
            }
            if header[..i].contains(name) {
                return Err(invalid(format!("{file}:1: column {name:?} appears twice")));
            }
        }
        Ok(CaseReader { file, names, header, records: csv.into_records() })
    }
}

impl<R: Read> Iterator for CaseReader<'_, R> {
    type Item = Result<(u64, Case)>;

    fn next(&mut self) -> Option<Self::Item> {
        let record = self.records.next()?;
        Some((|| {
            let record = record.map_err(|e| {
                let line = e.position().map_or(0, csv::Position::line);
                let what = match e.kind() {
                    csv::ErrorKind::UnequalLengths { expected_len, len, .. } => {
                        format!("{len} cells, but the header has {expected_len} columns")
                    }
                    _ => e.to_string(),
                };
                invalid(format!("{}:{line}: {what}", self.file))
            })?;
            let line = record.position().map_or(0, csv::Position::line);
            let items: Vec<(String, String)> = self
                .header
                .iter()
                .zip(record.iter())
                .filter(|(_, v)| !v.is_empty())
                .map(|(n, v)| (n.clone(), v.to_string()))
                .collect();
            let case = self.names.case(items).map_err(|e| invalid(format!("{}:{line}: {}", self.file, e.detail())))?;
            for (name, state) in &case.hard {
                let states = self.names.states(name).unwrap_or_default();
                if !states.contains(state) {
                    return Err(invalid(format!(
                        "{}:{line}: {name} has no state {state} (states: {})",
                        self.file,
                        states.join(", ")
                    )));
                }
            }
            Ok((line, case))
        })())
    }
}

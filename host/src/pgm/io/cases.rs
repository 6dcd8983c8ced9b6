//! Evidence cases by name ([`ClgEvidence`]), the form `bel infer` and the batch APIs take them
//! in: `NAME=VALUE` pairs sorted against a network's [`Vocabulary`] into discrete states (by name or index),
//! soft evidence and continuous values, and the evidence CSV (`--evidence-file`, RFC 4180 through
//! the `csv` crate) read one case at a time so that memory stays flat however many there are.

use std::io::Read;
use std::path::Path;

use crate::pgm::model::Model;
use crate::pgm::{AugmentedClg, BayesNet, ClgEvidence, ClgNet};
use crate::runtime::{Result, invalid};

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

    /// The names evidence on `model` may use; a Markov network's variables and states are
    /// its indices.
    pub fn of_model(model: &Model) -> Vocabulary {
        match model {
            Model::Discrete(net) => Vocabulary::of_discrete(net),
            Model::Markov(net) => Vocabulary::of_discrete(&net.index_names()),
            Model::Clg(net) => Vocabulary::of_clg(net),
            Model::Augmented(net) => Vocabulary::of_augmented(net),
        }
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
    pub fn case(&self, items: Vec<(String, String)>) -> Result<ClgEvidence> {
        let mut case = ClgEvidence::default();
        for (name, value) in items {
            if self.is_continuous(&name) {
                let x = value.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| {
                    invalid(format!("evidence {name}={value}: {name} is continuous and {value:?} is not a number"))
                })?;
                case.continuous.push((name, x));
            } else {
                let state = self.state_name(&name, &value);
                case.discrete.push((name, state));
            }
        }
        Ok(case)
    }

    /// The case of a command line: hard evidence as `NAME=VALUE` pairs separated by commas
    /// (`A=a,B=1.3`) and soft evidence as one weight per state (`A=0.2:0.8,B=1:0:0`).
    pub fn parse(&self, hard: Option<&str>, soft: Option<&str>) -> Result<ClgEvidence> {
        let mut case = match hard {
            Some(spec) => self.case(pairs(spec)?)?,
            None => ClgEvidence::default(),
        };
        if let Some(spec) = soft {
            case.soft = pairs(spec)?
                .into_iter()
                .map(|(name, weights)| {
                    let w = weights.split(':').map(|x| x.trim().parse::<f64>()).collect::<std::result::Result<_, _>>();
                    w.map(|w| (name.clone(), w)).map_err(|_| {
                        invalid(format!(
                            "soft evidence {name}={weights}: expected weights separated by ':', e.g. 0.2:0.8"
                        ))
                    })
                })
                .collect::<Result<_>>()?;
        }
        Ok(case)
    }
}

/// `NAME=VALUE` items separated by commas, trimmed; empty items are skipped.
pub fn pairs(spec: &str) -> Result<Vec<(String, String)>> {
    spec.split(',')
        .map(str::trim)
        .filter(|item| !item.is_empty())
        .map(|item| match item.split_once('=') {
            Some((name, value)) if !name.trim().is_empty() && !value.trim().is_empty() => {
                Ok((name.trim().to_string(), value.trim().to_string()))
            }
            _ => Err(invalid(format!("expected NAME=VALUE, got {item:?}"))),
        })
        .collect()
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
    type Item = Result<(u64, ClgEvidence)>;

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
            for (name, state) in &case.discrete {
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

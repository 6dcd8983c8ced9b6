//! 2TBNs as JSON, bel's own format, read and written.
//!
//! ```json
//! {
//!  "name": "umbrella",
//!  "description": "optional, kept by the writer and ignored by inference",
//!  "variables": [
//!   {
//!    "name": "Rain",
//!    "states": ["no", "yes"],
//!    "observed": false,
//!    "prior": { "parents": [], "table": [0.5, 0.5] },
//!    "transition": { "previous": ["Rain"], "current": [], "table": [0.7, 0.3, 0.3, 0.7] }
//!   },
//!   {
//!    "name": "Umbrella",
//!    "states": ["no", "yes"],
//!    "observed": true,
//!    "prior": { "parents": ["Rain"], "table": [0.8, 0.2, 0.1, 0.9] },
//!    "transition": { "previous": [], "current": ["Rain"], "table": [0.8, 0.2, 0.1, 0.9] }
//!   }
//!  ]
//! }
//! ```
//!
//! - `variables` lists one slice's variables; the order of the list is the order of
//!   [`Dbn::variables`] and of every observation vector. Names are unique; `states` has at
//!   least one state, all distinct. `observed` (default `false`) marks a sensor.
//! - `prior` is the variable's CPT in slice 0: `parents` are variables of the same slice.
//! - `transition` is its CPT in every later slice: `previous` are variables of slice `t - 1`
//!   (a variable may name itself: a persistence arc), `current` variables of slice `t`.
//! - `table` is a flat list of probabilities, row-major over `(previous.., current.., child)`
//!   (for `prior`: `(parents.., child)`) with the **first parent slowest and the child's own
//!   state fastest**, so every run of `len(states)` numbers is one distribution; each must sum
//!   to 1 within 1e-6. Each slice's graph of same-slice parents must be acyclic.
//! - Any other key is an error, so that a misspelt key does not pass unnoticed.
//!
//! The writer emits this shape with numbers in shortest round-trip form, so writing and
//! reading back gives an equal network.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::model::{Dbn, SliceVar, TemporalCpt};
use crate::runtime::{Result, invalid};

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileDbn {
    name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    description: Option<String>,
    variables: Vec<FileVar>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileVar {
    name: String,
    states: Vec<String>,
    #[serde(default)]
    observed: bool,
    prior: FilePrior,
    transition: FileTransition,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FilePrior {
    parents: Vec<String>,
    table: Vec<f64>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileTransition {
    previous: Vec<String>,
    current: Vec<String>,
    table: Vec<f64>,
}

/// Reads a 2TBN from a JSON file; errors name the file.
pub fn read(path: &Path) -> Result<Dbn> {
    let text = crate::pgm::io::source::read_text(path)?;
    parse(&text, &path.display().to_string())
}

/// Parses a 2TBN from JSON text; `source` (a file name) starts every error message.
pub fn parse(text: &str, source: &str) -> Result<Dbn> {
    let file: FileDbn = serde_json::from_str(text).map_err(|e| invalid(format!("{source}: {e}")))?;
    let names: Vec<&str> = file.variables.iter().map(|v| v.name.as_str()).collect();
    let index = |of: &str, list: &str, name: &str| {
        names
            .iter()
            .position(|n| *n == name)
            .ok_or_else(|| invalid(format!("{source}: {list} of {of} names {name}, which is not a variable")))
    };
    let mut variables = Vec::with_capacity(names.len());
    let mut prior = Vec::with_capacity(names.len());
    let mut transition = Vec::with_capacity(names.len());
    for v in &file.variables {
        variables.push(SliceVar { name: v.name.clone(), states: v.states.clone(), observed: v.observed });
        let parents = v.prior.parents.iter().map(|p| index(&v.name, "prior.parents", p)).collect::<Result<Vec<_>>>()?;
        prior.push(TemporalCpt { previous: Vec::new(), current: parents, table: v.prior.table.clone() });
        let t = &v.transition;
        let previous = t.previous.iter().map(|p| index(&v.name, "transition.previous", p)).collect::<Result<_>>()?;
        let current = t.current.iter().map(|p| index(&v.name, "transition.current", p)).collect::<Result<_>>()?;
        transition.push(TemporalCpt { previous, current, table: t.table.clone() });
    }
    let dbn = Dbn { name: file.name, variables, prior, transition };
    dbn.validate().map_err(|e| invalid(format!("{source}: {}", e.detail())))?;
    Ok(dbn)
}

/// The network as JSON in the format above; `description` is written when given. Errors on a
/// network that fails [`Dbn::validate`].
pub fn write(dbn: &Dbn, description: Option<&str>) -> Result<String> {
    dbn.validate()?;
    let name = |v: &usize| dbn.variables[*v].name.clone();
    let variables = dbn
        .variables
        .iter()
        .enumerate()
        .map(|(v, var)| FileVar {
            name: var.name.clone(),
            states: var.states.clone(),
            observed: var.observed,
            prior: FilePrior {
                parents: dbn.prior[v].current.iter().map(name).collect(),
                table: dbn.prior[v].table.clone(),
            },
            transition: FileTransition {
                previous: dbn.transition[v].previous.iter().map(name).collect(),
                current: dbn.transition[v].current.iter().map(name).collect(),
                table: dbn.transition[v].table.clone(),
            },
        })
        .collect();
    let file = FileDbn { name: dbn.name.clone(), description: description.map(str::to_string), variables };
    serde_json::to_string_pretty(&file).map_err(|e| invalid(format!("writing DBN {}: {e}", dbn.name)))
}

#[cfg(test)]
mod tests {
    use super::*;

    const UMBRELLA: &str = r#"{
 "name": "umbrella",
 "variables": [
  { "name": "Rain", "states": ["no", "yes"],
    "prior": { "parents": [], "table": [0.5, 0.5] },
    "transition": { "previous": ["Rain"], "current": [], "table": [0.7, 0.3, 0.3, 0.7] } },
  { "name": "Umbrella", "states": ["no", "yes"], "observed": true,
    "prior": { "parents": ["Rain"], "table": [0.8, 0.2, 0.1, 0.9] },
    "transition": { "previous": [], "current": ["Rain"], "table": [0.8, 0.2, 0.1, 0.9] } }
 ]
}"#;

    #[test]
    fn the_documented_example_reads_as_the_umbrella_network() {
        let d = parse(UMBRELLA, "umbrella.json").unwrap();
        assert_eq!(d.variables.len(), 2);
        assert!(d.variables[1].observed && !d.variables[0].observed);
        assert_eq!(d.transition[0].previous, vec![0]);
        assert_eq!(d.transition[1].current, vec![0]);
        assert_eq!(d.prior[1].table, vec![0.8, 0.2, 0.1, 0.9]);
    }

    #[test]
    fn write_then_read_gives_an_equal_network() {
        for d in [
            parse(UMBRELLA, "u").unwrap(),
            crate::dbn::builders::bat(3).unwrap(),
            crate::dbn::builders::water(5).unwrap(),
        ] {
            let text = write(&d, Some("round trip")).unwrap();
            assert_eq!(parse(&text, "rt.json").unwrap(), d);
        }
    }

    #[test]
    fn errors_name_the_file_and_the_problem() {
        let cases = [
            (
                UMBRELLA.replace("\"previous\": [\"Rain\"]", "\"previous\": [\"Snow\"]"),
                "transition.previous of Rain names Snow",
            ),
            (
                UMBRELLA.replace("[0.7, 0.3, 0.3, 0.7]", "[0.7, 0.3, 0.3]"),
                "transition CPT of Rain has 3 entries, expected 4",
            ),
            (UMBRELLA.replace("\"observed\"", "\"observd\""), "unknown field `observd`"),
            (UMBRELLA.replace("[0.5, 0.5]", "[0.5, 0.6]"), "prior CPT of Rain has a row"),
            (
                UMBRELLA.replace(
                    "\"parents\": [], \"table\": [0.5, 0.5]",
                    "\"parents\": [\"Umbrella\"], \"table\": [0.5, 0.5, 0.5, 0.5]",
                ),
                "cycle through",
            ),
            ("{".to_string(), "EOF"),
        ];
        for (text, want) in cases {
            let err = parse(&text, "bad.json").unwrap_err().to_string();
            assert!(err.contains("bad.json: ") && err.contains(want), "expected {want:?} in {err:?}");
        }
        let missing = read(Path::new("/nonexistent/dbn.json")).unwrap_err().to_string();
        assert!(missing.contains("/nonexistent/dbn.json"), "{missing}");
    }
}

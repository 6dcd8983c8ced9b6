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
//!
//! **Hybrid 2TBNs** ([`HybridDbn`], [`parse_hybrid`], [`write_hybrid`]) are the same file with a
//! `continuous` section of conditional linear-Gaussian variables:
//!
//! ```json
//!  "continuous": [
//!   {
//!    "name": "Velocity",
//!    "observed": false,
//!    "prior": { "discrete": [], "current": [],
//!               "table": [ { "intercept": 0, "coefficients": [], "variance": 1 } ] },
//!    "transition": { "discrete": ["Mode"], "previous": ["Velocity"], "current": [],
//!                    "table": [ { "intercept": 0, "coefficients": [1], "variance": 0.01 },
//!                               { "intercept": 0.5, "coefficients": [1], "variance": 0.01 } ] }
//!   }
//!  ]
//! ```
//!
//! - `discrete` are discrete variables of the same slice; `table` has one regression per joint
//!   state of them, the first slowest. `previous` are continuous variables of slice `t - 1`
//!   (the prior has none, and may leave the key out), `current` of slice `t`; `coefficients`
//!   run over `previous` then `current`. Variances are variances, not standard deviations.
//! - A regression may add a nonlinear term `f`, an expression (the language of
//!   [`crate::pgm::model::expression`]) over the parents, a previous-slice parent named
//!   `prev_NAME`: `{ "intercept": 0, "variance": 0.01, "f": "0.5 * exp(-2 / prev_Temp)" }`
//!   (`coefficients` may then be left out, all 0). The filters take it through quadrature
//!   (statistical linearisation); the unrolled CLG network cannot hold it.
//! - An optional `softmax` section lists discrete sensors of continuous variables
//!   ([`super::hybrid::SoftmaxSensor`]): `P(S = k | x) = exp(w_k · x + b_k) / Σ_j exp(w_j · x +
//!   b_j)` over `continuous` parents of the same slice, with one `table` row per joint state
//!   of its `discrete` parents (the first slowest; the key may be left out when there are
//!   none), each row's `weights` one list per state over the continuous parents and `bias`
//!   one number per state. A sensor is a leaf with the same CPD in every slice; its readings
//!   are columns of the observation CSV like any discrete variable's.
//!
//!   ```json
//!   "softmax": [
//!    { "name": "HighSwitch", "states": ["off", "on"], "continuous": ["Level"],
//!      "table": [ { "weights": [[0], [5]], "bias": [0, -45] } ] }
//!   ]
//!   ```
//! - A plain DBN file is a hybrid file without continuous variables or softmax sensors;
//!   [`parse`] refuses a file that has some, so that a hybrid model is never silently read as
//!   its discrete part.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::hybrid::{ContinuousVar, GaussianCpd, HybridDbn, SoftmaxSensor};
use super::model::{Dbn, SliceVar, TemporalCpt};
use crate::pgm::model::augmented::Softmax;
use crate::pgm::model::clg::LinearGaussian;
use crate::pgm::model::expression::Expr;
use crate::runtime::{Result, invalid};

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileDbn {
    name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    description: Option<String>,
    variables: Vec<FileVar>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    continuous: Vec<FileContinuous>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    softmax: Vec<FileSoftmax>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileSoftmax {
    name: String,
    states: Vec<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    discrete: Vec<String>,
    continuous: Vec<String>,
    table: Vec<FileSoftmaxRow>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileSoftmaxRow {
    /// Per state, one weight per continuous parent.
    weights: Vec<Vec<f64>>,
    bias: Vec<f64>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileContinuous {
    name: String,
    #[serde(default)]
    observed: bool,
    prior: FileGaussian,
    transition: FileGaussian,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileGaussian {
    discrete: Vec<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    previous: Vec<String>,
    current: Vec<String>,
    table: Vec<FileRegression>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileRegression {
    intercept: f64,
    /// May be left out (all 0) when `f` is given.
    #[serde(default)]
    coefficients: Vec<f64>,
    variance: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    f: Option<String>,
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

/// Parses a 2TBN from JSON text; `source` (a file name) starts every error message. A file
/// with continuous variables is an error (read it with [`parse_hybrid`]).
pub fn parse(text: &str, source: &str) -> Result<Dbn> {
    let file: FileDbn = serde_json::from_str(text).map_err(|e| invalid(format!("{source}: {e}")))?;
    if let Some(c) = file.continuous.first() {
        return Err(invalid(format!(
            "{source}: continuous variable {} makes this a hybrid DBN: read it as one",
            c.name
        )));
    }
    if let Some(s) = file.softmax.first() {
        return Err(invalid(format!("{source}: softmax sensor {} makes this a hybrid DBN: read it as one", s.name)));
    }
    discrete_part(&file, source)
}

/// The discrete 2TBN of a parsed file, validated.
fn discrete_part(file: &FileDbn, source: &str) -> Result<Dbn> {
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
    let dbn = Dbn { name: file.name.clone(), variables, prior, transition };
    dbn.validate().map_err(|e| invalid(format!("{source}: {}", e.detail())))?;
    Ok(dbn)
}

/// Reads a hybrid 2TBN (the format above with its `continuous` section); errors name the file.
pub fn read_hybrid(path: &Path) -> Result<HybridDbn> {
    let text = crate::pgm::io::source::read_text(path)?;
    parse_hybrid(&text, &path.display().to_string())
}

/// Parses a hybrid 2TBN; errors start with `source` and name the variable, the key and the
/// problem.
pub fn parse_hybrid(text: &str, source: &str) -> Result<HybridDbn> {
    let file: FileDbn = serde_json::from_str(text).map_err(|e| invalid(format!("{source}: {e}")))?;
    let discrete = discrete_part(&file, source)?;
    let continuous_names: Vec<&str> = file.continuous.iter().map(|c| c.name.as_str()).collect();
    let mut continuous = Vec::with_capacity(file.continuous.len());
    for c in &file.continuous {
        let cpd = |key: &str, g: &FileGaussian| -> Result<GaussianCpd> {
            let named = |list: &str, names: &[String], find: &dyn Fn(&str) -> Option<usize>, kind: &str| {
                resolve(names, find, |n| {
                    format!("{source}: {key}.{list} of {} names {n}, which is not a {kind} variable", c.name)
                })
            };
            let in_continuous = |n: &str| continuous_names.iter().position(|m| *m == n);
            let in_discrete = |n: &str| discrete.variable_index(n);
            let previous = named("previous", &g.previous, &in_continuous, "continuous")?;
            let current = named("current", &g.current, &in_continuous, "continuous")?;
            // The nonlinear terms' parents: `prev_NAME` for the previous slice's.
            let parents: Vec<String> =
                g.previous.iter().map(|n| format!("prev_{n}")).chain(g.current.iter().cloned()).collect();
            let mut nonlinear = Vec::with_capacity(g.table.len());
            for (r, row) in g.table.iter().enumerate() {
                nonlinear.push(
                    row.f
                        .as_deref()
                        .map(|f| {
                            Expr::parse(f, &parents).map_err(|e| {
                                invalid(format!("{source}: {key}.table[{r}].f of {}: {}", c.name, e.detail()))
                            })
                        })
                        .transpose()?,
                );
            }
            if nonlinear.iter().all(Option::is_none) {
                nonlinear.clear();
            }
            Ok(GaussianCpd {
                discrete: named("discrete", &g.discrete, &in_discrete, "discrete")?,
                previous,
                current,
                table: g
                    .table
                    .iter()
                    .map(|r| LinearGaussian {
                        intercept: r.intercept,
                        coefficients: if r.f.is_some() && r.coefficients.is_empty() {
                            vec![0.0; parents.len()]
                        } else {
                            r.coefficients.clone()
                        },
                        variance: r.variance,
                    })
                    .collect(),
                nonlinear,
            })
        };
        continuous.push(ContinuousVar {
            name: c.name.clone(),
            observed: c.observed,
            prior: cpd("prior", &c.prior)?,
            transition: cpd("transition", &c.transition)?,
        });
    }
    let mut softmax = Vec::with_capacity(file.softmax.len());
    for f in &file.softmax {
        let named = |list: &str, names: &[String], find: &dyn Fn(&str) -> Option<usize>, kind: &str| {
            resolve(names, find, |n| {
                format!("{source}: softmax sensor {}: {list} names {n}, which is not a {kind} variable", f.name)
            })
        };
        let table = f
            .table
            .iter()
            .enumerate()
            .map(|(r, row)| {
                if row.weights.len() != f.states.len() {
                    return Err(invalid(format!(
                        "{source}: softmax sensor {}: table[{r}].weights has {} lists for {} states",
                        f.name,
                        row.weights.len(),
                        f.states.len()
                    )));
                }
                if let Some(k) = row.weights.iter().position(|w| w.len() != f.continuous.len()) {
                    return Err(invalid(format!(
                        "{source}: softmax sensor {}: table[{r}].weights[{k}] has {} weights for {} continuous parents",
                        f.name,
                        row.weights[k].len(),
                        f.continuous.len()
                    )));
                }
                Ok(Softmax { weights: row.weights.concat(), bias: row.bias.clone() })
            })
            .collect::<Result<_>>()?;
        softmax.push(SoftmaxSensor {
            name: f.name.clone(),
            states: f.states.clone(),
            discrete: named("discrete", &f.discrete, &|n| discrete.variable_index(n), "discrete")?,
            continuous: named(
                "continuous",
                &f.continuous,
                &|n| continuous_names.iter().position(|m| *m == n),
                "continuous",
            )?,
            table,
        });
    }
    let net = HybridDbn { discrete, continuous, softmax };
    net.validate().map_err(|e| invalid(format!("{source}: {}", e.detail())))?;
    Ok(net)
}

/// The positions `find` gives `names`; a name it does not find is the error `unknown(name)`.
fn resolve(
    names: &[String],
    find: &dyn Fn(&str) -> Option<usize>,
    unknown: impl Fn(&str) -> String,
) -> Result<Vec<usize>> {
    names.iter().map(|n| find(n).ok_or_else(|| invalid(unknown(n)))).collect()
}

/// A hybrid 2TBN as JSON in the format above. Errors on a network that fails
/// [`HybridDbn::validate`].
pub fn write_hybrid(net: &HybridDbn, description: Option<&str>) -> Result<String> {
    net.validate()?;
    let mut file = file_of(&net.discrete, description);
    let dname = |v: &usize| net.discrete.variables[*v].name.clone();
    let cname = |v: &usize| net.continuous[*v].name.clone();
    let gaussian = |g: &GaussianCpd| FileGaussian {
        discrete: g.discrete.iter().map(dname).collect(),
        previous: g.previous.iter().map(cname).collect(),
        current: g.current.iter().map(cname).collect(),
        table: g
            .table
            .iter()
            .enumerate()
            .map(|(r, lg)| FileRegression {
                intercept: lg.intercept,
                coefficients: lg.coefficients.clone(),
                variance: lg.variance,
                f: g.nonlinear_term(r).map(|f| f.text().to_string()),
            })
            .collect(),
    };
    file.continuous = net
        .continuous
        .iter()
        .map(|c| FileContinuous {
            name: c.name.clone(),
            observed: c.observed,
            prior: gaussian(&c.prior),
            transition: gaussian(&c.transition),
        })
        .collect();
    file.softmax = net
        .softmax
        .iter()
        .map(|s| FileSoftmax {
            name: s.name.clone(),
            states: s.states.clone(),
            discrete: s.discrete.iter().map(dname).collect(),
            continuous: s.continuous.iter().map(cname).collect(),
            table: s
                .table
                .iter()
                .map(|row| FileSoftmaxRow {
                    weights: (0..s.states.len())
                        .map(|k| row.weights[k * s.continuous.len()..(k + 1) * s.continuous.len()].to_vec())
                        .collect(),
                    bias: row.bias.clone(),
                })
                .collect(),
        })
        .collect();
    serde_json::to_string_pretty(&file).map_err(|e| invalid(format!("writing DBN {}: {e}", net.discrete.name)))
}

/// The network as JSON in the format above; `description` is written when given. Errors on a
/// network that fails [`Dbn::validate`].
pub fn write(dbn: &Dbn, description: Option<&str>) -> Result<String> {
    dbn.validate()?;
    let file = file_of(dbn, description);
    serde_json::to_string_pretty(&file).map_err(|e| invalid(format!("writing DBN {}: {e}", dbn.name)))
}

/// The file form of a validated discrete 2TBN.
fn file_of(dbn: &Dbn, description: Option<&str>) -> FileDbn {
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
    FileDbn {
        name: dbn.name.clone(),
        description: description.map(str::to_string),
        variables,
        continuous: Vec::new(),
        softmax: Vec::new(),
    }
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

    fn bundled(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bayesian-networks/dbn").join(name)
    }

    #[test]
    fn the_bundled_hybrid_models_are_the_builders_and_round_trip() {
        assert_eq!(read_hybrid(&bundled("two_tanks.json")).unwrap(), crate::dbn::builders::two_tanks());
        assert_eq!(read_hybrid(&bundled("delayed_fault.json")).unwrap(), crate::dbn::builders::delayed_fault(3));
        let switch = read_hybrid(&bundled("float_switch.json")).unwrap();
        assert_eq!(switch, crate::dbn::builders::float_switch());
        assert_eq!(parse_hybrid(&write_hybrid(&switch, None).unwrap(), "rt.json").unwrap(), switch);
        let net = read_hybrid(&bundled("manoeuvring_target.json")).unwrap();
        assert_eq!(net, crate::dbn::builders::manoeuvring_target());
        let text = write_hybrid(&net, Some("round trip")).unwrap();
        assert_eq!(parse_hybrid(&text, "rt.json").unwrap(), net);
        // A plain DBN reads as a hybrid one without continuous variables, and a hybrid file is
        // never read as its discrete part.
        let plain = parse_hybrid(UMBRELLA, "u.json").unwrap();
        assert!(plain.continuous.is_empty() && plain.discrete == parse(UMBRELLA, "u.json").unwrap());
        let err = parse(&text, "h.json").unwrap_err().to_string();
        assert!(err.contains("h.json: continuous variable Velocity makes this a hybrid DBN"), "{err}");
    }

    /// A nonlinear term reads (coefficients left out read as 0), writes and reads back equal;
    /// sampling sees it.
    #[test]
    fn nonlinear_terms_round_trip() {
        let text = std::fs::read_to_string(bundled("manoeuvring_target.json")).unwrap();
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        let row = &mut v["continuous"][1]["transition"]["table"][0];
        row["f"] = "0.1 * prev_Velocity^2".into();
        row.as_object_mut().unwrap().remove("coefficients");
        let net = parse_hybrid(&v.to_string(), "nl.json").unwrap();
        let cpd = &net.continuous[1].transition;
        assert_eq!(cpd.table[0].coefficients, vec![0.0, 0.0]);
        assert_eq!(cpd.nonlinear_term(0).unwrap().text(), "0.1 * prev_Velocity^2");
        let again = parse_hybrid(&write_hybrid(&net, None).unwrap(), "rt.json").unwrap();
        assert_eq!(again, net);
        assert!(net.sample(1, 3).is_ok());
    }

    #[test]
    fn hybrid_errors_name_the_file_the_variable_the_key_and_the_problem() {
        let text = std::fs::read_to_string(bundled("manoeuvring_target.json")).unwrap();
        let good: serde_json::Value = serde_json::from_str(&text).unwrap();
        type Edit = fn(&mut serde_json::Value);
        let cases: [(Edit, &str); 5] = [
            (
                |v| v["continuous"][1]["transition"]["previous"][1] = "Speed".into(),
                "transition.previous of Position names Speed, which is not a continuous variable",
            ),
            (
                |v| v["continuous"][0]["transition"]["discrete"][0] = "Gear".into(),
                "transition.discrete of Velocity names Gear",
            ),
            (
                |v| v["continuous"][2]["prior"]["table"][0]["variance"] = (-0.25).into(),
                "Measured: prior: regression 0: variance -0.25",
            ),
            (|v| v["continuous"][0]["prior"]["table"][0]["intercpt"] = 0.0.into(), "unknown field `intercpt`"),
            (
                |v| v["continuous"][1]["transition"]["table"][0]["f"] = "prev_Speed^2".into(),
                "transition.table[0].f of Position: expression \"prev_Speed^2\"",
            ),
        ];
        for (edit, want) in cases {
            let mut broken = good.clone();
            edit(&mut broken);
            let err = parse_hybrid(&broken.to_string(), "bad.json").unwrap_err().to_string();
            assert!(err.contains("bad.json: ") && err.contains(want), "expected {want:?} in {err:?}");
        }
    }

    /// A softmax sensor's section: each broken key is an error naming the sensor and the key,
    /// and a plain DBN reader refuses a file with one.
    #[test]
    fn softmax_sensor_errors_name_the_sensor_and_the_key() {
        let text = std::fs::read_to_string(bundled("float_switch.json")).unwrap();
        let good: serde_json::Value = serde_json::from_str(&text).unwrap();
        type Edit = fn(&mut serde_json::Value);
        let cases: [(Edit, &str); 7] = [
            (
                |v| v["softmax"][0]["continuous"][0] = "Depth".into(),
                "softmax sensor HighSwitch: continuous names Depth",
            ),
            (|v| v["softmax"][0]["discrete"] = serde_json::json!(["Pump"]), "HighSwitch: discrete names Pump"),
            (|v| v["softmax"][0]["table"][0]["weights"] = serde_json::json!([[0]]), "weights has 1 lists for 2 states"),
            (
                |v| v["softmax"][0]["table"][0]["weights"][1] = serde_json::json!([3, 1]),
                "weights[1] has 2 weights for 1",
            ),
            (|v| v["softmax"][0]["table"][0]["bias"] = serde_json::json!([0]), "row 0 has 2 weights and 1 biases"),
            (|v| v["softmax"][0]["name"] = "Level".into(), "softmax sensor Level: the name is taken"),
            (|v| v["softmax"][0]["discrete"] = serde_json::json!(["Leak"]), "1 rows for 2 discrete parent states"),
        ];
        for (edit, want) in cases {
            let mut broken = good.clone();
            edit(&mut broken);
            let err = parse_hybrid(&broken.to_string(), "bad.json").unwrap_err().to_string();
            assert!(err.contains("bad.json: ") && err.contains(want), "expected {want:?} in {err:?}");
        }
        let mut sensors_only = good.clone();
        sensors_only.as_object_mut().unwrap().remove("continuous");
        sensors_only["softmax"][0]["continuous"] = serde_json::json!([]);
        sensors_only["softmax"][0]["table"][0]["weights"] = serde_json::json!([[], []]);
        let err = parse(&sensors_only.to_string(), "s.json").unwrap_err().to_string();
        assert!(err.contains("s.json: softmax sensor HighSwitch makes this a hybrid DBN"), "{err}");
    }
}

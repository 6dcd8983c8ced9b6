//! File formats of networks, evidence and answers, read into [`crate::pgm::model`]'s types
//! and written from them ([`write_model`]: BIF, XMLBIF, Hugin `.net`, UAI and bel's JSON);
//! readers cap their input by [`crate::runtime::limits`] and name the file and line in errors.

pub mod answer;
pub mod bif;
pub mod cases;
pub mod dsc;
pub mod hugin;
pub mod json;
pub mod source;
mod tokens;
pub mod uai;
pub mod xdsl;
pub mod xmlbif;

use std::path::Path;

use crate::pgm::model::Model;
use crate::runtime::{Result, invalid};

/// The network formats [`read_model`] tells apart by extension.
pub const MODEL_FORMATS: &str =
    ".bif, .xml, .xmlbif, .bifxml, .xdsl, .dsc, .net, .uai, .json (each optionally followed by .gz)";

/// Reads a network of any supported format, chosen by its extension, as the narrowest
/// [`Model`] that holds it (a Hugin or JSON file without continuous nodes is discrete).
pub fn read_model(path: &Path) -> Result<Model> {
    if source::is_stdin(path) {
        return parse_model(&source::read_text(path)?, "standard input");
    }
    let name = path.display().to_string();
    let ext = source::format_extension(path).ok_or_else(|| {
        invalid(format!("{name}: no extension to tell the network format by; supported: {MODEL_FORMATS}"))
    })?;
    Ok(match ext.as_str() {
        "bif" => Model::Discrete(bif::read(path)?),
        "xml" | "xmlbif" | "bifxml" => Model::Discrete(xmlbif::read(path)?),
        "xdsl" => Model::Discrete(xdsl::read(path)?),
        "dsc" => Model::Discrete(dsc::read(path)?),
        "net" => Model::from_clg(hugin::parse(&source::read_text(path)?, &name)?),
        "json" => Model::from_augmented(json::parse_augmented(&source::read_text(path)?, &name)?),
        "uai" => Model::Markov(uai::read_model(path)?),
        other => return Err(invalid(format!("{name}: unknown network format .{other}; supported: {MODEL_FORMATS}"))),
    })
}

/// A model from its text, the format told by how the text starts (standard input has no
/// extension): `{` bel's JSON, `<` with `<smile` XDSL else XMLBIF, `network` BIF, `belief` DSC, `net` Hugin,
/// `BAYES` or `MARKOV` UAI, after any blank and comment lines (`//`, `%`, `#`).
pub fn parse_model(text: &str, name: &str) -> Result<Model> {
    let start = text
        .lines()
        .map(str::trim_start)
        .find(|l| !(l.is_empty() || l.starts_with("//") || l.starts_with('%') || l.starts_with('#')))
        .unwrap_or("");
    let word = start.split(|c: char| c.is_whitespace() || c == '{').next().unwrap_or("");
    Ok(match word {
        _ if start.starts_with('{') => Model::from_augmented(json::parse_augmented(text, name)?),
        _ if start.starts_with('<') && text.contains("<smile") => Model::Discrete(xdsl::parse(text, name)?),
        _ if start.starts_with('<') => Model::Discrete(xmlbif::parse(text, name)?),
        "network" => Model::Discrete(bif::parse(text, name)?),
        "belief" => Model::Discrete(dsc::parse(text, name)?),
        "net" => Model::from_clg(hugin::parse(text, name)?),
        "BAYES" | "MARKOV" => Model::Markov(uai::parse_model(text, name)?),
        _ => {
            return Err(invalid(format!(
                "{name}: cannot tell the network format from its start {:?}; supported: {MODEL_FORMATS}",
                start.chars().take(20).collect::<String>()
            )));
        }
    })
}

/// The formats [`write_model`] writes, by extension.
pub const WRITE_FORMATS: &str = ".bif, .xml (.xmlbif, .bifxml), .dsc, .net, .uai, .json";

/// `model` as the text of the format `path`'s extension names: BIF and XMLBIF hold discrete
/// networks, Hugin `.net` discrete and CLG ones, UAI discrete ones (`BAYES`) and Markov
/// networks (`MARKOV`), bel's JSON discrete, CLG and augmented ones. Errors on an extension
/// that is not one of [`WRITE_FORMATS`] (`.gz` included: the writers write plain text) and on
/// a model the format cannot hold, saying which formats can.
pub fn write_model(model: &Model, path: &Path) -> Result<String> {
    let name = path.display().to_string();
    let is_gz = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("gz"));
    let ext = source::format_extension(path)
        .filter(|_| !is_gz)
        .ok_or_else(|| invalid(format!("{name}: name the output format by its extension, one of {WRITE_FORMATS}")))?;
    let (kind, can) = match model {
        Model::Discrete(_) => ("a discrete network", WRITE_FORMATS),
        Model::Clg(_) => ("a CLG network", ".net, .json"),
        Model::Augmented(_) => ("a network with softmax or nonlinear nodes", ".json"),
        Model::Markov(_) => ("a Markov network", ".uai"),
    };
    let refuse = || invalid(format!("{name}: {kind} cannot be written as .{ext}; it can be written as {can}"));
    match (ext.as_str(), model) {
        ("bif", Model::Discrete(net)) => bif::write(net),
        ("xml" | "xmlbif" | "bifxml", Model::Discrete(net)) => xmlbif::write(net),
        ("dsc", Model::Discrete(net)) => dsc::write(net),
        ("net", Model::Discrete(net)) => hugin::write(&crate::pgm::model::clg::ClgNet {
            name: net.name.clone(),
            discrete: net.clone(),
            continuous: Vec::new(),
        }),
        ("net", Model::Clg(net)) => hugin::write(net),
        ("uai", Model::Discrete(net)) => uai::write_bayes(net),
        ("uai", Model::Markov(net)) => uai::write_markov(net),
        ("json", Model::Discrete(net)) => json::bayes_net_to_json(net),
        ("json", Model::Clg(net)) => json::write(net),
        ("json", Model::Augmented(net)) => json::write_augmented(net),
        ("bif" | "xml" | "xmlbif" | "bifxml" | "dsc" | "net" | "uai" | "json", _) => Err(refuse()),
        (other, _) => Err(invalid(format!("{name}: unknown network format .{other}; written: {WRITE_FORMATS}"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pgm::model::network::BayesNet;

    fn data(rel: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data").join(rel)
    }

    use crate::pgm::io::bif::bundled::NETWORKS;

    /// Every bundled BIF network written in each format and read back is the same network,
    /// to the bit (numbers are written in their shortest round-trip form).
    #[test]
    fn discrete_networks_round_trip_through_every_format() {
        for name in NETWORKS {
            let Model::Discrete(net) = read_model(&data(&format!("bayesian-networks/{name}.bif"))).unwrap() else {
                panic!("{name} is discrete")
            };
            let back: [(&str, BayesNet); 5] = [
                ("bif", bif::parse(&bif::write(&net).unwrap(), name).unwrap()),
                (
                    "dsc",
                    dsc::parse(&write_model(&Model::Discrete(net.clone()), Path::new("n.dsc")).unwrap(), name).unwrap(),
                ),
                ("xml", xmlbif::parse(&xmlbif::write(&net).unwrap(), name).unwrap()),
                (
                    "json",
                    json::bayes_net_from_json(
                        &write_model(&Model::Discrete(net.clone()), Path::new("n.json")).unwrap(),
                        name,
                    )
                    .unwrap(),
                ),
                (
                    "net",
                    hugin::parse(&write_model(&Model::Discrete(net.clone()), Path::new("n.net")).unwrap(), name)
                        .unwrap()
                        .discrete,
                ),
            ];
            for (format, b) in back {
                assert!(b.variables == net.variables && b.cpts == net.cpts, "{name} through .{format}");
            }
            // UAI has no names; its factors are the CPTs over (parents, child).
            let uai = uai::parse_model(&uai::write_bayes(&net).unwrap(), name).unwrap();
            assert_eq!(uai.cards, net.cardinalities());
            for (f, cpt) in uai.factors.iter().zip(&net.cpts) {
                let scope: Vec<usize> = cpt.parents.iter().copied().chain([cpt.child]).collect();
                assert_eq!(f.vars(), scope.as_slice(), "{name}");
                for (a, b) in f.values().iter().zip(&cpt.table) {
                    assert!((a - b).abs() <= 1e-15 * b.abs(), "{name}: {a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn clg_networks_round_trip_through_hugin_and_json() {
        for name in ["incinerator", "healthcare", "sangiovese"] {
            let path = data(&format!("bayesian-networks/clg/{name}.json"));
            let Model::Clg(net) = read_model(&path).unwrap() else { panic!("{name} is a CLG network") };
            let text = write_model(&Model::Clg(net.clone()), Path::new("n.net")).unwrap();
            let back = hugin::parse(&text, name).unwrap();
            assert!(
                back.discrete.variables == net.discrete.variables && back.discrete.cpts == net.discrete.cpts,
                "{name}"
            );
            assert!(back.continuous == net.continuous, "{name}:\n{text}");
            let json_back =
                json::parse(&write_model(&Model::Clg(net.clone()), Path::new("n.json")).unwrap(), name).unwrap();
            assert!(json_back.continuous == net.continuous, "{name} through JSON");
        }
    }

    #[test]
    fn markov_networks_round_trip_through_uai() {
        let net = uai::read_model(&data("uai2014/Grids_12.uai")).unwrap();
        let back =
            uai::parse_model(&write_model(&Model::Markov(net.clone()), Path::new("g.uai")).unwrap(), "g").unwrap();
        assert_eq!(back.cards, net.cards);
        for (a, b) in back.factors.iter().zip(&net.factors) {
            assert_eq!(a.vars(), b.vars());
            for (x, y) in a.log_values().iter().zip(b.log_values()) {
                assert!((x - y).abs() <= 1e-12 * y.abs().max(1.0), "{x} vs {y}");
            }
        }
    }

    #[test]
    fn a_format_that_cannot_hold_the_model_is_refused_by_name() {
        let markov = Model::Markov(uai::read_model(&data("uai2014/Grids_12.uai")).unwrap());
        let e = write_model(&markov, Path::new("g.bif")).unwrap_err().to_string();
        assert!(e.contains("Markov network cannot be written as .bif") && e.contains(".uai"), "{e}");
        let crop = Model::Augmented(crate::pgm::crop());
        assert!(write_model(&crop, Path::new("c.net")).unwrap_err().to_string().contains("softmax"));
        assert!(write_model(&crop, Path::new("c.json")).is_ok());
        let asia = read_model(&data("bayesian-networks/asia.bif")).unwrap();
        for bad in ["a.bif.gz", "a.txt", "a"] {
            assert!(write_model(&asia, Path::new(bad)).is_err(), "{bad}");
        }
        // A node name Hugin cannot hold.
        let Model::Discrete(mut net) = asia else { unreachable!() };
        net.variables[0].name = "two words".into();
        let e = hugin::write(&crate::pgm::ClgNet { name: "x".into(), discrete: net.clone(), continuous: vec![] });
        assert!(e.unwrap_err().to_string().contains("identifiers"));
        // XMLBIF escapes what XML cannot hold as it is.
        net.variables[0].name = "a<b & \"c\"".into();
        assert_eq!(xmlbif::parse(&xmlbif::write(&net).unwrap(), "x").unwrap().variables[0].name, "a<b & \"c\"");
    }
}

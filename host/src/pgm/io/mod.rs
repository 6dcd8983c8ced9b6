//! File formats of networks, evidence and answers, read (and, for BIF and bel's JSON,
//! written) into [`crate::pgm::model`]'s types; readers cap their input by
//! [`crate::runtime::limits`] and name the file and line in errors.

pub mod answer;
pub mod bif;
pub mod cases;
pub mod hugin;
pub mod json;
pub mod source;
mod tokens;
pub mod uai;
pub mod xmlbif;

use std::path::Path;

use crate::pgm::model::Model;
use crate::runtime::{Result, invalid};

/// The network formats [`read_model`] tells apart by extension.
pub const MODEL_FORMATS: &str = ".bif, .xml, .xmlbif, .bifxml, .net, .uai, .json (each optionally followed by .gz)";

/// Reads a network of any supported format, chosen by its extension, as the narrowest
/// [`Model`] that holds it (a Hugin or JSON file without continuous nodes is discrete).
pub fn read_model(path: &Path) -> Result<Model> {
    let name = path.display().to_string();
    let ext = source::format_extension(path).ok_or_else(|| {
        invalid(format!("{name}: no extension to tell the network format by; supported: {MODEL_FORMATS}"))
    })?;
    Ok(match ext.as_str() {
        "bif" => Model::Discrete(bif::read(path)?),
        "xml" | "xmlbif" | "bifxml" => Model::Discrete(xmlbif::read(path)?),
        "net" => Model::from_clg(hugin::parse(&source::read_text(path)?, &name)?),
        "json" => Model::from_augmented(json::parse_augmented(&source::read_text(path)?, &name)?),
        "uai" => Model::Markov(uai::read_model(path)?),
        other => return Err(invalid(format!("{name}: unknown network format .{other}; supported: {MODEL_FORMATS}"))),
    })
}

//! `bel convert IN OUT`: a network from any format bel reads into any format that can hold it,
//! chosen by OUT's extension (`bel::pgm::io::write_model`).

use std::path::PathBuf;

use clap::Args;

use super::track::create;
use super::{CliError, CliResult, io_error};

#[derive(Args, Debug)]
pub struct ConvertArgs {
    /// The network to read: BIF, XMLBIF, Hugin .net, UAI or bel's JSON (optionally .gz).
    pub input: PathBuf,
    /// Where to write it, the format named by the extension: .bif, .xml, .net, .uai or .json.
    pub output: PathBuf,
}

pub fn run(a: ConvertArgs) -> CliResult<()> {
    use std::io::Write;
    let model = bel::pgm::read_model(&a.input)?;
    // A format that cannot hold this network is the caller's choice of extension.
    let text = bel::pgm::io::write_model(&model, &a.output).map_err(|e| CliError::Usage(e.detail()))?;
    let mut f = create(&a.output)?;
    f.write_all(text.as_bytes()).map_err(io_error(&a.output))?;
    f.flush().map_err(io_error(&a.output))?;
    say!("wrote {}", a.output.display());
    Ok(())
}

//! Exact inference on a discrete Bayesian network, the job of `bel infer`:
//!
//! ```sh
//! cargo run --release --example infer                                  # asia, xray=yes
//! cargo run --release --example infer -- data/bayesian-networks/alarm.bif HR=HIGH
//! ```
//!
//! Reads the network (any format bel reads, by extension), compiles one query and prints
//! log P(evidence) and every variable's posterior marginal. `BEL_BACKEND` picks the backend.

use bel::pgm::{ClgEvidence, Method, Model, Options, Query, read_model};
use bel::runtime::invalid;

fn main() -> bel::Result<()> {
    let mut args = std::env::args().skip(1);
    let path =
        args.next().unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/data/bayesian-networks/asia.bif").into());
    let mut evidence = ClgEvidence::default();
    for a in args {
        let (var, state) = a.split_once('=').ok_or_else(|| invalid(format!("{a:?}: evidence is var=state")))?;
        evidence.discrete.push((var.into(), state.into()));
    }
    if evidence.discrete.is_empty() && path.ends_with("asia.bif") {
        evidence.discrete.push(("xray".into(), "yes".into()));
    }
    let model = read_model(path.as_ref())?;
    let Model::Discrete(net) = &model else {
        return Err(invalid(format!("{path}: this example prints discrete marginals; `bel infer` takes any network")));
    };
    let engine = bel::Engine::from_env()?;
    let answer = Query::new(&model, Method::Exact, Options::default())?.answer(&engine, &evidence)?;
    println!("{path} on {}, evidence {:?}", engine.describe(), evidence.discrete);
    println!("log P(evidence) = {:.6}", answer.log_prob_evidence);
    for (v, m) in net.variables.iter().zip(&answer.marginals) {
        let cells: Vec<String> = v.states.iter().zip(m).map(|(s, p)| format!("{s} {p:.4}")).collect();
        println!("  {}: {}", v.name, cells.join(", "));
    }
    Ok(())
}

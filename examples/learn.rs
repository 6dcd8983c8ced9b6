//! Parameter learning with missing values, the job of `bel sample` then `bel learn`: cases are
//! drawn from a bundled network, a share of the cells blanked, and the tables relearned by EM
//! from uniform ones; the learned network's log-likelihood of the data is compared with the
//! true network's, and the largest CPT error printed.
//!
//! ```sh
//! cargo run --release --example learn [-- NETWORK [CASES [MISSING]]]  # default asia 5000 0.3
//! ```

use bel::pgm::{
    AugmentedClg, ClgNet, Model, ParameterOptions, Start, data_log_likelihood, forward_samples, read_model,
};
use bel::runtime::invalid;

fn main() -> bel::Result<()> {
    let mut args = std::env::args().skip(1);
    let path =
        args.next().unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/data/bayesian-networks/asia.bif").into());
    let cases: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(5000);
    let missing: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(0.3);
    let Model::Discrete(truth) = read_model(path.as_ref())? else {
        return Err(invalid(format!("{path}: parameter learning takes a discrete Bayesian network")));
    };
    let sampler = AugmentedClg {
        clg: ClgNet { name: truth.name.clone(), discrete: truth.clone(), continuous: Vec::new() },
        softmax: Vec::new(),
        nonlinear: Vec::new(),
    };
    let seed = 7;
    let data: Vec<Vec<Option<usize>>> = forward_samples(&bel::Engine::cpu(), &sampler, cases, seed)?
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let row = d.discrete.iter().enumerate();
            row.map(|(c, &s)| (!bel::pgm::blanked(seed, missing, i as u64, c)).then_some(s)).collect()
        })
        .collect();
    let opts = ParameterOptions { start: Start::Uniform, ..ParameterOptions::default() };
    let learned = bel::pgm::learn_parameters(&truth, &data, &opts)?;
    let worst = learned
        .net
        .cpts
        .iter()
        .zip(&truth.cpts)
        .flat_map(|(a, b)| a.table.iter().zip(&b.table).map(|(x, y)| (x - y).abs()))
        .fold(0.0, f64::max);
    println!("{path}: {cases} cases, {:.0}% of cells missing", 100.0 * missing);
    println!(
        "  EM: {} iterations (converged: {}), {} incomplete cases",
        learned.iterations, learned.converged, learned.incomplete_cases
    );
    println!(
        "  log-likelihood of the data: learned {:.2}, true network {:.2}",
        learned.log_likelihoods.last().copied().unwrap_or(f64::NAN),
        data_log_likelihood(&truth, &data)?
    );
    println!("  largest CPT entry error {worst:.4}");
    Ok(())
}

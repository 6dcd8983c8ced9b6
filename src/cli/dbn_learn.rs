//! `bel learn DBN DATA --structure --out DIR`: a 2TBN's graphs and tables by structural EM
//! (`bel::dbn::structure`) over the variables of DBN, whose own graphs are the truth the
//! learned ones are measured against.

use bel_host::dbn::Dbn;
use bel_host::dbn::em::log_likelihood;
use bel_host::dbn::sequences::{Slice, read_sequences};
use bel_host::dbn::structure::{Graphs, SliceRows, learn_dbn_structure};

use super::track::{LearnArgs, write};
use super::{CliError, CliResult, network_data};

/// Writes learned.json (bel's DBN JSON), learned.dot (the two-slice graph, the prior's arcs
/// in slice 0 and the transition's into slice 1, against DBN's) and metrics.json (scores,
/// log-likelihoods, seconds and the structural Hamming distances of both graphs).
pub fn run(a: &LearnArgs, truth: &Dbn, data: &[Vec<Slice>]) -> CliResult<()> {
    if a.hidden {
        return Err(CliError::Usage(
            "--hidden searches a Bayesian network; a DBN's structure is learned without hidden variables".into(),
        ));
    }
    if a.e_step != "exact" {
        return Err(CliError::Usage(format!(
            "--e-step {}: structural EM draws completions from the exact posterior",
            a.e_step
        )));
    }
    let opts = network_data::structure_options(a)?;
    let start = std::time::Instant::now();
    let learned = learn_dbn_structure(truth, data, &opts)?;
    let seconds = start.elapsed().as_secs_f64();
    let (got, want) = (Graphs::of(&learned.dbn), Graphs::of(truth));
    let (prior_shd, transition_shd) = got.hamming(&want);
    let true_ll = log_likelihood(truth, data)?;
    let test = a.test.as_ref().map(|path| read_sequences(truth, path)).transpose()?;
    let held_out =
        |dbn: &Dbn| test.as_ref().map(|t| log_likelihood(dbn, t).map_err(|e| held_out_error(&e, dbn))).transpose();
    // DBN's own graphs scored as the search scores, on the data when it is complete (the
    // E-step's completions are not kept).
    let true_score = SliceRows::complete(data).map(|rows| rows.score(&truth.cardinalities(), &want, &opts));
    let model_path = a.out.join("learned.json");
    let description = format!(
        "structure learned by structural EM ({}) from {} ({} sequences), log-likelihood {:.4}",
        a.score,
        a.data.display(),
        data.len(),
        learned.log_likelihood
    );
    write(&model_path, &bel_host::dbn::json::write(&learned.dbn, Some(&description))?)?;
    let dot_path = a.out.join("learned.dot");
    write(&dot_path, &network_data::compared_dot(&learned.dbn.unroll(2)?, &truth.unroll(2)?))?;
    let ((prior_arcs, transition_arcs), (true_prior_arcs, true_transition_arcs)) = (got.arcs(), want.arcs());
    let metrics = serde_json::json!({
        "sequences": data.len(),
        "slices": data.iter().map(Vec::len).sum::<usize>(),
        "missing_share": missing_share(data),
        "prior_arcs": prior_arcs,
        "transition_arcs": transition_arcs,
        "true_prior_arcs": true_prior_arcs,
        "true_transition_arcs": true_transition_arcs,
        "prior_structural_hamming_distance": prior_shd,
        "transition_structural_hamming_distance": transition_shd,
        "score": a.score,
        "score_value": learned.score,
        "true_score_value": true_score,
        "log_likelihood": learned.log_likelihood,
        "true_log_likelihood": true_ll,
        "test_slices": test.as_ref().map(|t| t.iter().map(Vec::len).sum::<usize>()),
        "held_out_log_likelihood": held_out(&learned.dbn)?,
        "true_held_out_log_likelihood": held_out(truth)?,
        "iterations": learned.iterations.len(),
        "seconds": seconds,
        "model": model_path.display().to_string(),
    });
    let metrics_path = network_data::write_metrics(&a.out, &metrics)?;
    say!(
        "learned {transition_arcs} transition arcs ({true_transition_arcs} in the given DBN, SHD {transition_shd}) and \
         {prior_arcs} prior arcs (SHD {prior_shd}) from {} sequences in {seconds:.2} s; wrote {}, {}, {}",
        data.len(),
        model_path.display(),
        dot_path.display(),
        metrics_path.display()
    );
    Ok(())
}

/// The share of the data's cells that are empty.
fn missing_share(data: &[Vec<Slice>]) -> f64 {
    let cells = data.iter().flatten().map(Vec::len).sum::<usize>();
    let missing = data.iter().flatten().flatten().filter(|x| x.is_none()).count();
    missing as f64 / cells.max(1) as f64
}

/// A held-out log-likelihood's failure, naming the model it was under.
fn held_out_error(e: &bel_host::runtime::BelError, dbn: &Dbn) -> CliError {
    CliError::Failed(format!("--test data under {}: {}", dbn.name, e.detail()))
}

//! `bel learn DBN DATA --structure --out DIR`: a 2TBN's graphs and tables by structural EM
//! (`bel::dbn::structure`) over the variables of DBN, whose own graphs are the truth the
//! learned ones are measured against.

use bel_host::dbn::em::log_likelihood;
use bel_host::dbn::hidden::discover_hidden_dbn;
use bel_host::dbn::sequences::{Slice, read_sequences};
use bel_host::dbn::structure::{Graphs, SliceRows, learn_dbn_structure};
use bel_host::dbn::{Dbn, TemporalCpt};

use super::track::{LearnArgs, write};
use super::{CliError, CliResult, network_data};

/// Writes learned.json (bel's DBN JSON), learned.dot and learned.svg/.png (the two-slice
/// graph, the prior's arcs in slice 0 and the transition's into slice 1, against DBN's) and
/// metrics.json (scores,
/// log-likelihoods, seconds and the structural Hamming distances of both graphs). With
/// `--hidden` the graphs are learned over the variables the data observes (a variable of DBN
/// that no slice gives a value is left out, as the hidden variable it is), then a hidden
/// variable is looked for ([`discover_hidden_dbn`]); the distances need the same variables,
/// so they are given only when none was left out.
pub fn run(a: &LearnArgs, truth: &Dbn, data: &[Vec<Slice>]) -> CliResult<()> {
    if a.e_step != "exact" {
        return Err(CliError::Usage(format!(
            "--e-step {}: structural EM draws completions from the exact posterior",
            a.e_step
        )));
    }
    let opts = network_data::structure_options(a)?;
    let kept: Vec<usize> = (0..truth.variables.len())
        .filter(|&v| !a.hidden || data.iter().flatten().any(|slice| slice[v].is_some()))
        .collect();
    let (template, observed) = (restricted(truth, &kept), columns(data, &kept, 0));
    let start = std::time::Instant::now();
    let learned = learn_dbn_structure(&template, &observed, &opts)?;
    let hidden = if a.hidden { discover_hidden_dbn(&learned.dbn, &observed, &opts)? } else { None };
    let seconds = start.elapsed().as_secs_f64();
    let model = hidden.as_ref().map_or(&learned.dbn, |h| &h.dbn);
    let model_ll = match &hidden {
        Some(h) => log_likelihood(&h.dbn, &columns(data, &kept, 1))?,
        None => learned.log_likelihood,
    };
    let (got, want) = (Graphs::of(&learned.dbn), Graphs::of(truth));
    let shd = (kept.len() == truth.variables.len()).then(|| got.hamming(&want));
    let true_ll = log_likelihood(truth, data)?;
    let test = a.test.as_ref().map(|path| read_sequences(truth, path)).transpose()?;
    // The learned model's slices: the kept variables, then an empty cell for a hidden one.
    let model_test = test.as_ref().map(|t| columns(t, &kept, model.variables.len() - kept.len()));
    let held_out = |dbn: &Dbn, t: &Option<Vec<Vec<Slice>>>| {
        t.as_ref().map(|t| log_likelihood(dbn, t).map_err(|e| held_out_error(&e, dbn))).transpose()
    };
    // DBN's own graphs scored as the search scores, on the data when it is complete (the
    // E-step's completions are not kept).
    let true_score = SliceRows::complete(data).map(|rows| rows.score(&truth.cardinalities(), &want, &opts));
    let model_path = a.out.join("learned.json");
    let description = format!(
        "structure learned by structural EM ({}) from {} ({} sequences), log-likelihood {:.4}{}",
        a.score,
        a.data.display(),
        data.len(),
        model_ll,
        if hidden.is_some() { ", then a hidden variable (Elidan et al.'s semi-cliques)" } else { "" }
    );
    write(&model_path, &bel_host::dbn::json::write(model, Some(&description))?)?;
    let dot_path = a.out.join("learned.dot");
    let (unrolled, true_unrolled) = (model.unroll(2)?, truth.unroll(2)?);
    write(&dot_path, &network_data::compared_dot(&unrolled, &true_unrolled))?;
    let ((prior_arcs, transition_arcs), (true_prior_arcs, true_transition_arcs)) = (got.arcs(), want.arcs());
    let metrics = serde_json::json!({
        "sequences": data.len(),
        "slices": data.iter().map(Vec::len).sum::<usize>(),
        "missing_share": missing_share(data),
        "prior_arcs": prior_arcs,
        "transition_arcs": transition_arcs,
        "true_prior_arcs": true_prior_arcs,
        "true_transition_arcs": true_transition_arcs,
        "prior_structural_hamming_distance": shd.map(|d| d.0),
        "transition_structural_hamming_distance": shd.map(|d| d.1),
        "score": a.score,
        "score_value": learned.score,
        "true_score_value": true_score,
        "log_likelihood": model_ll,
        "true_log_likelihood": true_ll,
        "test_slices": test.as_ref().map(|t| t.iter().map(Vec::len).sum::<usize>()),
        "held_out_log_likelihood": held_out(model, &model_test)?,
        "true_held_out_log_likelihood": held_out(truth, &test)?,
        "iterations": learned.iterations.len(),
        "seconds": seconds,
        "model": model_path.display().to_string(),
        "hidden_searched": a.hidden,
        "left_out": (0..truth.variables.len()).filter(|v| !kept.contains(v)).map(|v| truth.variables[v].name.clone()).collect::<Vec<_>>(),
        "hidden": hidden.as_ref().map(|h| {
            let v = h.dbn.variables.last().expect("the hidden variable is last");
            serde_json::json!({
                "name": v.name,
                "states": v.states.len(),
                "children": h.members.iter().map(|&m| h.dbn.variables[m].name.clone()).collect::<Vec<_>>(),
                "observed_bic_without": h.bic_without,
                "observed_bic_with": h.bic_with,
            })
        }),
    });
    let metrics_path = network_data::write_metrics(&a.out, &metrics)?;
    let (svg_path, png_path) = (a.out.join("learned.svg"), a.out.join("learned.png"));
    super::graph_picture::write_compared_graph(&svg_path, &png_path, &unrolled, &true_unrolled)?;
    let shd_of = |d: Option<usize>| d.map_or("-".to_string(), |d| d.to_string());
    let found = match (&hidden, a.hidden) {
        (Some(h), _) => format!(
            "; a hidden variable over {} ({} states) raises the BIC from {:.1} to {:.1}",
            h.members.iter().map(|&m| h.dbn.variables[m].name.as_str()).collect::<Vec<_>>().join(", "),
            h.dbn.variables.last().map_or(0, |v| v.states.len()),
            h.bic_without,
            h.bic_with
        ),
        (None, true) => "; no hidden variable raises the BIC".into(),
        (None, false) => String::new(),
    };
    say!(
        "learned {transition_arcs} transition arcs ({true_transition_arcs} in the given DBN, SHD {}) and \
         {prior_arcs} prior arcs (SHD {}) from {} sequences in {seconds:.2} s{found}; wrote {}, {}, {}",
        shd_of(shd.map(|d| d.1)),
        shd_of(shd.map(|d| d.0)),
        data.len(),
        model_path.display(),
        dot_path.display(),
        metrics_path.display()
    );
    Ok(())
}

/// `dbn`'s variables `kept` (in that order) with uniform, parentless tables: a template for
/// structure learning, which reads only the variables.
fn restricted(dbn: &Dbn, kept: &[usize]) -> Dbn {
    let uniform = |v: &usize| {
        let k = dbn.variables[*v].states.len();
        TemporalCpt { previous: Vec::new(), current: Vec::new(), table: vec![1.0 / k as f64; k] }
    };
    Dbn {
        name: dbn.name.clone(),
        variables: kept.iter().map(|&v| dbn.variables[v].clone()).collect(),
        prior: kept.iter().map(uniform).collect(),
        transition: kept.iter().map(uniform).collect(),
    }
}

/// The columns `kept` of every slice, then `empty` cells more.
fn columns(data: &[Vec<Slice>], kept: &[usize], empty: usize) -> Vec<Vec<Slice>> {
    data.iter()
        .map(|s| {
            s.iter().map(|x| kept.iter().map(|&v| x[v]).chain(std::iter::repeat_n(None, empty)).collect()).collect()
        })
        .collect()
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

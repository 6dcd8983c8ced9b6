//! The UAI inference competition's formats: `MARKOV` and `BAYES` model files, `.evid` evidence
//! and the `.MAR` and `.PR` answer files that the reference solutions come in.
//!
//! Everything is whitespace-separated tokens, so the readers tokenise once, remembering each
//! token's line for errors (`file:line: what is wrong`). Variables are indices with states
//! `0..card`; a model is compiled by [`JunctionTree::from_factors`] and its evidence given to
//! [`JunctionTree::calibrate_states`].

use std::path::Path;

use crate::pgm::model::factor::{Factor, MAX_ENTRIES};
use crate::pgm::model::markov::MarkovNet;
use crate::runtime::{Result, invalid};

/// A `.PR` answer: `log10 Z(e)` as printed, and half a unit in its last printed digit, the
/// most that the printing can have rounded away (the files print six significant digits, so
/// for `|log10 Z| > 1` this is far above 1e-6).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PrAnswer {
    pub log10_z: f64,
    pub rounding: f64,
}

pub fn read_model(path: &Path) -> Result<MarkovNet> {
    parse_model(&read(path)?, &path.display().to_string())
}

/// Parses a model; `source` names it in errors.
pub fn parse_model(text: &str, source: &str) -> Result<MarkovNet> {
    let mut t = Tokens::new(text, source);
    let (line, kind) = t.next("MARKOV or BAYES")?;
    if kind != "MARKOV" && kind != "BAYES" {
        return Err(t.error(line, format!("expected MARKOV or BAYES, found {kind:?}")));
    }
    let n = t.count("the number of variables")?;
    let cards = (0..n)
        .map(|v| {
            let (line, card) = t.usize(format_args!("the cardinality of variable {v}"))?;
            if card == 0 { Err(t.error(line, format!("variable {v} has cardinality 0"))) } else { Ok(card) }
        })
        .collect::<Result<Vec<_>>>()?;
    let m = t.count("the number of factors")?;
    let mut scopes = Vec::with_capacity(m);
    for i in 0..m {
        let k = t.count(format_args!("the scope size of factor {i}"))?;
        let mut scope = Vec::with_capacity(k);
        for _ in 0..k {
            let (line, v) = t.usize(format_args!("a variable of factor {i}"))?;
            if v >= n {
                return Err(t.error(line, format!("factor {i} names variable {v}, but there are {n} variables")));
            }
            if scope.contains(&v) {
                return Err(t.error(line, format!("factor {i} names variable {v} twice")));
            }
            scope.push(v);
        }
        scopes.push(scope);
    }
    let mut factors = Vec::with_capacity(m);
    for (i, scope) in scopes.into_iter().enumerate() {
        let scope_cards: Vec<usize> = scope.iter().map(|&v| cards[v]).collect();
        let (line, count) = t.usize(format_args!("the table size of factor {i}"))?;
        let size = scope_cards.iter().try_fold(1usize, |e, &c| e.checked_mul(c)).filter(|&e| e <= MAX_ENTRIES);
        match size {
            Some(size) if size == count => {}
            Some(size) => {
                return Err(t.error(line, format!("factor {i} lists {count} entries, but its scope needs {size}")));
            }
            None => return Err(t.error(line, format!("factor {i} needs more than {MAX_ENTRIES} entries"))),
        }
        let mut log_values = Vec::with_capacity(count);
        for _ in 0..count {
            let (line, x) = t.f64(format_args!("an entry of factor {i}"))?;
            if !(x.is_finite() && x >= 0.0) {
                return Err(t.error(line, format!("factor {i} has the entry {x}, not finite and non-negative")));
            }
            log_values.push(x.ln());
        }
        // A BAYES file's factor is a CPT of its scope's last variable: each run of that
        // variable's states must be a distribution (an unnormalised one was taken for a
        // Bayesian network before).
        if kind == "BAYES"
            && let Some(&k) = scope_cards.last()
            && let Some(row) =
                log_values.chunks(k).position(|r| (r.iter().map(|x| x.exp()).sum::<f64>() - 1.0).abs() > 1e-5)
        {
            let sum: f64 = log_values[row * k..(row + 1) * k].iter().map(|x| x.exp()).sum();
            return Err(t.error(
                line,
                format!(
                    "BAYES factor {i} is the CPT of variable {}, but its row {row} sums to {sum}, not 1 \
                     (write a MARKOV file for unnormalised factors)",
                    scope[scope.len() - 1]
                ),
            ));
        }
        factors.push(Factor::new(scope, scope_cards, log_values)?);
    }
    t.end()?;
    Ok(MarkovNet { cards, factors })
}

/// Reads one evidence case (`k v1 x1 .. vk xk`) as `(variable, state)` pairs; their ranges are
/// the model's business, checked by [`JunctionTree::calibrate_states`].
pub fn read_evidence(path: &Path) -> Result<Vec<(usize, usize)>> {
    parse_evidence(&read(path)?, &path.display().to_string())
}

pub fn parse_evidence(text: &str, source: &str) -> Result<Vec<(usize, usize)>> {
    let mut t = Tokens::new(text, source);
    let k = t.count("the number of observed variables")?;
    let evidence = (0..k)
        .map(|i| {
            Ok((
                t.usize(format_args!("observed variable {i}"))?.1,
                t.usize(format_args!("the state of observation {i}"))?.1,
            ))
        })
        .collect::<Result<_>>()?;
    t.end()?;
    Ok(evidence)
}

/// Reads a `.MAR` answer: per variable, its posterior marginal.
pub fn read_marginals(path: &Path) -> Result<Vec<Vec<f64>>> {
    parse_marginals(&read(path)?, &path.display().to_string())
}

pub fn parse_marginals(text: &str, source: &str) -> Result<Vec<Vec<f64>>> {
    let mut t = Tokens::new(text, source);
    t.keyword("MAR")?;
    let n = t.count("the number of variables")?;
    let marginals = (0..n)
        .map(|v| {
            let card = t.count(format_args!("the cardinality of variable {v}"))?;
            (0..card).map(|s| Ok(t.f64(format_args!("P(variable {v} = {s})"))?.1)).collect()
        })
        .collect::<Result<_>>()?;
    t.end()?;
    Ok(marginals)
}

/// A `.MAP` answer: one state per variable.
pub fn read_map(path: &Path) -> Result<Vec<usize>> {
    parse_map(&read(path)?, &path.display().to_string())
}

pub fn parse_map(text: &str, source: &str) -> Result<Vec<usize>> {
    let mut t = Tokens::new(text, source);
    t.keyword("MAP")?;
    let n = t.usize("number of variables")?.1;
    let states = (0..n).map(|v| Ok(t.usize(format_args!("state of variable {v}"))?.1)).collect::<Result<_>>()?;
    t.end()?;
    Ok(states)
}

pub fn read_pr(path: &Path) -> Result<PrAnswer> {
    parse_pr(&read(path)?, &path.display().to_string())
}

pub fn parse_pr(text: &str, source: &str) -> Result<PrAnswer> {
    let mut t = Tokens::new(text, source);
    t.keyword("PR")?;
    let (line, word) = t.next("log10 of the partition function")?;
    let log10_z: f64 = word.parse().map_err(|_| t.error(line, format!("expected a number, found {word:?}")))?;
    let mantissa = word.split(['e', 'E']).next().unwrap_or(word);
    let exponent: i32 = word.split_once(['e', 'E']).map_or(Ok(0), |(_, e)| e.parse()).unwrap_or(0);
    let decimals = mantissa.split_once('.').map_or(0, |(_, d)| d.len()) as i32;
    t.end()?;
    Ok(PrAnswer { log10_z, rounding: 0.5 * 10f64.powi(exponent - decimals) })
}

fn read(path: &Path) -> Result<String> {
    crate::pgm::io::source::read_text(path)
}

/// The tokens of a file with their line numbers, read front to back.
struct Tokens<'a> {
    source: &'a str,
    tokens: Vec<(usize, &'a str)>,
    pos: usize,
    last_line: usize,
}

impl<'a> Tokens<'a> {
    fn new(text: &'a str, source: &'a str) -> Self {
        let tokens: Vec<(usize, &str)> =
            text.lines().enumerate().flat_map(|(i, line)| line.split_whitespace().map(move |w| (i + 1, w))).collect();
        Tokens { source, tokens, pos: 0, last_line: text.lines().count().max(1) }
    }

    fn error(&self, line: usize, what: String) -> crate::runtime::BelError {
        invalid(format!("{}:{line}: {what}", self.source))
    }

    fn next(&mut self, what: impl std::fmt::Display) -> Result<(usize, &'a str)> {
        let token = self.tokens.get(self.pos).copied();
        self.pos += 1;
        token.ok_or_else(|| self.error(self.last_line, format!("the file ends where {what} was expected")))
    }

    fn keyword(&mut self, word: &str) -> Result<()> {
        let (line, found) = self.next(word)?;
        if found == word { Ok(()) } else { Err(self.error(line, format!("expected {word}, found {found:?}"))) }
    }

    fn usize(&mut self, what: impl std::fmt::Display + Copy) -> Result<(usize, usize)> {
        let (line, word) = self.next(what)?;
        let n = word.parse().map_err(|_| self.error(line, format!("expected {what} (an integer), found {word:?}")))?;
        Ok((line, n))
    }

    /// A count of things still to be read; each needs at least one token, so a count above the
    /// tokens left is a truncated or corrupt file, caught before anything is allocated for it.
    fn count(&mut self, what: impl std::fmt::Display + Copy) -> Result<usize> {
        let (line, n) = self.usize(what)?;
        let left = self.tokens.len() - self.pos;
        if n > left {
            return Err(self.error(line, format!("{what} is {n}, but only {left} tokens follow")));
        }
        Ok(n)
    }

    fn f64(&mut self, what: impl std::fmt::Display + Copy) -> Result<(usize, f64)> {
        let (line, word) = self.next(what)?;
        let x = word.parse().map_err(|_| self.error(line, format!("expected {what} (a number), found {word:?}")))?;
        Ok((line, x))
    }

    fn end(&self) -> Result<()> {
        match self.tokens.get(self.pos) {
            Some(&(line, word)) => Err(self.error(line, format!("unexpected {word:?} after the end of the content"))),
            None => Ok(()),
        }
    }
}

/// A Bayesian network as a UAI `BAYES` file: one factor per CPT over its parents and then the
/// child (the child fastest, the UAI layout), numbers in Rust's shortest round-trip form. The
/// format has no names: variables are numbered in the network's order and states by index.
pub fn write_bayes(net: &crate::pgm::model::network::BayesNet) -> Result<String> {
    net.validate()?;
    let scopes: Vec<Vec<usize>> =
        net.cpts.iter().map(|c| c.parents.iter().copied().chain([c.child]).collect()).collect();
    let tables: Vec<Vec<f64>> = net.cpts.iter().map(|c| c.table.clone()).collect();
    Ok(write_uai("BAYES", &net.cardinalities(), &scopes, &tables))
}

/// A Markov network as a UAI `MARKOV` file, each factor over its variables in its own order.
pub fn write_markov(net: &MarkovNet) -> Result<String> {
    let scopes: Vec<Vec<usize>> = net.factors.iter().map(|f| f.vars().to_vec()).collect();
    let tables: Vec<Vec<f64>> = net.factors.iter().map(Factor::values).collect();
    Ok(write_uai("MARKOV", &net.cards, &scopes, &tables))
}

fn write_uai(kind: &str, cards: &[usize], scopes: &[Vec<usize>], tables: &[Vec<f64>]) -> String {
    use std::fmt::Write;
    fn join<T: ToString>(items: &[T]) -> String {
        items.iter().map(T::to_string).collect::<Vec<_>>().join(" ")
    }
    let mut out = format!("{kind}\n{}\n{}\n{}\n", cards.len(), join(cards), scopes.len());
    for s in scopes {
        // Writing to a String cannot fail.
        let _ = writeln!(out, "{} {}", s.len(), join(s));
    }
    for t in tables {
        let _ = writeln!(out, "\n{}\n{}", t.len(), join(t));
    }
    out
}

/// The competition's MAR answer: `MAR`, then the number of variables and, per variable, its
/// cardinality and marginal, all on one line ([`parse_marginals`] reads it back).
pub fn write_marginals(marginals: &[Vec<f64>]) -> String {
    use std::fmt::Write;
    let mut out = format!("MAR\n{}", marginals.len());
    for p in marginals {
        // Writing to a String cannot fail.
        let _ = write!(out, " {}", p.len());
        for x in p {
            let _ = write!(out, " {x}");
        }
    }
    out.push('\n');
    out
}

/// The competition's MAP answer: `MAP`, then the number of variables and one state each.
pub fn write_map(states: &[usize]) -> String {
    let cells: Vec<String> = states.iter().map(usize::to_string).collect();
    format!("MAP\n{} {}\n", states.len(), cells.join(" "))
}

/// The competition's PR answer: `PR` and `log10 Z(e)` (natural log `ln_z` converted).
pub fn write_pr(ln_z: f64) -> String {
    format!("PR\n{}\n", ln_z / std::f64::consts::LN_10)
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;
    use std::time::Instant;

    use super::*;
    use crate::pgm::infer::junction_tree::JunctionTree;

    /// The problems this tree solves in about two seconds or less; the others but linkage_14
    /// (whose tree does not fit in memory) take 5 to 40 s each and are checked by
    /// `bel bench infer` and the README's command (see `data/uai2014/README.md`).
    const PROBLEMS: [&str; 9] = [
        "Grids_11",
        "Grids_12",
        "Grids_13",
        "CSP_12",
        "Segmentation_11",
        "Segmentation_12",
        "Pedigree_12",
        "Promedus_11",
        "Promedus_12",
    ];

    fn file(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../data/uai2014").join(name)
    }

    #[test]
    fn partition_functions_and_marginals_match_the_uai_2014_answers() {
        check_answers(&PROBLEMS);
    }

    /// The rest of the competition's problems but linkage_14: 5 to 40 s each, so they run in a
    /// test of their own, beside the others.
    #[test]
    fn the_larger_uai_2014_problems_match_their_answers_too() {
        check_answers(&[
            "Alchemy_11",
            "CSP_11",
            "DBN_11",
            "DBN_12",
            "DBN_13",
            "DBN_14",
            "DBN_15",
            "Pedigree_11",
            "Promedus_14",
        ]);
        assert_eq!(check_map(&["Alchemy_11", "CSP_11", "DBN_11", "DBN_14", "DBN_15", "Pedigree_11"]), 6);
        // linkage_14 does not fit: its tree is refused with the clique's size, not attempted.
        let err = read_model(&file("linkage_14.uai")).unwrap().junction_tree().unwrap_err().to_string();
        assert!(err.contains("needs more than") && err.contains("entries"), "{err}");
    }

    fn check_answers(problems: &[&str]) {
        let mut failures = Vec::new();
        for name in problems {
            let start = Instant::now();
            let net = read_model(&file(&format!("{name}.uai"))).unwrap();
            let evidence = read_evidence(&file(&format!("{name}.uai.evid"))).unwrap();
            let pr = read_pr(&file(&format!("{name}.uai.PR"))).unwrap();
            let mar = read_marginals(&file(&format!("{name}.uai.MAR"))).unwrap();
            let jt = net.junction_tree().unwrap();
            let got = jt.calibrate_states(&evidence).unwrap();
            let log10_z = got.log_prob_evidence / std::f64::consts::LN_10;
            let pr_error = (log10_z - pr.log10_z).abs();
            if pr_error > pr.rounding {
                failures.push(format!("{name}: log10 Z(e) = {log10_z}, the answer {} ± {}", pr.log10_z, pr.rounding));
            }
            let shape = |m: &[Vec<f64>]| m.iter().map(Vec::len).collect::<Vec<_>>();
            assert_eq!(shape(&got.marginals), shape(&mar), "{name}");
            let mut mar_error: f64 = 0.0;
            for (v, (g, w)) in got.marginals.iter().zip(&mar).enumerate() {
                for (s, (g, w)) in g.iter().zip(w).enumerate() {
                    if (g - w).abs() >= MAR_TOLERANCE {
                        failures.push(format!("{name}: P(x{v} = {s}) = {g}, the answer {w}"));
                    }
                    mar_error = mar_error.max((g - w).abs());
                }
            }
            eprintln!(
                "{name}: largest clique {:?}, |log10 Z(e) error| {pr_error:.1e} (printed to ±{:.0e}), \
                 largest marginal error {mar_error:.1e}, {:.0} ms",
                jt.largest_clique(),
                pr.rounding,
                start.elapsed().as_secs_f64() * 1e3
            );
        }
        assert!(failures.is_empty(), "{} mismatches:\n{}", failures.len(), failures.join("\n"));
    }

    #[test]
    fn most_probable_explanations_score_as_the_uai_2014_map_answers() {
        assert!(check_map(&PROBLEMS) >= 3, "too few problems with MAP answers");
    }

    /// Checks every problem of `problems` that has a `.MAP` answer; returns how many.
    fn check_map(problems: &[&str]) -> usize {
        let mut checked = 0;
        for name in problems {
            let map = file(&format!("{name}.uai.MAP"));
            if !map.exists() {
                continue;
            }
            let net = read_model(&file(&format!("{name}.uai"))).unwrap();
            let evidence = read_evidence(&file(&format!("{name}.uai.evid"))).unwrap();
            let want = net.log_score(&read_map(&map).unwrap()).unwrap();
            let got = net.most_probable_explanation(&evidence).unwrap();
            // Ties are common, so the scores are compared, and the assignment must score what
            // the elimination claims and agree with the evidence.
            let scored = net.log_score(&got.states).unwrap();
            eprintln!("{name}: MAP log score {scored} (answer {want})");
            assert!((scored - got.log_prob).abs() <= 1e-9 * want.abs().max(1.0), "{name}");
            assert!(scored >= want - 1e-9 * want.abs().max(1.0), "{name}: {scored} below the answer's {want}");
            assert!(evidence.iter().all(|&(v, s)| got.states[v] == s), "{name}");
            checked += 1;
        }
        checked
    }

    fn model_error(text: &str) -> String {
        parse_model(text, "m.uai").unwrap_err().to_string()
    }

    #[test]
    fn a_model_reads_tables_with_the_last_scope_variable_fastest() {
        // f(x1, x0) lists (x1, x0) = 00, 01, 10, 11: x0 fastest, although it is the lower index.
        let net = parse_model("MARKOV\n2\n2 3\n2\n1 0\n2 1 0\n\n2\n1 2\n6\n1 2 3\n4 5 6\n", "m.uai").unwrap();
        assert_eq!(net.cards, vec![2, 3]);
        assert_eq!(net.factors[1].vars(), &[1, 0]);
        let table = net.factors[1].values();
        assert!(table.iter().zip([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).all(|(a, b)| (a - b).abs() < 1e-12), "{table:?}");
        // Z = sum_{x0, x1} f0(x0) f1(x1, x0) = 1 (1 + 3 + 5) + 2 (2 + 4 + 6).
        let got = net.junction_tree().unwrap().calibrate_states(&[]).unwrap();
        assert!((got.log_prob_evidence - 33f64.ln()).abs() < 1e-12);
        assert!((got.marginals[0][0] - 9.0 / 33.0).abs() < 1e-12);
        let observed = net.junction_tree().unwrap().calibrate_states(&[(1, 2)]).unwrap();
        assert!((observed.log_prob_evidence - 17f64.ln()).abs() < 1e-12);
        assert_eq!(observed.marginals[1], vec![0.0, 0.0, 1.0]);
    }

    #[test]
    fn an_unnormalised_bayes_file_is_refused_and_the_same_factor_as_markov_is_read() {
        let err = parse_model("BAYES\n1\n2\n1\n1 0\n2\n0.5 0.6\n", "m.uai").unwrap_err().to_string();
        assert!(err.contains("m.uai:6: BAYES factor 0 is the CPT of variable 0, but its row 0 sums to 1.1"), "{err}");
        assert!(parse_model("MARKOV\n1\n2\n1\n1 0\n2\n0.5 0.6\n", "m.uai").is_ok());
        assert!(parse_model("BAYES\n1\n2\n1\n1 0\n2\n0.4 0.6\n", "m.uai").is_ok());
    }

    #[test]
    fn bad_models_are_refused_with_the_line_and_the_problem() {
        let cases = [
            ("MRF\n1\n2\n0\n", "m.uai:1: expected MARKOV or BAYES, found \"MRF\""),
            ("MARKOV\n2\n2 0\n0\n", "m.uai:3: variable 1 has cardinality 0"),
            ("MARKOV\n1\n2\n1\n1 3\n2\n1 1\n", "m.uai:5: factor 0 names variable 3, but there are 1 variables"),
            ("MARKOV\n2\n2 2\n1\n2 1 1\n4\n1 1 1 1\n", "m.uai:5: factor 0 names variable 1 twice"),
            ("MARKOV\n1\n2\n1\n1 0\n3\n1 1 1\n", "m.uai:6: factor 0 lists 3 entries, but its scope needs 2"),
            ("MARKOV\n1\n2\n1\n1 0\n2\n1\n-0.5\n", "m.uai:8: factor 0 has the entry -0.5, not finite and non-negative"),
            ("MARKOV\n1\n2\n1\n1 0\n2\n1 x\n", "m.uai:7: expected an entry of factor 0 (a number), found \"x\""),
            ("MARKOV\n1\n2\n1\n1 0\n2\n1\n", "m.uai:7: the file ends where an entry of factor 0 was expected"),
            ("MARKOV\n1\n2\n9\n", "m.uai:4: the number of factors is 9, but only 0 tokens follow"),
            ("MARKOV\n1\n2\n1\n1 0\n2\n1 1 1\n", "m.uai:7: unexpected \"1\" after the end of the content"),
        ];
        for (text, want) in cases {
            assert_eq!(model_error(text), format!("invalid input: {want}"), "{text:?}");
        }
    }

    #[test]
    fn evidence_and_answer_files_parse_and_bad_ones_are_refused() {
        assert_eq!(parse_evidence("2 4 1\n0 0\n", "e").unwrap(), vec![(4, 1), (0, 0)]);
        assert_eq!(parse_evidence("0\n", "e").unwrap(), vec![]);
        assert!(parse_evidence("2 4 1\n0\n", "e").unwrap_err().to_string().contains("e:2: the file ends where"));
        assert_eq!(parse_marginals("MAR\n2 2 0.25 0.75 1 1\n", "m").unwrap(), vec![vec![0.25, 0.75], vec![1.0]]);
        assert!(parse_marginals("PR\n", "m").unwrap_err().to_string().contains("m:1: expected MAR"));
        let pr = parse_pr("PR\n-17.2155\n", "p").unwrap();
        assert_eq!(pr.log10_z, -17.2155);
        assert!((pr.rounding - 5e-5).abs() < 1e-18);
        assert!((parse_pr("PR\n1.5e-3\n", "p").unwrap().rounding - 5e-5).abs() < 1e-18);
        assert!(parse_pr("PR\nabc\n", "p").unwrap_err().to_string().contains("p:2: expected a number"));
    }

    #[test]
    fn evidence_out_of_range_or_of_weight_zero_is_refused() {
        let net = parse_model("MARKOV\n2\n2 2\n1\n2 0 1\n4\n1 0 0 1\n", "m.uai").unwrap();
        let jt = net.junction_tree().unwrap();
        let err = |e: &[(usize, usize)]| jt.calibrate_states(e).unwrap_err().to_string();
        assert!(err(&[(2, 0)]).contains("evidence on variable 2: there are only 2 variables"));
        assert!(err(&[(0, 2)]).contains("evidence on variable 0: state 2 of 2"));
        assert!(err(&[(0, 0), (0, 1)]).contains("evidence gives variable 0 two states: 0 and 1"));
        assert!(err(&[(0, 0), (1, 1)]).contains("evidence 0=0, 1=1 is impossible"));
        let cards = JunctionTree::from_factors(vec![2], &net.factors).unwrap_err().to_string();
        assert!(cards.contains("a factor gives variable 1 cardinality 2, but there are 1 variables"), "{cards}");
    }

    /// The `.MAR` files print six significant digits, so a probability is rounded by at most
    /// 5e-7.
    const MAR_TOLERANCE: f64 = 1e-6;

    #[test]
    fn a_200000_variable_chain_compiles_from_factors_against_its_closed_form() {
        use std::fmt::Write;
        // The chain of the junction tree's BIF test, as a BAYES file.
        let n = 200_000;
        let mut text = format!("BAYES\n{n}\n{}\n{n}\n1 0\n", vec!["2"; n].join(" "));
        for i in 1..n {
            let _ = writeln!(text, "2 {} {i}", i - 1);
        }
        text.push_str("2\n0.6 0.4\n");
        for _ in 1..n {
            text.push_str("4\n0.9 0.1 0.1 0.9\n");
        }
        let net = parse_model(&text, "chain").unwrap();
        let got = net.junction_tree().unwrap().calibrate_states(&[(n - 1, 1)]).unwrap();
        let p_end = 0.5 - 0.1 * 0.8f64.powi(n as i32 - 1);
        assert!((got.log_prob_evidence - p_end.ln()).abs() < 1e-9);
        for (i, m) in got.marginals.iter().enumerate() {
            let prior = 0.5 - 0.1 * 0.8f64.powi(i as i32);
            let want = prior * (0.5 + 0.5 * 0.8f64.powi((n - 1 - i) as i32)) / p_end;
            assert!((m[1] - want).abs() < 1e-9, "{i}: {m:?} vs {want}");
        }
    }
}

//! The BIF format as the bnlearn repository writes it (a dialect of BIF 0.15):
//!
//! ```text
//! network unknown {
//! }
//! variable either {
//!   type discrete [ 2 ] { yes, no };
//! }
//! probability ( either | lung, tub ) {
//!   (yes, yes) 1.0, 0.0;
//!   ...
//! }
//! probability ( asia ) {
//!   table 0.01, 0.99;
//! }
//! ```
//!
//! Each conditional row names its parents' states, so rows may come in any order. Blocks may
//! come in any order too, `property ...;` statements are skipped, and `//` and `/* */` comments
//! are allowed where a token may start (state names such as `Asy/Patch` contain a slash).
//! BIF 0.15's `default` rows and whole-`table`s under parents are refused as ambiguous.

use std::collections::HashMap;
use std::path::Path;

use crate::pgm::io::tokens::{Cursor, Kind, Lexicon, Token, is_plain_word, quoted, tokenize};
use crate::pgm::model::network::{BayesNet, Cpt, ROW_SUM_TOLERANCE, Variable};
use crate::runtime::limits::{self, checked_product};
use crate::runtime::{BelError, Result, invalid};

/// Reads a BIF file; errors name the file and line.
pub fn read(path: &Path) -> Result<BayesNet> {
    let text = crate::pgm::io::source::read_text(path)?;
    parse(&text, &path.display().to_string())
}

/// Parses BIF text; `source` names it in errors (`source:line: what is wrong`).
pub fn parse(text: &str, source: &str) -> Result<BayesNet> {
    let tokens = tokenize(text, source, &LEXICON)?;
    let mut parser = Parser::new(source, tokens);
    let raw = parser.file()?;
    resolve(raw, source)
}

/// The network in the bnlearn dialect. Numbers are written in Rust's shortest round-trip form,
/// so reading the text back gives the same `f64`s. Names that are not plain words (white space,
/// delimiters) are written in double quotes, which the reader accepts. Errors on a name that is
/// empty or contains a double quote, and on a network that breaks an invariant of [`BayesNet`].
pub fn write(net: &BayesNet) -> Result<String> {
    use std::fmt::Write;
    net.validate()?;
    let name = |s: &str| -> Result<String> {
        match s {
            "" => Err(invalid("BIF cannot represent an empty name")),
            _ if is_plain_word(s, &LEXICON) => Ok(s.to_string()),
            _ => quoted(s, "BIF"),
        }
    };
    let names = net.variables.iter().map(|v| name(&v.name)).collect::<Result<Vec<_>>>()?;
    let states = net
        .variables
        .iter()
        .map(|v| v.states.iter().map(|s| name(s)).collect::<Result<Vec<_>>>())
        .collect::<Result<Vec<_>>>()?;
    let mut out = String::new();
    let network = if net.name.is_empty() { "unknown".to_string() } else { name(&net.name)? };
    // Writing to a String cannot fail.
    let _ = writeln!(out, "network {network} {{\n}}");
    for (v, states) in names.iter().zip(&states) {
        let _ = writeln!(out, "variable {v} {{\n  type discrete [ {} ] {{ {} }};\n}}", states.len(), states.join(", "));
    }
    for cpt in &net.cpts {
        let child = &names[cpt.child];
        let rows: Vec<String> = cpt
            .table
            .chunks(states[cpt.child].len())
            .map(|r| r.iter().map(f64::to_string).collect::<Vec<_>>().join(", "))
            .collect();
        if cpt.parents.is_empty() {
            let _ = writeln!(out, "probability ( {child} ) {{\n  table {};\n}}", rows.join(", "));
            continue;
        }
        let parents: Vec<&str> = cpt.parents.iter().map(|&p| names[p].as_str()).collect();
        let _ = writeln!(out, "probability ( {child} | {} ) {{", parents.join(", "));
        let mut config = vec![0; cpt.parents.len()];
        for row in rows {
            let row_states: Vec<&str> = config.iter().zip(&cpt.parents).map(|(&s, &p)| states[p][s].as_str()).collect();
            let _ = writeln!(out, "  ({}) {row};", row_states.join(", "));
            // Next parent configuration, the last parent fastest (the table's layout).
            for d in (0..config.len()).rev() {
                config[d] += 1;
                if config[d] < states[cpt.parents[d]].len() {
                    break;
                }
                config[d] = 0;
            }
        }
        out.push_str("}\n");
    }
    Ok(out)
}

const LEXICON: Lexicon = Lexicon { delimiters: "{}()[],;|", line_comment: "//", block_comment: Some(("/*", "*/")) };

pub(super) struct RawVariable<'a> {
    pub name: Token<'a>,
    pub states: Vec<Token<'a>>,
}

/// One `table ...;` (`states` is `None`) or `(s1, s2) ...;` line of a probability block.
pub(super) struct RawEntry<'a> {
    pub line: usize,
    pub states: Option<Vec<Token<'a>>>,
    pub values: Vec<f64>,
}

pub(super) struct RawCpt<'a> {
    pub line: usize,
    pub child: Token<'a>,
    pub parents: Vec<Token<'a>>,
    pub entries: Vec<RawEntry<'a>>,
}

pub(super) struct RawFile<'a> {
    pub name: String,
    pub variables: Vec<RawVariable<'a>>,
    pub cpts: Vec<RawCpt<'a>>,
    /// Rows name their parents' states by 0-based index (DSC) rather than by name (BIF).
    pub by_index: bool,
}

/// The Bif grammar, as methods of the shared cursor.
struct Bif;
type Parser<'a, 's> = Cursor<'a, 's, Bif>;

impl<'a> Parser<'a, '_> {
    /// Skips a `property ...;` statement whose keyword has been consumed.
    fn skip_property(&mut self) -> Result<()> {
        loop {
            let t = self.next("';' ending the property")?;
            if Parser::is(Some(t), ";") {
                return Ok(());
            }
        }
    }

    fn file(&mut self) -> Result<RawFile<'a>> {
        let mut file = RawFile { name: String::new(), variables: Vec::new(), cpts: Vec::new(), by_index: false };
        while let Some(t) = self.peek() {
            self.pos += 1;
            match (t.kind, t.text) {
                (Kind::Word, "network") => file.name = self.network()?,
                (Kind::Word, "variable") => file.variables.push(self.variable()?),
                (Kind::Word, "probability") => file.cpts.push(self.probability(t.line)?),
                _ => {
                    return Err(
                        self.error(t.line, format!("expected network, variable or probability, found '{}'", t.text))
                    );
                }
            }
        }
        Ok(file)
    }

    fn network(&mut self) -> Result<String> {
        let name = self.word("the network's name")?.text.to_string();
        self.expect("{")?;
        loop {
            let t = self.next("'}' closing the network block")?;
            match (t.kind, t.text) {
                (Kind::Delimiter, "}") => return Ok(name),
                (Kind::Word, "property") => self.skip_property()?,
                _ => return Err(self.error(t.line, format!("expected property or '}}', found '{}'", t.text))),
            }
        }
    }

    fn variable(&mut self) -> Result<RawVariable<'a>> {
        let name = self.word("a variable name")?;
        self.expect("{")?;
        let mut states = None;
        loop {
            let t = self.next("'}' closing the variable block")?;
            match (t.kind, t.text) {
                (Kind::Delimiter, "}") => break,
                (Kind::Word, "property") => self.skip_property()?,
                (Kind::Word, "type") => {
                    let list = self.discrete_states(&format!("variable {}", name.text), false)?;
                    if states.replace(list).is_some() {
                        return Err(self.error(t.line, format!("variable {} has a second type", name.text)));
                    }
                }
                _ => return Err(self.error(t.line, format!("expected type, property or '}}', found '{}'", t.text))),
            }
        }
        let states = states.ok_or_else(|| self.error(name.line, format!("variable {} has no type", name.text)))?;
        Ok(RawVariable { name, states })
    }

    fn probability(&mut self, line: usize) -> Result<RawCpt<'a>> {
        let (child, parents) = self.family("variable")?;
        let mut entries = Vec::new();
        loop {
            let t = self.next("'}' closing the probability block")?;
            match (t.kind, t.text) {
                (Kind::Delimiter, "}") => break,
                (Kind::Word, "property") => self.skip_property()?,
                (Kind::Word, "table") => {
                    entries.push(RawEntry { line: t.line, states: None, values: self.numbers_until_semicolon()? })
                }
                (Kind::Delimiter, "(") => {
                    let states = self.words_until(")", "a parent state")?;
                    entries.push(RawEntry {
                        line: t.line,
                        states: Some(states),
                        values: self.numbers_until_semicolon()?,
                    });
                }
                (Kind::Word, "default") => {
                    return Err(self.error(t.line, "'default' rows are not supported: list every parent configuration"));
                }
                _ => return Err(self.error(t.line, format!("expected table, '(' or '}}', found '{}'", t.text))),
            }
        }
        Ok(RawCpt { line, child, parents, entries })
    }
}

/// Names to indices, with every check that needs the whole file.
pub(super) fn resolve(raw: RawFile, source: &str) -> Result<BayesNet> {
    let error = |line: usize, what: String| invalid(format!("{source}:{line}: {what}"));
    let mut index = HashMap::with_capacity(raw.variables.len());
    let mut variables = Vec::with_capacity(raw.variables.len());
    for v in &raw.variables {
        if let Some(&i) = index.get(v.name.text) {
            let first: &RawVariable = &raw.variables[i];
            return Err(error(
                v.name.line,
                format!("variable {} is declared twice (first at line {})", v.name.text, first.name.line),
            ));
        }
        for (i, s) in v.states.iter().enumerate() {
            if v.states[..i].iter().any(|t| t.text == s.text) {
                return Err(error(s.line, format!("variable {} lists state {} twice", v.name.text, s.text)));
            }
        }
        index.insert(v.name.text, variables.len());
        variables.push(Variable {
            name: v.name.text.to_string(),
            states: v.states.iter().map(|s| s.text.to_string()).collect(),
        });
    }
    let lookup =
        |t: &Token| index.get(t.text).copied().ok_or_else(|| error(t.line, format!("unknown variable {}", t.text)));
    let mut cpts: Vec<Option<(Cpt, usize)>> = vec![None; variables.len()];
    for c in &raw.cpts {
        let child = lookup(&c.child)?;
        if let Some((_, first)) = &cpts[child] {
            return Err(error(
                c.line,
                format!("second probability block for {} (first at line {first})", c.child.text),
            ));
        }
        let parents = c.parents.iter().map(&lookup).collect::<Result<Vec<_>>>()?;
        for (i, (&p, t)) in parents.iter().zip(&c.parents).enumerate() {
            if p == child || parents[..i].contains(&p) {
                return Err(error(
                    t.line,
                    format!("probability of {}: parent {} is repeated or is the child", c.child.text, t.text),
                ));
            }
        }
        let table = table(c, child, &parents, &variables, raw.by_index, &error)?;
        cpts[child] = Some((Cpt { child, parents, table }, c.line));
    }
    let mut lines = Vec::with_capacity(variables.len());
    let cpts = cpts
        .into_iter()
        .zip(&raw.variables)
        .map(|(c, v)| {
            let (cpt, line) =
                c.ok_or_else(|| error(v.name.line, format!("variable {} has no probability block", v.name.text)))?;
            lines.push(line);
            Ok(cpt)
        })
        .collect::<Result<Vec<_>>>()?;
    let net = BayesNet { name: raw.name, variables, cpts };
    if let Some(cycle) = net.find_cycle() {
        let names: Vec<&str> = cycle.iter().chain(&cycle[..1]).map(|&v| net.variables[v].name.as_str()).collect();
        return Err(error(lines[cycle[0]], format!("the graph has a cycle: {}", names.join(" -> "))));
    }
    Ok(net)
}

/// The CPT of one probability block in [`Cpt`]'s layout, checking every row.
fn table(
    c: &RawCpt,
    child: usize,
    parents: &[usize],
    variables: &[Variable],
    by_index: bool,
    error: &impl Fn(usize, String) -> BelError,
) -> Result<Vec<f64>> {
    let name = &variables[child].name;
    let k = variables[child].states.len();
    if c.entries.is_empty() {
        return Err(error(c.line, format!("probability block of {name} has no entries")));
    }
    // The size is checked, and the rows counted, before the table is allocated: a short file
    // may declare a table of terabytes.
    let entries = checked_product(parents.iter().map(|&p| variables[p].states.len()).chain([k]));
    limits::TABLE_ENTRIES.check(entries, &format!("the CPT of {name}")).map_err(|e| error(c.line, e.detail()))?;
    let configs: usize = parents.iter().map(|&p| variables[p].states.len()).product();
    if c.entries.len() > configs {
        return Err(error(
            c.line,
            format!("{name} has {configs} parent configurations but the block gives {} rows", c.entries.len()),
        ));
    }
    // Rows first, the table after: a block that misses rows is refused without allocating.
    let mut rows: Vec<(usize, &[f64])> = Vec::with_capacity(c.entries.len());
    let mut seen: HashMap<usize, usize> = HashMap::with_capacity(c.entries.len());
    for e in &c.entries {
        let config = match &e.states {
            None if !parents.is_empty() => {
                return Err(error(
                    e.line,
                    format!("{name} has parents: give one '(states) ...;' row per parent configuration, not a table"),
                ));
            }
            None => 0,
            Some(states) if states.len() != parents.len() => {
                return Err(error(
                    e.line,
                    format!("row of {name} names {} parent states, expected {}", states.len(), parents.len()),
                ));
            }
            Some(states) => {
                let mut config = 0;
                for (t, &p) in states.iter().zip(parents) {
                    let parent = &variables[p];
                    let s = if by_index {
                        t.text.parse::<usize>().ok().filter(|&s| s < parent.states.len())
                    } else {
                        parent.state_index(t.text)
                    };
                    let s = s.ok_or_else(|| {
                        error(
                            t.line,
                            format!("{} has no state {} (states: {})", parent.name, t.text, parent.states.join(", ")),
                        )
                    })?;
                    config = config * parent.states.len() + s;
                }
                config
            }
        };
        if let Some(first) = seen.insert(config, e.line) {
            return Err(error(e.line, format!("{name}: this parent configuration was already given at line {first}")));
        }
        if e.values.len() != k {
            return Err(error(
                e.line,
                format!("{name} has {k} states but the row has {} probabilities", e.values.len()),
            ));
        }
        let sum: f64 = e.values.iter().sum();
        if (sum - 1.0).abs() > ROW_SUM_TOLERANCE {
            return Err(error(e.line, format!("probabilities of {name} sum to {sum}, not 1")));
        }
        rows.push((config, &e.values));
    }
    if let Some(missing) = (0..configs).find(|c| !seen.contains_key(c)) {
        let mut states = Vec::new();
        let mut rest = missing;
        for &p in parents.iter().rev() {
            let card = variables[p].states.len();
            states.push(variables[p].states[rest % card].as_str());
            rest /= card;
        }
        states.reverse();
        return Err(error(c.line, format!("{name} has no row for parent states ({})", states.join(", "))));
    }
    let mut table = vec![0.0; configs * k];
    for (config, values) in rows {
        table[config * k..(config + 1) * k].copy_from_slice(values);
    }
    Ok(table)
}

/// The BIF networks bundled in `data/bayesian-networks` (the eleven of
/// `bif_reference_marginals.json`), for the tests of every layer.
#[cfg(test)]
pub(crate) mod bundled {
    use super::*;

    pub const NETWORKS: [&str; 11] = [
        "asia",
        "cancer",
        "earthquake",
        "survey",
        "sachs",
        "child",
        "insurance",
        "alarm",
        "water",
        "hailfinder",
        "win95pts",
    ];

    /// The bundled network `name` (`asia`, ...).
    pub fn network(name: &str) -> BayesNet {
        read(&Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../data/bayesian-networks/{name}.bif"))).unwrap()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bayesian-networks").join(name)
    }

    const NETWORKS: [&str; 8] = ["asia", "cancer", "earthquake", "survey", "sachs", "child", "insurance", "alarm"];

    #[test]
    fn reads_asia() {
        let net = read(&data("asia.bif")).unwrap();
        assert_eq!(net.name, "unknown");
        assert_eq!(net.variables.len(), 8);
        let either = net.variable_index("either").unwrap();
        let cpt = &net.cpts[either];
        assert_eq!(cpt.child, either);
        let names: Vec<&str> = cpt.parents.iter().map(|&p| net.variables[p].name.as_str()).collect();
        assert_eq!(names, ["lung", "tub"]);
        // Rows are listed (yes,yes), (no,yes), (yes,no), (no,no); the table is lung-major.
        assert_eq!(cpt.table, [1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 1.0]);
        assert_eq!(net.cpts[net.variable_index("asia").unwrap()].table, [0.01, 0.99]);
    }

    #[test]
    fn reads_every_network_with_the_expected_sizes() {
        let sizes = [8, 5, 5, 6, 11, 20, 27, 37];
        for (name, n) in NETWORKS.iter().zip(sizes) {
            let net = read(&data(&format!("{name}.bif"))).unwrap();
            assert_eq!(net.variables.len(), n, "{name}");
            assert!(net.cpts.iter().enumerate().all(|(i, c)| c.child == i), "{name}");
        }
        let child = read(&data("child.bif")).unwrap();
        let age = &child.variables[child.variable_index("Age").unwrap()];
        assert_eq!(age.states, ["0-3_days", "4-10_days", "11-30_days"]);
    }

    #[test]
    fn round_trips_every_network() {
        for name in NETWORKS {
            let net = read(&data(&format!("{name}.bif"))).unwrap();
            let text = write(&net).unwrap();
            let again = parse(&text, name).unwrap();
            assert_eq!(again, net, "{name}");
        }
    }

    #[test]
    fn skips_comments_properties_and_accepts_any_block_order() {
        let text = "// a comment\nprobability ( B | A ) { (x) 0.5, 0.5; property p = 1; (y) 1, 0; }\n\
                    /* block\ncomment */ variable B { type discrete [ 2 ] { u, v }; property \"pos = (1, 2)\"; }\n\
                    network n { property x; }\nvariable A { type discrete [2] {x y}; }\n\
                    probability ( A ) { table 0.25 0.75; }\n";
        let net = parse(text, "t.bif").unwrap();
        assert_eq!(net.name, "n");
        assert_eq!(net.variables[0].name, "B");
        assert_eq!(net.cpts[0].parents, [1]);
        assert_eq!(net.cpts[0].table, [0.5, 0.5, 1.0, 0.0]);
        assert_eq!(net.cpts[1].table, [0.25, 0.75]);
    }

    fn error_of(text: &str) -> String {
        parse(text, "bad.bif").unwrap_err().to_string()
    }

    const HEAD: &str =
        "variable A {\n  type discrete [ 2 ] { x, y };\n}\nvariable B {\n  type discrete [ 2 ] { u, v };\n}\n";

    #[test]
    fn errors_name_the_file_the_line_and_the_fault() {
        let cases = [
            (format!("{HEAD}probability ( A ) {{\n  table 0.2, 0.7;\n}}\n"), "bad.bif:8: probabilities of A sum to"),
            (
                format!(
                    "{HEAD}probability ( A ) {{\n  table 0.2, 0.8;\n}}\nprobability ( B | A ) {{\n  (x) 0.5, 0.5;\n  (z) 0.5, 0.5;\n}}\n"
                ),
                "bad.bif:12: A has no state z (states: x, y)",
            ),
            (
                format!(
                    "{HEAD}probability ( A ) {{\n  table 0.2, 0.8;\n}}\nprobability ( B | C ) {{\n  (x) 0.5, 0.5;\n}}\n"
                ),
                "bad.bif:10: unknown variable C",
            ),
            (
                format!("{HEAD}probability ( A ) {{\n  table 0.2, 0.8;\n}}\n"),
                "bad.bif:4: variable B has no probability block",
            ),
            (
                format!(
                    "{HEAD}probability ( A ) {{\n  table 0.2, 0.8;\n}}\nprobability ( A ) {{\n  table 0.2, 0.8;\n}}\n"
                ),
                "bad.bif:10: second probability block for A (first at line 7)",
            ),
            (
                format!(
                    "{HEAD}probability ( A | B ) {{\n  (u) 0.2, 0.8;\n  (v) 0.2, 0.8;\n}}\nprobability ( B | A ) {{\n  (x) 0.5, 0.5;\n  (y) 0.5, 0.5;\n}}\n"
                ),
                "bad.bif:11: the graph has a cycle: B -> A -> B",
            ),
            (
                format!(
                    "{HEAD}probability ( A ) {{\n  table 0.2, 0.8;\n}}\nprobability ( B | A ) {{\n  (x) 0.5, 0.5;\n}}\n"
                ),
                "bad.bif:10: B has no row for parent states (y)",
            ),
            (
                format!(
                    "{HEAD}probability ( A ) {{\n  table 0.2, 0.8;\n}}\nprobability ( B | A ) {{\n  (x) 0.5, 0.5;\n  (x) 0.5, 0.5;\n}}\n"
                ),
                "bad.bif:12: B: this parent configuration was already given at line 11",
            ),
            (
                format!("{HEAD}probability ( A ) {{\n  table 0.2, 0.8, 0;\n}}\n"),
                "bad.bif:8: A has 2 states but the row has 3",
            ),
            (format!("{HEAD}probability ( A ) {{\n  table 0.2, abc;\n}}\n"), "bad.bif:8: 'abc' is not a probability"),
            (format!("{HEAD}probability ( A ) {{\n  table 1.2, -0.2;\n}}\n"), "bad.bif:8: '-0.2' is not a probability"),
            (
                "variable A {\n  type discrete [ 3 ] { x, y };\n}\n".to_string(),
                "bad.bif:2: variable A declares [ 3 ] states but lists 2",
            ),
            (
                "variable A {\n  type discrete [ 2 ] { x, x };\n}\n".to_string(),
                "bad.bif:2: variable A lists state x twice",
            ),
            (
                format!("{HEAD}variable A {{\n  type discrete [ 1 ] {{ x }};\n}}\n"),
                "bad.bif:7: variable A is declared twice (first at line 1)",
            ),
            ("variable A {\n  type discrete [ 2 ] { x, y };\n".to_string(), "bad.bif:2: unexpected end of file"),
            (
                "variable A {\n  type continuous;\n}\n".to_string(),
                "bad.bif:2: variable A: type 'continuous' is not supported",
            ),
            (
                "network n {\n}\nnode A;\n".to_string(),
                "bad.bif:3: expected network, variable or probability, found 'node'",
            ),
            (format!("{HEAD}probability ( B | A ) {{\n  table 0.5, 0.5, 0.5, 0.5;\n}}\n"), "bad.bif:8: B has parents"),
            (
                format!("{HEAD}probability ( B | A ) {{\n  default 0.5, 0.5;\n}}\n"),
                "bad.bif:8: 'default' rows are not supported",
            ),
            (
                format!("{HEAD}probability ( B | B ) {{\n  (u) 0.5, 0.5;\n}}\n"),
                "bad.bif:7: probability of B: parent B is repeated",
            ),
            ("/* never closed\n".to_string(), "bad.bif:1: unterminated /* comment"),
        ];
        for (text, want) in cases {
            let got = error_of(&text);
            assert!(got.contains(want), "expected {want:?} in {got:?} for\n{text}");
        }
    }

    #[test]
    fn read_names_a_missing_file() {
        let err = read(Path::new("/nonexistent/x.bif")).unwrap_err().to_string();
        assert!(err.contains("/nonexistent/x.bif"), "{err}");
    }

    #[test]
    fn write_quotes_names_that_are_not_plain_words_and_refuses_what_it_cannot_quote() {
        let mut net = read(&data("cancer.bif")).unwrap();
        net.name = "the cancer network".into();
        net.variables[0].states[0] = "low (< 1)".into();
        assert_eq!(parse(&write(&net).unwrap(), "quoted").unwrap(), net);
        net.variables[0].states[0] = "say \"low\"".into();
        assert!(write(&net).unwrap_err().to_string().contains("contains a double quote"));
    }
}

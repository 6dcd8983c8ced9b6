//! The DSC format (Microsoft's Decision Systems Central, as the bnlearn repository and
//! pgmpy's readers know it):
//!
//! ```text
//! belief network "survey"
//! node E {
//!   type : discrete [ 2 ] = { "high", "uni" };
//! }
//! probability ( A ) {
//!    0.3, 0.5, 0.2;
//! }
//! probability ( E | A, S ) {
//!   (0, 0) : 0.75, 0.25;
//!   (1, 0) : 0.72, 0.28;
//!   ...
//! }
//! ```
//!
//! Rows name their parents' states by 0-based index, so they may come in any order (bnlearn
//! writes the first parent fastest; the writer here writes the last parent fastest, as every
//! other format of bel's does). Other node properties (`name = "...";`, `position = (x, y);`)
//! are skipped, and `//` and `/* */` comments are allowed. The grammar's `default` rows and
//! `function` tables are refused, as BIF's are. Names and checks are BIF's
//! ([`super::bif`]): the two formats share one resolution of names, rows and cycles.

use std::path::Path;

use crate::pgm::io::bif::{RawCpt, RawEntry, RawFile, RawVariable, resolve};
use crate::pgm::io::tokens::{Cursor, Kind, Lexicon, is_plain_word, quoted, tokenize};
use crate::pgm::model::network::BayesNet;
use crate::runtime::{Result, invalid};

const LEXICON: Lexicon = Lexicon { delimiters: "{}()[],;|:=", line_comment: "//", block_comment: Some(("/*", "*/")) };

/// Reads a DSC file; errors name the file and line.
pub fn read(path: &Path) -> Result<BayesNet> {
    let text = crate::pgm::io::source::read_text(path)?;
    parse(&text, &path.display().to_string())
}

/// Parses DSC text; `source` names it in errors (`source:line: what is wrong`).
pub fn parse(text: &str, source: &str) -> Result<BayesNet> {
    let tokens = tokenize(text, source, &LEXICON)?;
    let raw = Parser::new(source, tokens).file()?;
    resolve(raw, source)
}

/// The network as DSC, in bnlearn's layout. Numbers are written in Rust's shortest
/// round-trip form. Node names must be plain words (DSC does not quote them); state and
/// network names are quoted. Errors on a name DSC cannot hold and on a network that breaks
/// an invariant of [`BayesNet`].
pub fn write(net: &BayesNet) -> Result<String> {
    use std::fmt::Write;
    net.validate()?;
    fn node(s: &str) -> Result<&str> {
        if is_plain_word(s, &LEXICON) {
            Ok(s)
        } else {
            Err(invalid(format!("DSC cannot represent the node name {s:?}: it is not a plain word")))
        }
    }
    let quoted = |s: &str| quoted(s, "DSC");
    let names = net.variables.iter().map(|v| node(&v.name)).collect::<Result<Vec<_>>>()?;
    let network = if net.name.is_empty() { "unknown" } else { &net.name };
    let mut out = String::new();
    // Writing to a String cannot fail.
    let _ = writeln!(out, "belief network {}", quoted(network)?);
    for (v, name) in net.variables.iter().zip(&names) {
        let states = v.states.iter().map(|s| quoted(s)).collect::<Result<Vec<_>>>()?;
        let _ =
            writeln!(out, "node {name} {{\n  type : discrete [ {} ] = {{ {} }};\n}}", states.len(), states.join(", "));
    }
    for cpt in &net.cpts {
        let k = net.variables[cpt.child].states.len();
        let rows = cpt.table.chunks(k).map(|r| r.iter().map(f64::to_string).collect::<Vec<_>>().join(", "));
        if cpt.parents.is_empty() {
            let _ = writeln!(out, "probability ( {} ) {{", names[cpt.child]);
            for row in rows {
                let _ = writeln!(out, "   {row};");
            }
            out.push_str("}\n");
            continue;
        }
        let parents: Vec<&str> = cpt.parents.iter().map(|&p| names[p]).collect();
        let _ = writeln!(out, "probability ( {} | {} ) {{", names[cpt.child], parents.join(", "));
        let cards: Vec<usize> = cpt.parents.iter().map(|&p| net.variables[p].states.len()).collect();
        let mut config = vec![0usize; cards.len()];
        for row in rows {
            let at: Vec<String> = config.iter().map(usize::to_string).collect();
            let _ = writeln!(out, "  ({}) : {row};", at.join(", "));
            // The next parent configuration, the last parent fastest (the table's layout).
            for d in (0..config.len()).rev() {
                config[d] += 1;
                if config[d] < cards[d] {
                    break;
                }
                config[d] = 0;
            }
        }
        out.push_str("}\n");
    }
    Ok(out)
}

/// The DSC grammar, as methods of the shared cursor.
struct Dsc;
type Parser<'a, 's> = Cursor<'a, 's, Dsc>;

impl<'a> Parser<'a, '_> {
    fn file(&mut self) -> Result<RawFile<'a>> {
        let mut file = RawFile { name: String::new(), variables: Vec::new(), cpts: Vec::new(), by_index: true };
        let first = self.word("'belief network'")?;
        let second = self.word("'network'")?;
        if (first.text, second.text) != ("belief", "network") {
            return Err(
                self.error(first.line, format!("expected 'belief network', found '{} {}'", first.text, second.text))
            );
        }
        // The network's name is optional.
        if let Some(t) = self.peek()
            && t.kind == Kind::Word
            && !matches!(t.text, "node" | "probability")
        {
            self.pos += 1;
            file.name = t.text.to_string();
        }
        while let Some(t) = self.peek() {
            self.pos += 1;
            match (t.kind, t.text) {
                (Kind::Word, "node") => file.variables.push(self.node()?),
                (Kind::Word, "probability") => file.cpts.push(self.probability(t.line)?),
                _ => return Err(self.error(t.line, format!("expected node or probability, found '{}'", t.text))),
            }
        }
        Ok(file)
    }

    /// Skips a property statement to its `;`, over any brackets it holds.
    fn skip_statement(&mut self) -> Result<()> {
        loop {
            let t = self.next("';' ending the property")?;
            if Parser::is(Some(t), ";") {
                return Ok(());
            }
        }
    }

    fn node(&mut self) -> Result<RawVariable<'a>> {
        let name = self.word("a node name")?;
        self.expect("{")?;
        let mut states = None;
        loop {
            let t = self.next("'}' closing the node block")?;
            match (t.kind, t.text) {
                (Kind::Delimiter, "}") => break,
                (Kind::Word, "type") => {
                    self.expect(":")?;
                    let list = self.discrete_states(&format!("node {}", name.text), true)?;
                    if states.replace(list).is_some() {
                        return Err(self.error(t.line, format!("node {} has a second type", name.text)));
                    }
                }
                (Kind::Word, _) => self.skip_statement()?,
                _ => return Err(self.error(t.line, format!("expected type, a property or '}}', found '{}'", t.text))),
            }
        }
        let states = states.ok_or_else(|| self.error(name.line, format!("node {} has no type", name.text)))?;
        Ok(RawVariable { name, states })
    }

    fn probability(&mut self, line: usize) -> Result<RawCpt<'a>> {
        let (child, parents) = self.family("node")?;
        let mut entries = Vec::new();
        loop {
            let t = self.peek().ok_or_else(|| self.error(line, "unexpected end of file in a probability block"))?;
            match (t.kind, t.text) {
                (Kind::Delimiter, "}") => {
                    self.pos += 1;
                    break;
                }
                (Kind::Delimiter, "(") => {
                    self.pos += 1;
                    let states = self.words_until(")", "a parent state index")?;
                    self.expect(":")?;
                    entries.push(RawEntry {
                        line: t.line,
                        states: Some(states),
                        values: self.numbers_until_semicolon()?,
                    });
                }
                (Kind::Word, "default" | "function") => {
                    return Err(self.error(
                        t.line,
                        format!("'{}' tables are not supported: list every parent configuration", t.text),
                    ));
                }
                // A table without parents: the probabilities themselves.
                (Kind::Word, _) => {
                    entries.push(RawEntry { line: t.line, states: None, values: self.numbers_until_semicolon()? })
                }
                _ => return Err(self.error(t.line, format!("expected '(', probabilities or '}}', found '{}'", t.text))),
            }
        }
        Ok(RawCpt { line, child, parents, entries })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pgm::io::bif::bundled::network;

    /// `data/bayesian-networks/dsc/survey.dsc` is laid out as bnlearn writes DSC: the first
    /// parent fastest, rows by parent state index.
    #[test]
    fn bnlearns_layout_reads_as_the_same_network_as_its_bif() {
        let dsc =
            read(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bayesian-networks/dsc/survey.dsc")).unwrap();
        let bif = network("survey");
        assert_eq!(dsc.variables, bif.variables);
        for (a, b) in dsc.cpts.iter().zip(&bif.cpts) {
            assert_eq!((a.child, &a.parents), (b.child, &b.parents));
            for (x, y) in a.table.iter().zip(&b.table) {
                assert!((x - y).abs() < 1e-12, "{}: {x} vs {y}", dsc.variables[a.child].name);
            }
        }
        assert_eq!(dsc.name, "unknown");
    }

    #[test]
    fn properties_and_comments_are_skipped_and_bad_files_name_the_line() {
        let text = "// a comment\nbelief network \"n\"\nnode X {\n  name = \"X node\";\n  type : discrete [ 2 ] = { \"a\", \"b\" };\n  position = (10, 20);\n}\n/* block */\nprobability ( X ) {\n  0.25, 0.75;\n}\n";
        let net = parse(text, "n.dsc").unwrap();
        assert_eq!(net.cpts[0].table, vec![0.25, 0.75]);
        // Standard input has no extension: the first word tells DSC.
        let crate::pgm::Model::Discrete(same) = crate::pgm::io::parse_model(text, "stdin").unwrap() else {
            panic!("a DSC file is a discrete network")
        };
        assert_eq!(same, net);
        let bad = |text: &str| parse(text, "b.dsc").unwrap_err().to_string();
        let head = "belief network \"n\"\nnode X {\n  type : discrete [ 2 ] = { \"a\", \"b\" };\n}\n";
        let e = bad(&format!(
            "{head}node Y {{\n  type : discrete [ 2 ] = {{ \"a\", \"b\" }};\n}}\nprobability ( X ) {{\n 0.5, 0.5;\n}}\nprobability ( Y | X ) {{\n  (0) : 0.5, 0.5;\n  (2) : 0.5, 0.5;\n}}\n"
        ));
        assert!(e.contains("b.dsc:13") && e.contains("no state 2"), "{e}");
        let e = bad(&format!("{head}probability ( X ) {{\n  default : 0.5, 0.5;\n}}\n"));
        assert!(e.contains("b.dsc:6") && e.contains("default"), "{e}");
        let e = bad(&format!("{head}probability ( X ) {{\n  0.5, 0.6;\n}}\n"));
        assert!(e.contains("sum to"), "{e}");
        let e = bad("belief net \"n\"\n");
        assert!(e.contains("belief network"), "{e}");
        let e = bad(&format!("{head}probability ( X ) {{\n  0.5, 0.5;\n"));
        assert!(e.contains("end of file"), "{e}");
        let e = bad("belief network \"n\"\nnode X {\n  type : discrete [ 3 ] = { \"a\", \"b\" };\n}\n");
        assert!(e.contains("declares [ 3 ] states but lists 2"), "{e}");
    }

    #[test]
    fn a_name_dsc_cannot_hold_is_refused() {
        let mut net = network("asia");
        net.variables[0].name = "two words".into();
        assert!(write(&net).unwrap_err().to_string().contains("plain word"));
        let mut net = network("asia");
        net.variables[0].states[0] = "say \"yes\"".into();
        assert!(write(&net).unwrap_err().to_string().contains("double quote"));
    }
}

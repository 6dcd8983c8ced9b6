//! XMLBIF 0.3, the XML format of JavaBayes, Weka and aGrUM:
//!
//! ```text
//! <BIF VERSION="0.3"><NETWORK><NAME>Dog-Problem</NAME>
//!   <VARIABLE TYPE="nature"><NAME>dog-out</NAME><OUTCOME>true</OUTCOME><OUTCOME>false</OUTCOME></VARIABLE>
//!   <DEFINITION><FOR>dog-out</FOR><GIVEN>bowel-problem</GIVEN><GIVEN>family-out</GIVEN>
//!     <TABLE>0.99 0.01 0.97 0.03 0.9 0.1 0.3 0.7</TABLE></DEFINITION>
//! </NETWORK></BIF>
//! ```
//!
//! In a `TABLE` the child's state varies fastest and the last `GIVEN` next, which is
//! [`Cpt`]'s layout with the parents in `GIVEN` order, so tables are taken as they are. The
//! Dog-Problem's published numbers (P(dog-out | family-out, not bowel-problem) = 0.9) confirm that
//! order. aGrUM's `alarm.bifxml` and `insurance.bifxml` do not follow it where they list the
//! `GIVEN`s in another order than the bnlearn BIF (their tables are laid out over the BIF's
//! parent order), and round a few rows past [`ROW_SUM_TOLERANCE`]; the tests pin both. A file
//! cannot tell which order its writer meant, so this reader keeps to the format.
//!
//! `PROPERTY` elements and XML comments are skipped, and a `<!DOCTYPE>` with the format's DTD is
//! allowed, as JavaBayes writes one.
//!
//! The rest of the module is what this reader and [`crate::pgm::io::hugin`] share: both name a child and
//! its parents and give one flat table, so the checks that need the whole file live here once.

use std::collections::HashMap;
use std::path::Path;

use crate::pgm::model::network::ROW_SUM_TOLERANCE;
use crate::pgm::model::network::{BayesNet, Cpt, Variable};
use crate::runtime::{BelError, Result, invalid};

/// Reads an XMLBIF file; errors name the file and line.
pub fn read(path: &Path) -> Result<BayesNet> {
    let text = crate::pgm::io::source::read_text(path)?;
    parse(&text, &path.display().to_string())
}

/// Parses XMLBIF text; `source` names it in errors (`source:line: what is wrong`).
pub fn parse(text: &str, source: &str) -> Result<BayesNet> {
    let doc = document(text, source, "BIF")?;
    let line = |node: roxmltree::Node| line_of(&doc, node);
    let error = |node: roxmltree::Node, what: String| invalid(format!("{source}:{}: {what}", line(node)));
    let root = doc.root_element();
    let network = children(root, "NETWORK").next().ok_or_else(|| error(root, "<BIF> has no <NETWORK>".into()))?;
    let name = children(network, "NAME").next().map_or_else(String::new, text_of);
    let mut file = RawFile { name, block: "DEFINITION", variables: Vec::new(), cpts: Vec::new() };
    for node in network.children().filter(roxmltree::Node::is_element) {
        match node.tag_name().name() {
            "VARIABLE" => {
                let name = required(node, "NAME", &error)?;
                if let Some(kind) = node.attribute("TYPE").filter(|&t| t != "nature") {
                    return Err(error(
                        node,
                        format!("variable {name}: TYPE=\"{kind}\" is not supported (only nature)"),
                    ));
                }
                let states = children(node, "OUTCOME").map(|o| (text_of(o), line(o))).collect();
                file.variables.push(RawVariable { name, line: line(node), states });
            }
            // The draft of XMLBIF 0.3 called the block PROBABILITY; files of both spellings exist.
            "DEFINITION" | "PROBABILITY" => {
                let child =
                    children(node, "FOR").next().ok_or_else(|| error(node, "<DEFINITION> has no <FOR>".into()))?;
                let parents = children(node, "GIVEN").map(|g| (text_of(g), line(g))).collect();
                let table = children(node, "TABLE")
                    .next()
                    .ok_or_else(|| error(node, format!("<DEFINITION> of {} has no <TABLE>", text_of(child))))?;
                // A comment inside the table separates numbers like white space.
                let text =
                    table.descendants().filter(|n| n.is_text()).filter_map(|n| n.text()).collect::<Vec<_>>().join(" ");
                let values = text
                    .split_whitespace()
                    .map(|t| probability(t).ok_or_else(|| error(table, format!("'{t}' is not a probability"))))
                    .collect::<Result<Vec<_>>>()?;
                file.cpts.push(RawCpt {
                    line: line(node),
                    child: (text_of(child), line(child)),
                    parents,
                    values,
                    values_line: line(table),
                });
            }
            _ => {}
        }
    }
    file.resolve(source)
}

/// The XML document in `text` (a `<!DOCTYPE>` allowed, as JavaBayes writes one), its root
/// element `root_tag`: the start that this reader and [`crate::pgm::io::xdsl`] share.
pub(super) fn document<'i>(text: &'i str, source: &str, root_tag: &str) -> Result<roxmltree::Document<'i>> {
    let options = roxmltree::ParsingOptions { allow_dtd: true, ..roxmltree::ParsingOptions::default() };
    let doc = roxmltree::Document::parse_with_options(text, options)
        .map_err(|e| invalid(format!("{source}:{}: malformed XML: {e}", e.pos().row)))?;
    let root = doc.root_element();
    if root.tag_name().name() != root_tag {
        return Err(invalid(format!(
            "{source}:{}: expected a <{root_tag}> document, found <{}>",
            line_of(&doc, root),
            root.tag_name().name()
        )));
    }
    Ok(doc)
}

/// The line `node` starts on.
pub(super) fn line_of(doc: &roxmltree::Document, node: roxmltree::Node) -> usize {
    doc.text_pos_at(node.range().start).row as usize
}

pub(super) fn children<'a, 'i>(
    node: roxmltree::Node<'a, 'i>,
    tag: &'static str,
) -> impl Iterator<Item = roxmltree::Node<'a, 'i>> {
    node.children().filter(move |n| n.is_element() && n.tag_name().name() == tag)
}

fn text_of(node: roxmltree::Node) -> String {
    node.text().unwrap_or("").trim().to_string()
}

fn required(
    node: roxmltree::Node,
    tag: &'static str,
    error: &impl Fn(roxmltree::Node, String) -> BelError,
) -> Result<String> {
    children(node, tag)
        .next()
        .map(text_of)
        .filter(|s| !s.is_empty())
        .ok_or_else(|| error(node, format!("<{}> has no <{tag}>", node.tag_name().name())))
}

/// A table entry: finite and non-negative, the only values a CPT can hold.
pub(super) fn probability(text: &str) -> Option<f64> {
    text.parse::<f64>().ok().filter(|p| p.is_finite() && *p >= 0.0)
}

/// A name with the line it was read on.
pub(super) type Named = (String, usize);

pub(super) struct RawVariable {
    pub name: String,
    pub line: usize,
    pub states: Vec<Named>,
}

/// One table block: the child, its parents in the table's order (first slowest) and the
/// entries in [`Cpt`]'s layout.
pub(super) struct RawCpt {
    pub line: usize,
    pub child: Named,
    pub parents: Vec<Named>,
    pub values: Vec<f64>,
    pub values_line: usize,
}

/// A file as read, before names become indices.
pub(super) struct RawFile {
    pub name: String,
    /// What the format calls a table block, for errors (`DEFINITION`, `potential`).
    pub block: &'static str,
    pub variables: Vec<RawVariable>,
    pub cpts: Vec<RawCpt>,
}

impl RawFile {
    /// Names to indices, with every check that needs the whole file, so that the network
    /// keeps the invariants documented on [`BayesNet`].
    pub(super) fn resolve(self, source: &str) -> Result<BayesNet> {
        let error = |line: usize, what: String| invalid(format!("{source}:{line}: {what}"));
        let block = self.block;
        let mut index = HashMap::new();
        let mut variables = Vec::with_capacity(self.variables.len());
        for v in &self.variables {
            if let Some(&i) = index.get(v.name.as_str()) {
                let first: &RawVariable = &self.variables[i];
                return Err(error(
                    v.line,
                    format!("variable {} is declared twice (first at line {})", v.name, first.line),
                ));
            }
            if v.states.is_empty() {
                return Err(error(v.line, format!("variable {} has no states", v.name)));
            }
            for (i, (s, line)) in v.states.iter().enumerate() {
                if v.states[..i].iter().any(|(t, _)| t == s) {
                    return Err(error(*line, format!("variable {} lists state {s} twice", v.name)));
                }
            }
            index.insert(v.name.as_str(), variables.len());
            variables
                .push(Variable { name: v.name.clone(), states: v.states.iter().map(|(s, _)| s.clone()).collect() });
        }
        let lookup = |(name, line): &Named| {
            index.get(name.as_str()).copied().ok_or_else(|| error(*line, format!("unknown variable {name}")))
        };
        let mut cpts: Vec<Option<(Cpt, usize)>> = vec![None; variables.len()];
        for c in &self.cpts {
            let child = lookup(&c.child)?;
            let name = &variables[child].name;
            if let Some((_, first)) = &cpts[child] {
                return Err(error(c.line, format!("second {block} for {name} (first at line {first})")));
            }
            let parents = c.parents.iter().map(lookup).collect::<Result<Vec<_>>>()?;
            for (i, (&p, (parent, line))) in parents.iter().zip(&c.parents).enumerate() {
                if p == child || parents[..i].contains(&p) {
                    return Err(error(
                        *line,
                        format!("{block} of {name}: parent {parent} is repeated or is the child"),
                    ));
                }
            }
            let k = variables[child].states.len();
            let configs: usize = parents.iter().map(|&p| variables[p].states.len()).product();
            if c.values.len() != configs * k {
                return Err(error(
                    c.values_line,
                    format!(
                        "{block} of {name} has {} entries, expected {} ({k} states x {configs} parent configurations)",
                        c.values.len(),
                        configs * k
                    ),
                ));
            }
            for (config, row) in c.values.chunks_exact(k).enumerate() {
                let sum: f64 = row.iter().sum();
                if (sum - 1.0).abs() > ROW_SUM_TOLERANCE {
                    let states = parent_states(config, &parents, &variables);
                    return Err(error(
                        c.values_line,
                        format!("{block} of {name}: the row for ({states}) sums to {sum}, not 1"),
                    ));
                }
            }
            cpts[child] = Some((Cpt { child, parents, table: c.values.clone() }, c.line));
        }
        let mut lines = Vec::with_capacity(variables.len());
        let cpts = cpts
            .into_iter()
            .zip(&self.variables)
            .map(|(c, v)| {
                let (cpt, line) = c.ok_or_else(|| error(v.line, format!("variable {} has no {block}", v.name)))?;
                lines.push(line);
                Ok(cpt)
            })
            .collect::<Result<Vec<_>>>()?;
        let net = BayesNet { name: self.name, variables, cpts };
        if let Some(cycle) = net.find_cycle() {
            let names: Vec<&str> = cycle.iter().chain(&cycle[..1]).map(|&v| net.variables[v].name.as_str()).collect();
            return Err(error(lines[cycle[0]], format!("the graph has a cycle: {}", names.join(" -> "))));
        }
        Ok(net)
    }
}

/// `P1=s1, P2=s2` for a row of a table over `parents` (the last parent fastest).
fn parent_states(mut config: usize, parents: &[usize], variables: &[Variable]) -> String {
    let mut states = Vec::with_capacity(parents.len());
    for &p in parents.iter().rev() {
        let v = &variables[p];
        states.push(format!("{}={}", v.name, v.states[config % v.states.len()]));
        config /= v.states.len();
    }
    states.reverse();
    states.join(", ")
}

/// The network as XMLBIF 0.3, its tables in the layout this reader takes (the child fastest,
/// then the last `GIVEN`), numbers in Rust's shortest round-trip form and names escaped for
/// XML. Errors on a network that breaks an invariant of [`BayesNet`].
pub fn write(net: &BayesNet) -> Result<String> {
    use std::fmt::Write;
    net.validate()?;
    let esc = |s: &str| {
        s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;").replace('\'', "&apos;")
    };
    let mut out = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<BIF VERSION=\"0.3\">\n<NETWORK>\n");
    // Writing to a String cannot fail.
    let _ = writeln!(out, "<NAME>{}</NAME>", esc(&net.name));
    for v in &net.variables {
        let _ = writeln!(out, "<VARIABLE TYPE=\"nature\">\n  <NAME>{}</NAME>", esc(&v.name));
        for s in &v.states {
            let _ = writeln!(out, "  <OUTCOME>{}</OUTCOME>", esc(s));
        }
        out.push_str("</VARIABLE>\n");
    }
    for cpt in &net.cpts {
        let _ = writeln!(out, "<DEFINITION>\n  <FOR>{}</FOR>", esc(&net.variables[cpt.child].name));
        for &p in &cpt.parents {
            let _ = writeln!(out, "  <GIVEN>{}</GIVEN>", esc(&net.variables[p].name));
        }
        let table: Vec<String> = cpt.table.iter().map(f64::to_string).collect();
        let _ = writeln!(out, "  <TABLE>{}</TABLE>\n</DEFINITION>", table.join(" "));
    }
    out.push_str("</NETWORK>\n</BIF>\n");
    Ok(out)
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::pgm::infer::elimination;
    use crate::pgm::io::bif;

    pub(crate) fn data(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bayesian-networks").join(name)
    }

    /// Asserts that `net` is `reference` up to the order of variables (matched by name): same
    /// states in the same order, same parents in the same order, tables within 1e-12, and the
    /// same posterior marginals within 1e-12.
    pub(crate) fn assert_same_network(net: &BayesNet, reference: &BayesNet) {
        assert_eq!(net.variables.len(), reference.variables.len());
        let to_net: Vec<usize> = reference.variables.iter().map(|v| net.variable_index(&v.name).unwrap()).collect();
        for (r, &n) in to_net.iter().enumerate() {
            let name = &reference.variables[r].name;
            assert_eq!(net.variables[n].states, reference.variables[r].states, "{name}");
            let parents: Vec<usize> = reference.cpts[r].parents.iter().map(|&p| to_net[p]).collect();
            assert_eq!(net.cpts[n].parents, parents, "parents of {name}");
            let (a, b) = (&net.cpts[n].table, &reference.cpts[r].table);
            assert_eq!(a.len(), b.len(), "{name}");
            assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-12), "table of {name}: {a:?} vs {b:?}");
        }
        let got = elimination::posteriors(net, &[]).unwrap().marginals;
        let want = elimination::posteriors(reference, &[]).unwrap().marginals;
        for (r, &n) in to_net.iter().enumerate() {
            let close = got[n].iter().zip(&want[r]).all(|(x, y)| (x - y).abs() <= 1e-12);
            assert!(close, "marginal of {}: {:?} vs {:?}", reference.variables[r].name, got[n], want[r]);
        }
    }

    #[test]
    fn reads_dog_in_the_published_order_and_its_marginals_sum_to_1() {
        let net = read(&data("xmlbif/dog.bifxml")).unwrap();
        assert_eq!(net.name, "Dog-Problem");
        assert_eq!(net.variables.len(), 5);
        let dog_out = net.variable_index("dog-out").unwrap();
        let parents: Vec<&str> = net.cpts[dog_out].parents.iter().map(|&p| net.variables[p].name.as_str()).collect();
        assert_eq!(parents, ["bowel-problem", "family-out"]);
        // Charniak's numbers: P(dog-out | family-out, no bowel problem) = 0.9, P(dog-out | family
        // in, bowel problem) = 0.97, so the last GIVEN (family-out) varies faster.
        assert_eq!(net.cpts[dog_out].table, [0.99, 0.01, 0.97, 0.03, 0.9, 0.1, 0.3, 0.7]);
        for m in elimination::posteriors(&net, &[]).unwrap().marginals {
            assert!((m.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{m:?}");
        }
    }

    /// aGrUM's alarm and insurance do not follow their own `GIVEN` order: every table is laid
    /// out over the parents in the order of the bnlearn BIF (the last one fastest), and where
    /// the file lists the `GIVEN`s in another order, read to the letter the table belongs to
    /// other parent states. Some rows are also rounded differently from the BIF.
    fn check_against_bif(name: &str, rounding: &[(&str, &str)], reordered: &[&str]) {
        let path = data(&format!("xmlbif/{name}.bifxml"));
        let mut text = std::fs::read_to_string(&path).unwrap();
        for (published, bif) in rounding {
            assert!(text.contains(published), "{name}: {published}");
            text = text.replace(published, bif);
        }
        let mut net = parse(&text, name).unwrap();
        let reference = bif::read(&data(&format!("{name}.bif"))).unwrap();
        let mut differ = Vec::new();
        for (r, v) in reference.variables.iter().enumerate() {
            let n = net.variable_index(&v.name).unwrap();
            let in_bif_order: Vec<usize> = reference.cpts[r]
                .parents
                .iter()
                .map(|&p| net.variable_index(&reference.variables[p].name).unwrap())
                .collect();
            let (mut given, mut sorted) = (net.cpts[n].parents.clone(), in_bif_order.clone());
            if given != in_bif_order {
                differ.push(v.name.as_str());
                given.sort_unstable();
                sorted.sort_unstable();
                assert_eq!(given, sorted, "{name}: parents of {}", v.name);
                net.cpts[n].parents = in_bif_order;
            }
        }
        assert_eq!(differ, reordered, "{name}");
        net.name = reference.name.clone();
        assert_same_network(&net, &reference);
    }

    #[test]
    fn alarm_is_the_bif_network_with_its_tables_over_the_bif_parent_order() {
        let third = ("0.333333 ", "0.3333333 ");
        let reordered = ["HREKG", "HRSAT", "PVSAT", "PRESS", "VENTTUBE", "VENTLUNG", "CATECHOL", "CO", "BP"];
        check_against_bif("alarm", &[third], &reordered);
    }

    #[test]
    fn insurance_is_the_bif_network_with_its_tables_over_the_bif_parent_order() {
        let row = ("0.98 0.01 0.009985 5e-05", "9.799657e-01 9.999650e-03 9.984651e-03 4.999825e-05");
        let reordered = [
            "GoodStudent",
            "VehicleYear",
            "ThisCarDam",
            "Accident",
            "MakeModel",
            "DrivQuality",
            "SeniorTrain",
            "ThisCarCost",
            "Theft",
            "PropCost",
            "OtherCarCost",
            "MedCost",
            "Cushioning",
            "DrivHist",
        ];
        check_against_bif("insurance", &[row], &reordered);
    }

    #[test]
    fn the_published_alarm_and_insurance_fail_the_row_sum_check() {
        let err = read(&data("xmlbif/alarm.bifxml")).unwrap_err().to_string();
        assert!(
            err.contains(
                "alarm.bifxml:347: DEFINITION of HREKG: the row for (HR=LOW, ERRCAUTER=TRUE) sums to 0.999999"
            ),
            "{err}"
        );
        let err = read(&data("xmlbif/insurance.bifxml")).unwrap_err().to_string();
        // The row meant is (Accident=Mild, RuggedAuto=Football): see check_against_bif. The BIF's
        // 0.9799657, 0.0099997, ... sum to 1; the file rounds them to 0.98, 0.01, 0.009985, 5e-05.
        let want = "insurance.bifxml:355: DEFINITION of OtherCarCost: the row for (RuggedAuto=Football, Accident=None) \
                    sums to 1.000035";
        assert!(err.contains(want), "{err}");
    }

    const HEAD: &str = "<?xml version=\"1.0\"?>\n<BIF VERSION=\"0.3\">\n<NETWORK>\n\
        <VARIABLE TYPE=\"nature\"><NAME>A</NAME><OUTCOME>x</OUTCOME><OUTCOME>y</OUTCOME></VARIABLE>\n\
        <VARIABLE TYPE=\"nature\"><NAME>B</NAME><OUTCOME>u</OUTCOME><OUTCOME>v</OUTCOME></VARIABLE>\n";
    const TAIL: &str = "</NETWORK>\n</BIF>\n";

    fn with(blocks: &str) -> String {
        format!("{HEAD}{blocks}{TAIL}")
    }

    #[test]
    fn skips_properties_comments_and_a_dtd() {
        let text = format!(
            "<?xml version=\"1.0\"?>\n<!DOCTYPE BIF [\n<!ELEMENT BIF ( NETWORK )*>\n]>\n{}",
            with(
                "<!-- c --><DEFINITION><FOR>B</FOR><GIVEN>A</GIVEN><PROPERTY>p</PROPERTY>\n\
                 <TABLE>0.5 0.5\n1<!-- c -->0</TABLE></DEFINITION>\n\
                 <DEFINITION><FOR>A</FOR><TABLE> 0.25 0.75 </TABLE></DEFINITION>\n"
            )
            .trim_start_matches("<?xml version=\"1.0\"?>\n")
        );
        let net = parse(&text, "t.xml").unwrap();
        assert_eq!(net.name, "");
        assert_eq!(net.cpts[1].parents, [0]);
        assert_eq!(net.cpts[1].table, [0.5, 0.5, 1.0, 0.0]);
        assert_eq!(net.cpts[0].table, [0.25, 0.75]);
    }

    #[test]
    fn errors_name_the_file_the_line_and_the_fault() {
        let a = "<DEFINITION><FOR>A</FOR><TABLE>0.2 0.8</TABLE></DEFINITION>\n";
        let b =
            |table: &str| format!("{a}<DEFINITION><FOR>B</FOR><GIVEN>A</GIVEN><TABLE>{table}</TABLE></DEFINITION>\n");
        let cases = [
            (with(&b("0.5 0.5 0.4 0.5")), "bad.xml:7: DEFINITION of B: the row for (A=y) sums to 0.9, not 1"),
            (
                with(&b("0.5 0.5 0.5")),
                "bad.xml:7: DEFINITION of B has 3 entries, expected 4 (2 states x 2 parent configurations)",
            ),
            (with(&b("0.5 abc 0.5 0.5")), "bad.xml:7: 'abc' is not a probability"),
            (with(&b("1.5 -0.5 0.5 0.5")), "bad.xml:7: '-0.5' is not a probability"),
            (
                with(&format!("{a}<DEFINITION><FOR>B</FOR><GIVEN>C</GIVEN><TABLE>0.5 0.5</TABLE></DEFINITION>\n")),
                "bad.xml:7: unknown variable C",
            ),
            (with("<DEFINITION><FOR>C</FOR><TABLE>0.5 0.5</TABLE></DEFINITION>\n"), "bad.xml:6: unknown variable C"),
            (with(a), "bad.xml:5: variable B has no DEFINITION"),
            (with(&format!("{}{a}", b("1 0 0 1"))), "bad.xml:8: second DEFINITION for A (first at line 6)"),
            (
                with(&format!("{a}<DEFINITION><FOR>B</FOR><GIVEN>B</GIVEN><TABLE>1 0 0 1</TABLE></DEFINITION>\n")),
                "bad.xml:7: DEFINITION of B: parent B is repeated or is the child",
            ),
            (
                with(
                    "<DEFINITION><FOR>A</FOR><GIVEN>B</GIVEN><TABLE>1 0 0 1</TABLE></DEFINITION>\n\
                     <DEFINITION><FOR>B</FOR><GIVEN>A</GIVEN><TABLE>1 0 0 1</TABLE></DEFINITION>\n",
                ),
                "bad.xml:7: the graph has a cycle: B -> A -> B",
            ),
            (with(&format!("{a}<DEFINITION><FOR>B</FOR>\n<TABLE>0.5 0.5</DEFINITION>\n")), "bad.xml:8: malformed XML"),
            (
                with(&format!("{a}<DEFINITION><FOR>B</FOR></DEFINITION>\n")),
                "bad.xml:7: <DEFINITION> of B has no <TABLE>",
            ),
            (with("<DEFINITION><TABLE>1</TABLE></DEFINITION>\n"), "bad.xml:6: <DEFINITION> has no <FOR>"),
            (
                with("<VARIABLE TYPE=\"nature\"><NAME>A</NAME><OUTCOME>z</OUTCOME></VARIABLE>\n"),
                "bad.xml:6: variable A is declared twice (first at line 4)",
            ),
            (
                with("<VARIABLE TYPE=\"nature\"><NAME>C</NAME>\n<OUTCOME>z</OUTCOME><OUTCOME>z</OUTCOME></VARIABLE>\n"),
                "bad.xml:7: variable C lists state z twice",
            ),
            (with("<VARIABLE TYPE=\"nature\"><NAME>C</NAME></VARIABLE>\n"), "bad.xml:6: variable C has no states"),
            (
                with("<VARIABLE TYPE=\"nature\"><OUTCOME>z</OUTCOME></VARIABLE>\n"),
                "bad.xml:6: <VARIABLE> has no <NAME>",
            ),
            (
                with("<VARIABLE TYPE=\"decision\"><NAME>D</NAME><OUTCOME>z</OUTCOME></VARIABLE>\n"),
                "bad.xml:6: variable D: TYPE=\"decision\" is not supported (only nature)",
            ),
            ("<?xml version=\"1.0\"?>\n<NET/>\n".to_string(), "bad.xml:2: expected a <BIF> document, found <NET>"),
            ("<BIF>\n</BIF>\n".to_string(), "bad.xml:1: <BIF> has no <NETWORK>"),
        ];
        for (text, want) in cases {
            let got = parse(&text, "bad.xml").unwrap_err().to_string();
            assert!(got.contains(want), "expected {want:?} in {got:?} for\n{text}");
        }
    }

    #[test]
    fn read_names_a_missing_file() {
        let err = read(Path::new("/nonexistent/x.bifxml")).unwrap_err().to_string();
        assert!(err.contains("/nonexistent/x.bifxml"), "{err}");
    }
}

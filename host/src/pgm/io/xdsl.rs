//! GeNIe / SMILE's XDSL, the XML format of BayesFusion's tools:
//!
//! ```text
//! <smile version="1.0" id="asia"><nodes>
//!   <cpt id="smoke"><state id="yes" /><state id="no" /><probabilities>0.5 0.5</probabilities></cpt>
//!   <cpt id="bronc"><state id="yes" /><state id="no" /><parents>smoke</parents>
//!     <probabilities>0.6 0.4 0.3 0.7</probabilities></cpt>
//!   <deterministic id="d"><state id="a" /><state id="b" /><parents>smoke</parents>
//!     <resultingstates>b a</resultingstates></deterministic>
//! </nodes><extensions>...</extensions></smile>
//! ```
//!
//! `probabilities` list the node's states fastest and the last of the `parents` next (GeNIe's
//! convention; pyAgrum 3.3's XDSL writer puts the first parent next instead, so its files of
//! nodes with several parents read differently here and in GeNIe), which is
//! [`crate::pgm::Cpt`]'s layout, so tables are taken as they are; a `deterministic` node's
//! `resultingstates` (one state per parent configuration) become one-hot rows. Other node kinds
//! (noisy-MAX, equations, decisions, utilities) are refused by name; `extensions` (the
//! diagram's layout) and comments are skipped. The checks shared with XMLBIF and Hugin are
//! [`crate::pgm::io::xmlbif`]'s.

use std::path::Path;

use crate::pgm::io::xmlbif::{RawCpt, RawFile, RawVariable, children, document, line_of, probability};
use crate::pgm::model::network::BayesNet;
use crate::runtime::{Result, invalid};

/// Reads an XDSL file; errors name the file and line.
pub fn read(path: &Path) -> Result<BayesNet> {
    let text = crate::pgm::io::source::read_text(path)?;
    parse(&text, &path.display().to_string())
}

/// Parses XDSL text; `source` names it in errors (`source:line: what is wrong`).
pub fn parse(text: &str, source: &str) -> Result<BayesNet> {
    let doc = document(text, source, "smile")?;
    let line = |node: roxmltree::Node| line_of(&doc, node);
    let error = |node: roxmltree::Node, what: String| invalid(format!("{source}:{}: {what}", line(node)));
    let root = doc.root_element();
    let nodes = children(root, "nodes").next().ok_or_else(|| error(root, "<smile> has no <nodes>".into()))?;
    let name = root.attribute("id").unwrap_or("").to_string();
    let mut file = RawFile { name, block: "cpt", variables: Vec::new(), cpts: Vec::new() };
    let words = |n: Option<roxmltree::Node>| -> Vec<String> {
        n.and_then(|n| n.text()).map(|t| t.split_whitespace().map(str::to_string).collect()).unwrap_or_default()
    };
    for node in nodes.children().filter(roxmltree::Node::is_element) {
        let kind = node.tag_name().name();
        let id = node.attribute("id").ok_or_else(|| error(node, format!("<{kind}> has no id")))?.to_string();
        if kind != "cpt" && kind != "deterministic" {
            return Err(error(
                node,
                format!("node {id}: <{kind}> nodes are not supported (only cpt and deterministic)"),
            ));
        }
        let states: Vec<(String, usize)> =
            children(node, "state").map(|s| (s.attribute("id").unwrap_or("").to_string(), line(s))).collect();
        let parents_node = children(node, "parents").next();
        let parents: Vec<(String, usize)> =
            words(parents_node).into_iter().map(|p| (p, parents_node.map_or(line(node), line))).collect();
        let values = if kind == "cpt" {
            let table = children(node, "probabilities")
                .next()
                .ok_or_else(|| error(node, format!("cpt {id} has no <probabilities>")))?;
            words(Some(table))
                .iter()
                .map(|t| probability(t).ok_or_else(|| error(table, format!("'{t}' is not a probability"))))
                .collect::<Result<Vec<_>>>()?
        } else {
            let result = children(node, "resultingstates")
                .next()
                .ok_or_else(|| error(node, format!("deterministic {id} has no <resultingstates>")))?;
            let mut rows = Vec::new();
            for s in words(Some(result)) {
                let k = states.iter().position(|(n, _)| *n == s).ok_or_else(|| {
                    error(result, format!("deterministic {id}: resulting state {s:?} is not one of its states"))
                })?;
                rows.extend((0..states.len()).map(|j| if j == k { 1.0 } else { 0.0 }));
            }
            rows
        };
        let values_line = line(node);
        file.variables.push(RawVariable { name: id.clone(), line: line(node), states });
        file.cpts.push(RawCpt { line: line(node), child: (id, line(node)), parents, values, values_line });
    }
    file.resolve(source)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// GeNIe's convention, the last parent fastest after the node's own states: in GeNIe
    /// 2.1's own TakeUmbrellaProblem example a utility over (Weather, Umbrella) lists
    /// `80 0 90 100`, which only reads sensibly as (Rain, Take), (Rain, DoNotTake), (NoRain,
    /// Take), (NoRain, DoNotTake). Here a CPT laid out the same way: P(Wet | Rain, Sprinkler).
    #[test]
    fn tables_are_read_with_the_last_parent_fastest() {
        let text = r#"<?xml version="1.0" encoding="UTF-8"?>
<smile version="1.0" id="lawn" numsamples="10000" discsamples="10000">
  <nodes>
    <cpt id="Rain"><state id="yes" /><state id="no" /><probabilities>0.2 0.8</probabilities></cpt>
    <cpt id="Sprinkler"><state id="on" /><state id="off" /><probabilities>0.4 0.6</probabilities></cpt>
    <cpt id="Wet">
      <state id="wet" /><state id="dry" />
      <parents>Rain Sprinkler</parents>
      <probabilities>0.99 0.01 0.8 0.2 0.9 0.1 0.05 0.95</probabilities>
    </cpt>
  </nodes>
  <extensions><genie version="1.0" app="GeNIe" name="lawn"><node id="Wet"><name>Wet</name></node></genie></extensions>
</smile>"#;
        let net = parse(text, "lawn.xdsl").unwrap();
        assert_eq!(net.name, "lawn");
        let wet = net.variable_index("Wet").unwrap();
        let jt = crate::pgm::infer::junction_tree::JunctionTree::build(&net).unwrap();
        let p = |rain: &str, sprinkler: &str| {
            jt.calibrate(&[("Rain", rain), ("Sprinkler", sprinkler)]).unwrap().marginals[wet][0]
        };
        assert!((p("yes", "on") - 0.99).abs() < 1e-12);
        assert!((p("yes", "off") - 0.8).abs() < 1e-12);
        assert!((p("no", "on") - 0.9).abs() < 1e-12);
        assert!((p("no", "off") - 0.05).abs() < 1e-12);
    }

    #[test]
    fn deterministic_nodes_and_errors() {
        let head = "<smile version=\"1.0\" id=\"t\"><nodes>\n<cpt id=\"A\"><state id=\"x\" /><state id=\"y\" /><probabilities>0.3 0.7</probabilities></cpt>\n";
        let net = parse(
            &format!("{head}<deterministic id=\"D\"><state id=\"u\" /><state id=\"v\" /><parents>A</parents><resultingstates>v u</resultingstates></deterministic>\n</nodes></smile>"),
            "t.xdsl",
        )
        .unwrap();
        assert_eq!(net.cpts[1].table, vec![0.0, 1.0, 1.0, 0.0]);
        let e = |body: &str| parse(&format!("{head}{body}\n</nodes></smile>"), "t.xdsl").unwrap_err().to_string();
        assert!(e("<noisymax id=\"N\"><state id=\"a\" /></noisymax>").contains("t.xdsl:3: node N: <noisymax>"));
        assert!(e("<cpt id=\"B\"><state id=\"a\" /><state id=\"b\" /><parents>Z</parents><probabilities>0.5 0.5</probabilities></cpt>").contains("Z"));
        assert!(
            e("<cpt id=\"B\"><state id=\"a\" /><state id=\"b\" /><probabilities>0.5 x</probabilities></cpt>")
                .contains("'x'")
        );
        assert!(parse("<BIF/>", "t.xdsl").unwrap_err().to_string().contains("<smile>"));
    }
}

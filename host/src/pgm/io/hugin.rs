//! The Hugin `.net` language with conditional Gaussian (CG) nodes, read into a [`ClgNet`]:
//!
//! ```text
//! net { name = "incinerator"; }
//! node B { states = ( "stable" "unstable" ); }
//! continuous node E { label = "filter efficiency"; }
//! continuous node D { }
//! potential ( B ) { data = ( 0.85 0.15 ); }
//! potential ( E | F W ) { data = ( ( normal ( -3.9, 2e-05 ) normal ( -3.2, 2e-05 ) )
//!                                  ( normal ( -0.4, 0.0001 ) normal ( -0.5, 0.0001 ) ) ); }
//! potential ( D | W B E ) { data = ( ( normal ( 6.5 + 1 * E, 0.03 ) ... ) ... ); }
//! ```
//!
//! `node` and `discrete node` declare discrete nodes (their `states` are required),
//! `continuous node` a continuous one. A discrete potential's `data` is as in
//! [`crate::pgm::io::hugin`]: the first parent outermost, the child's distribution innermost. A
//! continuous potential lists its discrete and continuous parents in any mix; its `data` holds
//! one `normal ( mean, variance )` per state of the discrete parents, in the order listed with
//! the first outermost (the layout of [`crate::pgm::ContinuousNode::table`]), where `mean` is linear
//! in the continuous parents (`a + b * Y - c * Z`, with `b * Y`, `Y * b`, `Y` and `-Y` all
//! accepted) and the second argument is a **variance**, as in Hugin. Attributes other than
//! `states` and `data` are skipped, and `%` starts a comment to the end of the line. Decision and
//! utility nodes and OOBN classes are refused. The plain discrete reader
//! [`crate::pgm::io::hugin`] still refuses continuous nodes; this one reads discrete files too.

use std::path::Path;

use crate::pgm::io::tokens::quoted;
use crate::pgm::model::clg::{ClgNet, ContinuousNode, LinearGaussian};
use crate::pgm::model::network::{BayesNet, Cpt, Variable};
use crate::runtime::{Result, invalid};

/// Reads a Hugin `.net` file that may have CG nodes; errors name the file and line.
pub fn read(path: &Path) -> Result<ClgNet> {
    let text = crate::pgm::io::source::read_text(path)?;
    parse(&text, &path.display().to_string())
}

/// Parses Hugin `.net` text with CG nodes; `source` names it in errors (`source:line: ...`).
pub fn parse(text: &str, source: &str) -> Result<ClgNet> {
    let tokens = tokenize(text).map_err(|(line, what)| invalid(format!("{source}:{line}: {what}")))?;
    let mut p = Parser { tokens, pos: 0 };
    let net = p.file().map_err(|(line, what)| invalid(format!("{source}:{line}: {what}")))?;
    net.validate()
        .map_err(|e| invalid(format!("{source}: {}", e.to_string().trim_start_matches("invalid input: "))))?;
    Ok(net)
}

type Plain<T> = std::result::Result<T, (usize, String)>;

/// A token and its line.
type Spanned = (Tok, usize);

#[derive(Clone, Debug, PartialEq)]
enum Tok {
    Word(String),
    Quoted(String),
    Punct(char),
}

/// As an error message quotes it.
impl std::fmt::Display for Tok {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Tok::Word(w) => write!(f, "{w}"),
            Tok::Quoted(q) => write!(f, "\"{q}\""),
            Tok::Punct(c) => write!(f, "'{c}'"),
        }
    }
}

const PUNCT: &str = "{}()=;|,*+-";

fn tokenize(text: &str) -> Plain<Vec<Spanned>> {
    let chars: Vec<char> = text.chars().collect();
    let mut tokens = Vec::new();
    let (mut i, mut line) = (0, 1);
    while i < chars.len() {
        let c = chars[i];
        if c == '\n' {
            line += 1;
            i += 1;
        } else if c.is_whitespace() {
            i += 1;
        } else if c == '%' {
            while i < chars.len() && chars[i] != '\n' {
                i += 1;
            }
        } else if c == '"' {
            let start = i + 1;
            let end =
                (start..chars.len()).find(|&j| chars[j] == '"').ok_or((line, "unterminated quoted string".into()))?;
            let s: String = chars[start..end].iter().collect();
            line += s.matches('\n').count();
            tokens.push((Tok::Quoted(s), line));
            i = end + 1;
        } else if PUNCT.contains(c) {
            tokens.push((Tok::Punct(c), line));
            i += 1;
        } else {
            let start = i;
            while i < chars.len() {
                let d = chars[i];
                // A sign inside a number's exponent (`1e-05`) belongs to the number.
                let exponent_sign = (d == '+' || d == '-')
                    && i > start
                    && matches!(chars[i - 1], 'e' | 'E')
                    && chars[start].is_ascii_digit() | (chars[start] == '.');
                if d.is_whitespace() || d == '"' || d == '%' || (PUNCT.contains(d) && !exponent_sign) {
                    break;
                }
                i += 1;
            }
            tokens.push((Tok::Word(chars[start..i].iter().collect()), line));
        }
    }
    Ok(tokens)
}

struct Parser {
    tokens: Vec<Spanned>,
    pos: usize,
}

enum Kind {
    Discrete(Vec<String>),
    Continuous,
}

struct Potential {
    line: usize,
    child: String,
    parents: Vec<String>,
    data: Vec<Spanned>,
}

impl Parser {
    fn line(&self) -> usize {
        self.tokens.get(self.pos).or(self.tokens.last()).map_or(1, |t| t.1)
    }

    fn next(&mut self, expected: &str) -> Plain<Spanned> {
        let t = self
            .tokens
            .get(self.pos)
            .cloned()
            .ok_or((self.line(), format!("unexpected end of file, expected {expected}")))?;
        self.pos += 1;
        Ok(t)
    }

    fn expect(&mut self, c: char) -> Plain<()> {
        match self.next(&format!("'{c}'"))? {
            (Tok::Punct(d), _) if d == c => Ok(()),
            (t, line) => Err((line, format!("expected '{c}', found {t}"))),
        }
    }

    fn word(&mut self, expected: &str) -> Plain<String> {
        match self.next(expected)? {
            (Tok::Word(w), _) => Ok(w),
            (t, line) => Err((line, format!("expected {expected}, found {t}"))),
        }
    }

    fn peek_is(&self, t: &Tok) -> bool {
        self.tokens.get(self.pos).is_some_and(|(u, _)| u == t)
    }

    /// `{ key = value; ... }`, each value's tokens up to its `;` (parentheses kept).
    fn attributes(&mut self) -> Plain<Vec<(String, Vec<Spanned>)>> {
        self.expect('{')?;
        let mut out = Vec::new();
        while !self.peek_is(&Tok::Punct('}')) {
            let key = self.word("an attribute name or '}'")?;
            self.expect('=')?;
            let mut value = Vec::new();
            let mut depth = 0usize;
            loop {
                let t = self.next(&format!("';' ending attribute {key}"))?;
                match t.0 {
                    Tok::Punct('(') => depth += 1,
                    Tok::Punct(')') => depth = depth.checked_sub(1).ok_or((t.1, format!("unbalanced ')' in {key}")))?,
                    Tok::Punct(';') if depth == 0 => break,
                    _ => {}
                }
                value.push(t);
            }
            out.push((key, value));
        }
        self.pos += 1;
        Ok(out)
    }

    fn file(&mut self) -> Plain<ClgNet> {
        let mut name = String::new();
        let mut nodes: Vec<(String, Kind, usize)> = Vec::new();
        let mut potentials = Vec::new();
        while let Some((t, line)) = self.tokens.get(self.pos).cloned() {
            self.pos += 1;
            let word = match &t {
                Tok::Word(w) => w.as_str(),
                _ => return Err((line, format!("expected net, node or potential, found {t}"))),
            };
            match word {
                "net" => {
                    for (key, value) in self.attributes()? {
                        if let (true, Some((Tok::Quoted(s) | Tok::Word(s), _))) = (key == "name", value.first()) {
                            name = s.clone();
                        }
                    }
                }
                "node" | "discrete" | "continuous" => {
                    if word != "node" && self.word("'node'")? != "node" {
                        return Err((line, format!("expected 'node' after '{word}'")));
                    }
                    let node = self.word("a node name")?;
                    let attributes = self.attributes()?;
                    let kind = if word == "continuous" {
                        Kind::Continuous
                    } else {
                        let states = attributes
                            .iter()
                            .find(|(k, _)| k == "states")
                            .ok_or((line, format!("discrete node {node} has no states")))?;
                        Kind::Discrete(
                            states
                                .1
                                .iter()
                                .filter_map(|(t, _)| match t {
                                    Tok::Quoted(s) | Tok::Word(s) => Some(s.clone()),
                                    _ => None,
                                })
                                .collect(),
                        )
                    };
                    if nodes.iter().any(|(n, _, _)| *n == node) {
                        return Err((line, format!("node {node} is declared twice")));
                    }
                    nodes.push((node, kind, line));
                }
                "potential" => {
                    self.expect('(')?;
                    let child = self.word("the potential's node")?;
                    let mut parents = Vec::new();
                    if self.peek_is(&Tok::Punct('|')) {
                        self.pos += 1;
                        while !self.peek_is(&Tok::Punct(')')) {
                            parents.push(self.word("a parent name or ')'")?);
                        }
                    }
                    self.expect(')')?;
                    let data = self
                        .attributes()?
                        .into_iter()
                        .find(|(k, _)| k == "data")
                        .map(|(_, v)| v)
                        .ok_or((line, format!("the potential of {child} has no data")))?;
                    potentials.push(Potential { line, child, parents, data });
                }
                "decision" | "utility" | "function" => {
                    return Err((line, format!("{word} nodes are not supported: only chance nodes")));
                }
                "class" => return Err((line, "object-oriented 'class' networks are not supported".into())),
                _ => return Err((line, format!("expected net, node or potential, found '{word}'"))),
            }
        }
        resolve(name, nodes, potentials)
    }
}

fn resolve(name: String, nodes: Vec<(String, Kind, usize)>, potentials: Vec<Potential>) -> Plain<ClgNet> {
    let mut variables = Vec::new();
    let mut cnames = Vec::new();
    for (n, kind, _) in &nodes {
        match kind {
            Kind::Discrete(states) => variables.push(Variable { name: n.clone(), states: states.clone() }),
            Kind::Continuous => cnames.push(n.clone()),
        }
    }
    let dindex = |n: &str| variables.iter().position(|v| v.name == n);
    let cindex = |n: &str| cnames.iter().position(|c| c == n);
    let mut cpts: Vec<Option<Cpt>> = vec![None; variables.len()];
    let mut continuous: Vec<Option<ContinuousNode>> = vec![None; cnames.len()];
    for p in potentials {
        let line = p.line;
        if let Some(i) = dindex(&p.child) {
            let parents = p
                .parents
                .iter()
                .map(|q| match (dindex(q), cindex(q)) {
                    (Some(d), _) => Ok(d),
                    (None, Some(_)) => Err((line, format!("discrete node {} has the continuous parent {q}", p.child))),
                    _ => Err((line, format!("potential of {}: unknown parent {q}", p.child))),
                })
                .collect::<Plain<Vec<_>>>()?;
            let table = p
                .data
                .iter()
                .filter(|(t, _)| !matches!(t, Tok::Punct('(' | ')')))
                .map(|(t, l)| match t {
                    Tok::Word(w) => {
                        w.parse::<f64>().map_err(|_| (*l, format!("data of {}: '{w}' is not a number", p.child)))
                    }
                    t => Err((*l, format!("data of {}: {t} is not a number", p.child))),
                })
                .collect::<Plain<Vec<_>>>()?;
            if cpts[i].replace(Cpt { child: i, parents, table }).is_some() {
                return Err((line, format!("{} has two potentials", p.child)));
            }
        } else if let Some(j) = cindex(&p.child) {
            let (mut dps, mut cps) = (Vec::new(), Vec::new());
            for q in &p.parents {
                match (dindex(q), cindex(q)) {
                    (Some(d), _) => dps.push(d),
                    (None, Some(c)) => cps.push(c),
                    _ => return Err((line, format!("potential of {}: unknown parent {q}", p.child))),
                }
            }
            let cp_names: Vec<&str> = cps.iter().map(|&c| cnames[c].as_str()).collect();
            let table = normals(&p.data, &p.child, &cp_names)?;
            let node = ContinuousNode { name: p.child.clone(), discrete_parents: dps, continuous_parents: cps, table };
            if continuous[j].replace(node).is_some() {
                return Err((line, format!("{} has two potentials", p.child)));
            }
        } else {
            return Err((line, format!("potential of undeclared node {}", p.child)));
        }
    }
    let missing = |n: &str| {
        let line = nodes.iter().find(|(m, _, _)| m == n).map_or(1, |x| x.2);
        (line, format!("node {n} has no potential"))
    };
    let cpts = cpts
        .into_iter()
        .enumerate()
        .map(|(i, c)| c.ok_or_else(|| missing(&variables[i].name)))
        .collect::<Plain<Vec<_>>>()?;
    let continuous = continuous
        .into_iter()
        .enumerate()
        .map(|(j, c)| c.ok_or_else(|| missing(&cnames[j])))
        .collect::<Plain<Vec<_>>>()?;
    Ok(ClgNet { name: name.clone(), discrete: BayesNet { name, variables, cpts }, continuous })
}

/// The `normal ( mean, variance )` entries of a CG potential's data, in order.
fn normals(data: &[Spanned], child: &str, parents: &[&str]) -> Plain<Vec<LinearGaussian>> {
    let mut out = Vec::new();
    let mut i = 0;
    let number = |t: &Spanned| match &t.0 {
        Tok::Word(w) => w.parse::<f64>().ok(),
        _ => None,
    };
    while i < data.len() {
        let (t, line) = &data[i];
        match t {
            Tok::Punct('(' | ')') => i += 1,
            Tok::Word(w) if w == "normal" => {
                let line = *line;
                let what = |s: &str| (line, format!("data of {child}: {s}"));
                if data.get(i + 1).map(|t| &t.0) != Some(&Tok::Punct('(')) {
                    return Err(what("expected '(' after normal"));
                }
                // The mean has no parentheses, so the first ')' closes this normal.
                let close = (i + 2..data.len())
                    .find(|&k| data[k].0 == Tok::Punct(')'))
                    .ok_or_else(|| what("normal ( mean, variance ) lacks its ')'"))?;
                let comma = (i + 2..close)
                    .find(|&k| data[k].0 == Tok::Punct(','))
                    .ok_or_else(|| what("normal ( mean, variance ) lacks its ','"))?;
                let (intercept, coefficients) = linear(&data[i + 2..comma], parents).map_err(|s| what(&s))?;
                let variance = match &data[comma + 1..close] {
                    [t] => number(t),
                    [(Tok::Punct('-'), _), t] => number(t).map(|x| -x),
                    _ => None,
                }
                .ok_or_else(|| what("the variance is not a number"))?;
                out.push(LinearGaussian { intercept, coefficients, variance });
                i = close + 1;
            }
            t => return Err((*line, format!("data of {child}: expected normal ( mean, variance ), found {t}"))),
        }
    }
    Ok(out)
}

/// `a + b * Y - c * Z ...` as an intercept and one coefficient per parent (0 when absent).
fn linear(tokens: &[Spanned], parents: &[&str]) -> std::result::Result<(f64, Vec<f64>), String> {
    let mut intercept = 0.0;
    let mut coefs = vec![0.0; parents.len()];
    let mut i = 0;
    if tokens.is_empty() {
        return Err("the mean is empty".into());
    }
    while i < tokens.len() {
        let mut sign = 1.0;
        while let Some(Tok::Punct(c @ ('+' | '-'))) = tokens.get(i).map(|t| &t.0) {
            if *c == '-' {
                sign = -sign;
            }
            i += 1;
        }
        // A term: factors joined by '*', at most one of them a parent.
        let mut value = sign;
        let mut var: Option<usize> = None;
        loop {
            match tokens.get(i).map(|t| &t.0) {
                Some(Tok::Word(w)) => {
                    if let Ok(x) = w.parse::<f64>() {
                        value *= x;
                    } else if let Some(p) = parents.iter().position(|p| p == w) {
                        if var.replace(p).is_some() {
                            return Err(format!("the mean multiplies two parents in one term ({w})"));
                        }
                    } else {
                        return Err(format!("the mean names {w}, which is not a continuous parent"));
                    }
                }
                Some(t) => return Err(format!("the mean has {t} where a number or parent belongs")),
                None => return Err("the mean ends where a number or parent belongs".to_string()),
            }
            i += 1;
            if tokens.get(i).map(|t| &t.0) == Some(&Tok::Punct('*')) {
                i += 1;
            } else {
                break;
            }
        }
        match var {
            Some(p) => coefs[p] += value,
            None => intercept += value,
        }
        match tokens.get(i).map(|t| &t.0) {
            None | Some(Tok::Punct('+' | '-')) => {}
            Some(t) => return Err(format!("the mean has {t} after a term")),
        }
    }
    Ok((intercept, coefs))
}

/// The network in the Hugin `.net` language this reader takes: discrete nodes with their
/// states, continuous nodes, a discrete potential's data nested by parent (the first
/// outermost), a CG potential's one `normal ( mean, variance )` per state of its discrete
/// parents, the mean written `a + b * Y - c * Z`. Numbers are Rust's shortest round-trip form.
/// Errors on a node name that is not an identifier (Hugin names are), a state or network name
/// with a double quote, and a network that breaks an invariant of [`ClgNet`].
pub fn write(net: &ClgNet) -> Result<String> {
    use std::fmt::Write;
    net.validate()?;
    fn ident(s: &str) -> Result<&str> {
        let mut chars = s.chars();
        let ok = chars.next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && chars.all(|c| c.is_ascii_alphanumeric() || c == '_');
        if ok {
            Ok(s)
        } else {
            Err(invalid(format!("Hugin node names are identifiers ([A-Za-z_][A-Za-z0-9_]*): {s:?} is not")))
        }
    }
    let quoted = |s: &str| quoted(s, "Hugin");
    let d = &net.discrete;
    let cards = d.cardinalities();
    let mut out = String::new();
    // Writing to a String cannot fail.
    let _ = writeln!(out, "net\n{{\n  name = {};\n}}", quoted(&net.name)?);
    for v in &d.variables {
        let states = v.states.iter().map(|s| quoted(s)).collect::<Result<Vec<_>>>()?;
        let _ = writeln!(out, "node {}\n{{\n  states = ( {} );\n}}", ident(&v.name)?, states.join(" "));
    }
    for c in &net.continuous {
        let _ = writeln!(out, "continuous node {}\n{{\n}}", ident(&c.name)?);
    }
    for cpt in &d.cpts {
        let child = &d.variables[cpt.child].name;
        let parents: Vec<&str> = cpt.parents.iter().map(|&p| d.variables[p].name.as_str()).collect();
        let dims: Vec<usize> = cpt.parents.iter().map(|&p| cards[p]).chain([cards[cpt.child]]).collect();
        let given = if parents.is_empty() { String::new() } else { format!(" | {}", parents.join(" ")) };
        let _ = writeln!(out, "potential ( {child}{given} )\n{{\n  data = {};\n}}", nested(&cpt.table, &dims));
    }
    for c in &net.continuous {
        let cparents: Vec<&str> = c.continuous_parents.iter().map(|&p| net.continuous[p].name.as_str()).collect();
        let dparents: Vec<&str> = c.discrete_parents.iter().map(|&p| d.variables[p].name.as_str()).collect();
        let all: Vec<&str> = dparents.iter().chain(&cparents).copied().collect();
        let given = if all.is_empty() { String::new() } else { format!(" | {}", all.join(" ")) };
        let normals: Vec<String> = c
            .table
            .iter()
            .map(|g| {
                let mut mean = g.intercept.to_string();
                for (b, y) in g.coefficients.iter().zip(&cparents) {
                    let sign = if b.is_sign_negative() { '-' } else { '+' };
                    let _ = write!(mean, " {sign} {} * {y}", b.abs());
                }
                format!("normal ( {mean}, {} )", g.variance)
            })
            .collect();
        let dims: Vec<usize> = c.discrete_parents.iter().map(|&p| cards[p]).collect();
        let _ = writeln!(out, "potential ( {}{given} )\n{{\n  data = {};\n}}", c.name, nested_items(&normals, &dims));
    }
    Ok(out)
}

/// Numbers in parentheses nested by `dims`, the first outermost: `((0.1 0.9) (0.2 0.8))`.
fn nested(values: &[f64], dims: &[usize]) -> String {
    let items: Vec<String> = values.iter().map(f64::to_string).collect();
    match dims.split_last() {
        Some((&last, outer)) => {
            let rows: Vec<String> = items.chunks(last.max(1)).map(|r| format!("( {} )", r.join(" "))).collect();
            nested_items(&rows, outer)
        }
        None => format!("( {} )", items.join(" ")),
    }
}

/// Items grouped in parentheses level by level of `dims` (the first outermost), the whole in
/// one pair more.
fn nested_items(items: &[String], dims: &[usize]) -> String {
    let mut level: Vec<String> = items.to_vec();
    for &k in dims.iter().skip(1).rev() {
        level = level.chunks(k.max(1)).map(|g| format!("( {} )", g.join(" "))).collect();
    }
    format!("( {} )", level.join(" "))
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str = "net\n{\n}\nnode A\n{\n  states = ( \"x\" \"y\" );\n}\n\
                        node B { states = (\"u\" \"v\"); label = \"b\"; position = (10 20); }\n\
                        potential ( A ) { data = ( 0.2 0.8 ); }\n";

    #[test]
    fn skips_comments_labels_and_other_attributes() {
        let text = format!(
            "{HEAD}% potential ( B ) {{ data = ( 1 0 ); }}\npotential ( B | A ) % the child innermost\n\
             {{ data = (( 0.5 0.5 ) % x\n ( 1 0 )); experience = ( 1 1 ); }}\n"
        );
        let net = parse(&text, "t.net").unwrap().discrete;
        assert_eq!(net.variables[1].states, ["u", "v"]);
        assert_eq!(net.cpts[1].parents, [0]);
        assert_eq!(net.cpts[1].table, [0.5, 0.5, 1.0, 0.0]);
        assert_eq!(net.cpts[0].table, [0.2, 0.8]);
    }

    /// The malformed discrete files the former discrete-only reader was tested on: each is an
    /// error that names the file and what is wrong.
    #[test]
    fn malformed_discrete_files_are_located_errors() {
        let cases = [
            (format!("{HEAD}potential ( B | A )\n{{\n  data = ((0.5 0.5)\n (0.4 0.5));\n}}\n"), "[0.4, 0.5]"),
            (format!("{HEAD}potential ( B | A ) {{ data = ((0.5 0.5)(0.5)); }}\n"), "B"),
            (format!("{HEAD}potential ( B | C ) {{ data = ((0.5 0.5)); }}\n"), "C"),
            (format!("{HEAD}potential ( B | A ) {{ data = ((0.5 abc)(1 0)); }}\n"), "abc"),
            (format!("{HEAD}potential ( B | A ) {{ data = ((1.5 -0.5)(1 0)); }}\n"), "B"),
            (HEAD.to_string(), "B"),
            (format!("{HEAD}potential ( B ) {{ data = (1 0); }}\npotential ( B ) {{ data = (1 0); }}\n"), "B"),
            (format!("{HEAD}potential ( B | B ) {{ data = ((1 0)(0 1)); }}\n"), "B"),
            (
                "node A { states = (\"x\" \"y\"); }\nnode B { states = (\"u\" \"v\"); }\n\
                 potential ( A | B ) { data = ((1 0)(0 1)); }\npotential ( B | A ) { data = ((1 0)(0 1)); }\n"
                    .to_string(),
                "cycle",
            ),
            (format!("{HEAD}decision node D {{ states = (\"go\" \"stay\"); }}\n"), "decision"),
            (format!("{HEAD}utility U {{ }}\n"), "utility"),
            (format!("{HEAD}class C {{ }}\n"), "class"),
            (format!("{HEAD}potential ( B ) {{ }}\n"), "B"),
            (format!("{HEAD}node C {{ label = \"c\"; }}\n"), "C"),
            (format!("{HEAD}node A {{ states = (\"z\"); }}\n"), "A"),
            (format!("{HEAD}node C {{ label = \"never closed; }}\n"), "quoted"),
            (format!("{HEAD}node C {{\n states = (\"x\");\n"), "end"),
            (format!("{HEAD}edge A B;\n"), "edge"),
        ];
        let wrong: Vec<String> = cases
            .iter()
            .filter_map(|(text, want)| {
                let got = parse(text, "bad.net").map(|_| "accepted".to_string()).unwrap_or_else(|e| e.to_string());
                (!(got.contains("bad.net") && got.contains(want))).then(|| format!("{want:?} not in {got:?}"))
            })
            .collect();
        assert!(wrong.is_empty(), "{wrong:#?}");
    }

    #[test]
    fn read_names_a_missing_file() {
        let err = read(Path::new("/nonexistent/x.net")).unwrap_err().to_string();
        assert!(err.contains("/nonexistent/x.net"), "{err}");
    }
}

//! The expression language of nonlinear CPDs: `x = f(parents) + noise` with `f` written over
//! the parents' names, e.g. `sqrt((X - 3)^2 + Y^2)` or `atan2(Y, X) + 0.1 * sin(T)`.
//!
//! Grammar: numbers (`1`, `2.5`, `1e-3`), parent names, the constants `pi` and `e`, unary `-`,
//! `+ - * /`, `^` (power, right-associative, binding tighter than unary minus on its left:
//! `-x^2 = -(x^2)`), parentheses, and the functions `sin cos tan asin acos atan sinh cosh tanh
//! exp ln log sqrt abs` (one argument; `log` is the natural log) and `atan2 pow min max hypot`
//! (two). All arithmetic is f64; there are no integers, so `1/2` is 0.5.
//!
//! Written by hand rather than with an expression crate: evalexpr, the well-kept one, has
//! integer semantics (`1/2 = 0`) and looks variables up by name in a map at every evaluation,
//! where quadrature and sampling evaluate one expression at millions of points. Here names
//! are bound to parent positions when the text is parsed, and evaluation walks a small tree
//! without allocating.

use crate::runtime::{Result, invalid};

/// A parsed expression over the parents `0..parents` (by position).
#[derive(Clone, Debug, PartialEq)]
pub struct Expr {
    text: String,
    root: Node,
}

#[derive(Clone, Debug, PartialEq)]
enum Node {
    Number(f64),
    Parent(usize),
    Neg(Box<Node>),
    Binary(Op, Box<Node>, Box<Node>),
    Call(Func, Vec<Node>),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Op {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Func {
    Sin,
    Cos,
    Tan,
    Asin,
    Acos,
    Atan,
    Sinh,
    Cosh,
    Tanh,
    Exp,
    Ln,
    Sqrt,
    Abs,
    Atan2,
    Pow,
    Min,
    Max,
    Hypot,
}

impl Func {
    fn named(name: &str) -> Option<(Func, usize)> {
        use Func::*;
        Some(match name {
            "sin" => (Sin, 1),
            "cos" => (Cos, 1),
            "tan" => (Tan, 1),
            "asin" => (Asin, 1),
            "acos" => (Acos, 1),
            "atan" => (Atan, 1),
            "sinh" => (Sinh, 1),
            "cosh" => (Cosh, 1),
            "tanh" => (Tanh, 1),
            "exp" => (Exp, 1),
            "ln" | "log" => (Ln, 1),
            "sqrt" => (Sqrt, 1),
            "abs" => (Abs, 1),
            "atan2" => (Atan2, 2),
            "pow" => (Pow, 2),
            "min" => (Min, 2),
            "max" => (Max, 2),
            "hypot" => (Hypot, 2),
            _ => return None,
        })
    }

    fn apply(self, a: f64, b: f64) -> f64 {
        use Func::*;
        match self {
            Sin => a.sin(),
            Cos => a.cos(),
            Tan => a.tan(),
            Asin => a.asin(),
            Acos => a.acos(),
            Atan => a.atan(),
            Sinh => a.sinh(),
            Cosh => a.cosh(),
            Tanh => a.tanh(),
            Exp => a.exp(),
            Ln => a.ln(),
            Sqrt => a.sqrt(),
            Abs => a.abs(),
            Atan2 => a.atan2(b),
            Pow => a.powf(b),
            Min => a.min(b),
            Max => a.max(b),
            Hypot => a.hypot(b),
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
enum Token {
    Number(f64),
    Name(String),
    Sym(char),
}

fn tokenize(text: &str) -> std::result::Result<Vec<(usize, Token)>, String> {
    let chars: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        if c.is_whitespace() {
            i += 1;
        } else if c.is_ascii_digit() || c == '.' {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_digit() || chars[i] == '.') {
                i += 1;
            }
            // An exponent: e or E, an optional sign, digits.
            if i < chars.len() && (chars[i] == 'e' || chars[i] == 'E') {
                let mut j = i + 1;
                if j < chars.len() && (chars[j] == '+' || chars[j] == '-') {
                    j += 1;
                }
                if j < chars.len() && chars[j].is_ascii_digit() {
                    i = j;
                    while i < chars.len() && chars[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let s: String = chars[start..i].iter().collect();
            let x = s.parse::<f64>().map_err(|_| format!("{s:?} at column {} is not a number", start + 1))?;
            out.push((start, Token::Number(x)));
        } else if c.is_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            out.push((start, Token::Name(chars[start..i].iter().collect())));
        } else if "+-*/^(),".contains(c) {
            out.push((i, Token::Sym(c)));
            i += 1;
        } else {
            return Err(format!("unexpected {c:?} at column {}", i + 1));
        }
    }
    Ok(out)
}

struct Parser<'a> {
    tokens: Vec<(usize, Token)>,
    at: usize,
    parents: &'a [String],
}

impl Parser<'_> {
    fn peek(&self) -> Option<&Token> {
        self.tokens.get(self.at).map(|(_, t)| t)
    }

    fn column(&self) -> usize {
        self.tokens.get(self.at).map_or(usize::MAX, |(c, _)| c + 1)
    }

    fn eat(&mut self, c: char) -> bool {
        if self.peek() == Some(&Token::Sym(c)) {
            self.at += 1;
            true
        } else {
            false
        }
    }

    fn expect(&mut self, c: char) -> std::result::Result<(), String> {
        if self.eat(c) { Ok(()) } else { Err(self.unexpected(&format!("{c:?}"))) }
    }

    fn unexpected(&self, wanted: &str) -> String {
        match self.peek() {
            None => format!("expected {wanted} at the end"),
            Some(t) => format!("expected {wanted} at column {}, found {t:?}", self.column()),
        }
    }

    fn expr(&mut self) -> std::result::Result<Node, String> {
        let mut left = self.term()?;
        loop {
            let op = if self.eat('+') {
                Op::Add
            } else if self.eat('-') {
                Op::Sub
            } else {
                return Ok(left);
            };
            left = Node::Binary(op, Box::new(left), Box::new(self.term()?));
        }
    }

    fn term(&mut self) -> std::result::Result<Node, String> {
        let mut left = self.unary()?;
        loop {
            let op = if self.eat('*') {
                Op::Mul
            } else if self.eat('/') {
                Op::Div
            } else {
                return Ok(left);
            };
            left = Node::Binary(op, Box::new(left), Box::new(self.unary()?));
        }
    }

    fn unary(&mut self) -> std::result::Result<Node, String> {
        if self.eat('-') {
            return Ok(Node::Neg(Box::new(self.unary()?)));
        }
        if self.eat('+') {
            return self.unary();
        }
        let base = self.atom()?;
        if self.eat('^') {
            return Ok(Node::Binary(Op::Pow, Box::new(base), Box::new(self.unary()?)));
        }
        Ok(base)
    }

    fn atom(&mut self) -> std::result::Result<Node, String> {
        let column = self.column();
        match self.tokens.get(self.at).map(|(_, t)| t.clone()) {
            Some(Token::Number(x)) => {
                self.at += 1;
                Ok(Node::Number(x))
            }
            Some(Token::Sym('(')) => {
                self.at += 1;
                let inner = self.expr()?;
                self.expect(')')?;
                Ok(inner)
            }
            Some(Token::Name(name)) => {
                self.at += 1;
                if self.eat('(') {
                    let (func, arity) = Func::named(&name).ok_or_else(|| format!("unknown function {name}"))?;
                    let mut args = vec![self.expr()?];
                    while self.eat(',') {
                        args.push(self.expr()?);
                    }
                    self.expect(')')?;
                    if args.len() != arity {
                        return Err(format!("{name} takes {arity} argument(s), not {}", args.len()));
                    }
                    return Ok(Node::Call(func, args));
                }
                if let Some(i) = self.parents.iter().position(|p| *p == name) {
                    return Ok(Node::Parent(i));
                }
                match name.as_str() {
                    "pi" => Ok(Node::Number(std::f64::consts::PI)),
                    "e" => Ok(Node::Number(std::f64::consts::E)),
                    _ => Err(format!(
                        "{name} at column {column} is not a parent (parents: {})",
                        if self.parents.is_empty() { "none".to_string() } else { self.parents.join(", ") }
                    )),
                }
            }
            _ => Err(self.unexpected("a number, a parent, a function or '('")),
        }
    }
}

impl Expr {
    /// Parses `text` over parents named `parents` (in this order). Errors give the column and
    /// what was expected.
    pub fn parse(text: &str, parents: &[String]) -> Result<Expr> {
        let fail = |e: String| invalid(format!("expression {text:?}: {e}"));
        let tokens = tokenize(text).map_err(fail)?;
        let mut p = Parser { tokens, at: 0, parents };
        let root = p.expr().map_err(fail)?;
        if p.at != p.tokens.len() {
            return Err(fail(p.unexpected("an operator")));
        }
        Ok(Expr { text: text.to_string(), root })
    }

    /// The value at parent values `x` (by position).
    pub fn eval(&self, x: &[f64]) -> f64 {
        eval(&self.root, x)
    }

    /// The text it was parsed from.
    pub fn text(&self) -> &str {
        &self.text
    }
}

fn eval(node: &Node, x: &[f64]) -> f64 {
    match node {
        Node::Number(v) => *v,
        Node::Parent(i) => x.get(*i).copied().unwrap_or(f64::NAN),
        Node::Neg(a) => -eval(a, x),
        Node::Binary(op, a, b) => {
            let (a, b) = (eval(a, x), eval(b, x));
            match op {
                Op::Add => a + b,
                Op::Sub => a - b,
                Op::Mul => a * b,
                Op::Div => a / b,
                Op::Pow => a.powf(b),
            }
        }
        Node::Call(f, args) => {
            let a = eval(&args[0], x);
            let b = args.get(1).map_or(0.0, |b| eval(b, x));
            f.apply(a, b)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(n: &[&str]) -> Vec<String> {
        n.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn evaluates_with_precedence_and_functions() {
        let p = names(&["X", "Y"]);
        let cases = [
            ("1 + 2 * 3", 7.0),
            ("(1 + 2) * 3", 9.0),
            ("2 ^ 3 ^ 2", 512.0),
            ("-X^2", -4.0),
            ("1/2", 0.5),
            ("sqrt((X - 3)^2 + Y^2)", (1.0f64 + 9.0).sqrt()),
            ("atan2(Y, X) + 0.1 * sin(pi / 2)", 3.0f64.atan2(2.0) + 0.1),
            ("exp(ln(X)) + log(e)", 3.0),
            ("2.5e-1 * X", 0.5),
            ("max(X, Y) - min(X, Y) + abs(-1) + hypot(3, 4) + pow(X, 2)", 1.0 + 1.0 + 5.0 + 4.0),
        ];
        for (text, want) in cases {
            let got = Expr::parse(text, &p).unwrap().eval(&[2.0, 3.0]);
            assert!((got - want).abs() < 1e-12, "{text}: {got} vs {want}");
        }
    }

    #[test]
    fn errors_name_the_problem() {
        let p = names(&["X"]);
        for (text, says) in [
            ("X +", "at the end"),
            ("X + Z", "Z at column 5 is not a parent"),
            ("foo(X)", "unknown function foo"),
            ("atan2(X)", "takes 2 argument"),
            ("X $ 2", "unexpected '$'"),
            ("(X", "')'"),
            ("X X", "an operator"),
            ("1.2.3", "not a number"),
        ] {
            let err = Expr::parse(text, &p).unwrap_err().to_string();
            assert!(err.contains(says), "{text}: {err}");
        }
    }
}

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
//! are bound to parent positions when the text is parsed into a postfix program, and
//! evaluation runs it on a stack without allocating (for programs that need at most 64 stack
//! slots) and without recursion, so a flat sum of 60,000 terms costs 60,000 steps, not 60,000
//! stack frames. Nesting (parentheses, signs, powers, calls) is limited to
//! [`limits::EXPRESSION_DEPTH`] levels, checked while parsing.

use crate::runtime::limits;
use crate::runtime::{Result, invalid};

/// A parsed expression over the parents `0..parents` (by position).
#[derive(Clone, Debug, PartialEq)]
pub struct Expr {
    text: String,
    /// The expression in postfix order.
    program: Vec<Instr>,
    /// The most values the program holds on its stack at once.
    stack: usize,
}

/// One step of a postfix program.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Instr {
    Number(f64),
    Parent(usize),
    Neg,
    Binary(Op),
    /// A function of one or two arguments, the last on top of the stack.
    Call(Func, usize),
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

impl std::fmt::Display for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Token::Number(x) => write!(f, "the number {x}"),
            Token::Name(n) => write!(f, "{n}"),
            Token::Sym(c) => write!(f, "'{c}'"),
        }
    }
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
    program: Vec<Instr>,
    /// Values on the stack after the program so far, and the most at any point.
    height: usize,
    most: usize,
    /// Levels of nesting entered and the most allowed.
    depth: usize,
    max_depth: usize,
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
        if self.eat(c) { Ok(()) } else { Err(self.unexpected(&format!("'{c}'"))) }
    }

    fn unexpected(&self, wanted: &str) -> String {
        match self.peek() {
            None => format!("expected {wanted} at the end"),
            Some(t) => format!("expected {wanted} at column {}, found {t}", self.column()),
        }
    }

    /// Appends `instr`, which takes `pops` values from the stack and leaves one.
    fn emit(&mut self, instr: Instr, pops: usize) {
        self.program.push(instr);
        self.height = self.height + 1 - pops;
        self.most = self.most.max(self.height);
    }

    fn expr(&mut self) -> std::result::Result<(), String> {
        self.term()?;
        loop {
            let op = if self.eat('+') {
                Op::Add
            } else if self.eat('-') {
                Op::Sub
            } else {
                return Ok(());
            };
            self.term()?;
            self.emit(Instr::Binary(op), 2);
        }
    }

    fn term(&mut self) -> std::result::Result<(), String> {
        self.unary()?;
        loop {
            let op = if self.eat('*') {
                Op::Mul
            } else if self.eat('/') {
                Op::Div
            } else {
                return Ok(());
            };
            self.unary()?;
            self.emit(Instr::Binary(op), 2);
        }
    }

    /// Every cycle of the grammar's recursion passes through here, so the depth is counted
    /// here alone.
    fn unary(&mut self) -> std::result::Result<(), String> {
        if self.depth >= self.max_depth {
            return Err(format!(
                "nesting deeper than {} levels at column {}; set {} to raise the limit",
                self.max_depth,
                self.column(),
                limits::EXPRESSION_DEPTH.var
            ));
        }
        self.depth += 1;
        let done = self.signed();
        self.depth -= 1;
        done
    }

    fn signed(&mut self) -> std::result::Result<(), String> {
        if self.eat('-') {
            self.unary()?;
            self.emit(Instr::Neg, 1);
            return Ok(());
        }
        if self.eat('+') {
            return self.unary();
        }
        self.atom()?;
        if self.eat('^') {
            self.unary()?;
            self.emit(Instr::Binary(Op::Pow), 2);
        }
        Ok(())
    }

    fn atom(&mut self) -> std::result::Result<(), String> {
        let column = self.column();
        match self.tokens.get(self.at).map(|(_, t)| t.clone()) {
            Some(Token::Number(x)) => {
                self.at += 1;
                self.emit(Instr::Number(x), 0);
                Ok(())
            }
            Some(Token::Sym('(')) => {
                self.at += 1;
                self.expr()?;
                self.expect(')')
            }
            Some(Token::Name(name)) => {
                self.at += 1;
                if self.eat('(') {
                    let (func, arity) = Func::named(&name).ok_or_else(|| format!("unknown function {name}"))?;
                    self.expr()?;
                    let mut args = 1;
                    while self.eat(',') {
                        self.expr()?;
                        args += 1;
                    }
                    self.expect(')')?;
                    if args != arity {
                        return Err(format!("{name} takes {arity} argument(s), not {args}"));
                    }
                    self.emit(Instr::Call(func, arity), arity);
                    return Ok(());
                }
                let value = if let Some(i) = self.parents.iter().position(|p| *p == name) {
                    Instr::Parent(i)
                } else {
                    match name.as_str() {
                        "pi" => Instr::Number(std::f64::consts::PI),
                        "e" => Instr::Number(std::f64::consts::E),
                        _ => {
                            return Err(format!(
                                "{name} at column {column} is not a parent (parents: {})",
                                if self.parents.is_empty() { "none".to_string() } else { self.parents.join(", ") }
                            ));
                        }
                    }
                };
                self.emit(value, 0);
                Ok(())
            }
            _ => Err(self.unexpected("a number, a parent, a function or '('")),
        }
    }
}

impl Expr {
    /// Parses `text` over parents named `parents` (in this order). Errors give the column and
    /// what was expected.
    pub fn parse(text: &str, parents: &[String]) -> Result<Expr> {
        let fail = |e: String| invalid(format!("expression {:?}: {e}", shorten(text)));
        let max_depth = usize::try_from(limits::EXPRESSION_DEPTH.value()?).unwrap_or(usize::MAX);
        let tokens = tokenize(text).map_err(fail)?;
        let mut p = Parser { tokens, at: 0, parents, program: Vec::new(), height: 0, most: 0, depth: 0, max_depth };
        p.expr().map_err(fail)?;
        if p.at != p.tokens.len() {
            return Err(fail(p.unexpected("an operator")));
        }
        Ok(Expr { text: text.to_string(), program: p.program, stack: p.most })
    }

    /// The value at parent values `x` (by position); a parent beyond `x` reads as NaN.
    pub fn eval(&self, x: &[f64]) -> f64 {
        const SMALL: usize = 64;
        let mut small = [0.0; SMALL];
        let mut large = Vec::new();
        let stack: &mut [f64] = if self.stack <= SMALL {
            &mut small
        } else {
            large.resize(self.stack, 0.0);
            &mut large
        };
        let mut top = 0;
        for instr in &self.program {
            match *instr {
                Instr::Number(v) => {
                    stack[top] = v;
                    top += 1;
                }
                Instr::Parent(i) => {
                    stack[top] = x.get(i).copied().unwrap_or(f64::NAN);
                    top += 1;
                }
                Instr::Neg => stack[top - 1] = -stack[top - 1],
                Instr::Binary(op) => {
                    top -= 1;
                    let (a, b) = (stack[top - 1], stack[top]);
                    stack[top - 1] = match op {
                        Op::Add => a + b,
                        Op::Sub => a - b,
                        Op::Mul => a * b,
                        Op::Div => a / b,
                        Op::Pow => a.powf(b),
                    };
                }
                Instr::Call(f, arity) => {
                    let b = if arity == 2 {
                        top -= 1;
                        stack[top]
                    } else {
                        0.0
                    };
                    stack[top - 1] = f.apply(stack[top - 1], b);
                }
            }
        }
        stack[0]
    }

    /// The text it was parsed from.
    pub fn text(&self) -> &str {
        &self.text
    }
}

/// The text as an error quotes it: whole up to 80 characters, else its start and its length.
fn shorten(text: &str) -> String {
    if text.chars().count() <= 80 {
        text.to_string()
    } else {
        let head: String = text.chars().take(60).collect();
        format!("{head}... ({} characters)", text.chars().count())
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
            ("X + * 2", "found '*'"),
        ] {
            let err = Expr::parse(text, &p).unwrap_err().to_string();
            assert!(err.contains(says), "{text}: {err}");
        }
    }

    /// Before the postfix program both overflowed the stack (SIGABRT): the nesting in the
    /// parser, the flat sum in the recursive evaluator and in dropping its tree.
    #[test]
    fn deep_nesting_is_refused_and_long_flat_sums_evaluate() {
        let p = names(&["X"]);
        let nested = format!("{}X{}", "(".repeat(20_000), ")".repeat(20_000));
        let err = Expr::parse(&nested, &p).unwrap_err().to_string();
        assert!(err.contains("nesting deeper than 256") && err.contains("BEL_MAX_EXPRESSION_DEPTH"), "{err}");
        assert!(err.contains("(40001 characters)"), "the error quotes a shortened text: {err}");
        let signs = format!("{}X", "-".repeat(20_000));
        assert!(Expr::parse(&signs, &p).is_err());
        let powers = vec!["X"; 20_000].join("^");
        assert!(Expr::parse(&powers, &p).is_err());
        let within = format!("{}X{}", "(".repeat(200), ")".repeat(200));
        assert_eq!(Expr::parse(&within, &p).unwrap().eval(&[1.5]), 1.5);

        let sum = vec!["X"; 60_000].join(" + ");
        assert_eq!(Expr::parse(&sum, &p).unwrap().eval(&[0.5]), 30_000.0);
        // Right-nested up to the limit: the stack grows past the 64 slots kept on the stack.
        let right = format!("{}X{}", "X + (".repeat(200), ")".repeat(200));
        let e = Expr::parse(&right, &p).unwrap();
        assert!(e.stack > 64);
        assert_eq!(e.eval(&[2.0]), 402.0);
    }
}

//! The BIF reader's tokens and cursor: words (a double-quoted string is one word),
//! one-character delimiters and comments, with lines for `file:line: what is wrong`.

use crate::runtime::{BelError, Result, invalid};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kind {
    Word,
    Delimiter,
}

#[derive(Clone, Copy, Debug)]
pub(super) struct Token<'a> {
    pub text: &'a str,
    pub line: usize,
    pub kind: Kind,
}

/// What tells one language's tokens apart.
pub(super) struct Lexicon {
    pub delimiters: &'static str,
    /// Starts a comment to the end of the line.
    pub line_comment: &'static str,
    pub block_comment: Option<(&'static str, &'static str)>,
}

/// The tokens of `text` with their lines; errors on an unterminated string or comment. The scan
/// runs over bytes, with a table for the ASCII ones (most files hold no others), since files
/// of hundreds of thousands of variables are tens of megabytes.
pub(super) fn tokenize<'a>(text: &'a str, source: &str, lex: &Lexicon) -> Result<Vec<Token<'a>>> {
    // What an ASCII byte is: 1 whitespace, 2 a delimiter, 3 a quote or a one-byte comment
    // marker (which also ends a word: "x%comment"; a longer one does not), 0 a word's.
    let mut class = [0u8; 128];
    for b in 0..128u8 {
        if char::from(b).is_whitespace() {
            class[usize::from(b)] = 1;
        }
    }
    for b in lex.delimiters.bytes().filter(u8::is_ascii) {
        class[usize::from(b)] = 2;
    }
    class[usize::from(b'"')] = 3;
    if let &[b] = lex.line_comment.as_bytes()
        && b.is_ascii()
        && class[usize::from(b)] == 0
    {
        class[usize::from(b)] = 3;
    }
    let is_delimiter = |c: char| if c.is_ascii() { class[c as usize] == 2 } else { lex.delimiters.contains(c) };
    let ends_word = |c: char| {
        if c.is_ascii() { class[c as usize] != 0 } else { c.is_whitespace() || lex.delimiters.contains(c) }
    };
    let bytes = text.as_bytes();
    // Typical files run to a token per 3 to 6 bytes.
    let mut tokens = Vec::with_capacity(text.len() / 4);
    let mut line = 1;
    let mut at = 0;
    while at < bytes.len() {
        let b = bytes[at];
        // ASCII whitespace, the most common byte, without slicing the text.
        if b.is_ascii() && class[usize::from(b)] == 1 {
            line += usize::from(b == b'\n');
            at += 1;
            continue;
        }
        let rest = &text[at..];
        // The character here: the byte itself when ASCII.
        let c = if b.is_ascii() { char::from(b) } else { rest.chars().next().unwrap_or(' ') };
        // Non-ASCII whitespace (ASCII whitespace, newlines included, was skipped above).
        if c.is_whitespace() {
            at += c.len_utf8();
        } else if lex.line_comment.as_bytes().first() == Some(&b) && rest.starts_with(lex.line_comment) {
            at = rest.find('\n').map_or(bytes.len(), |i| at + i);
        } else if let Some((open, close)) =
            lex.block_comment.filter(|(open, _)| open.as_bytes().first() == Some(&b) && rest.starts_with(open))
        {
            let end =
                rest.find(close).ok_or_else(|| invalid(format!("{source}:{line}: unterminated {open} comment")))?;
            line += bytes[at..at + end].iter().filter(|&&b| b == b'\n').count();
            at += end + close.len();
        } else if c == '"' {
            let end =
                rest[1..].find('"').ok_or_else(|| invalid(format!("{source}:{line}: unterminated quoted string")))?;
            tokens.push(Token { text: &rest[1..=end], line, kind: Kind::Word });
            line += bytes[at + 1..=at + end].iter().filter(|&&b| b == b'\n').count();
            at += end + 2;
        } else if is_delimiter(c) {
            tokens.push(Token { text: &rest[..c.len_utf8()], line, kind: Kind::Delimiter });
            at += c.len_utf8();
        } else {
            let mut end = 0;
            let tail = rest.as_bytes();
            while end < tail.len() {
                let b = tail[end];
                if b.is_ascii() {
                    if class[usize::from(b)] != 0 {
                        break;
                    }
                    end += 1;
                } else {
                    let c = rest[end..].chars().next().unwrap_or(' ');
                    if ends_word(c) {
                        break;
                    }
                    end += c.len_utf8();
                }
            }
            tokens.push(Token { text: &rest[..end], line, kind: Kind::Word });
            at += end;
        }
    }
    Ok(tokens)
}

/// Whether `s` can be written unquoted in a language of `lex`: not empty, no white space,
/// delimiter or double quote, and not the start of a comment.
pub(super) fn is_plain_word(s: &str, lex: &Lexicon) -> bool {
    !s.is_empty()
        && !s.starts_with("//")
        && !s.starts_with("/*")
        && !s.chars().any(|c| c == '"' || c.is_whitespace() || lex.delimiters.contains(c))
}

/// `s` in double quotes for a writer of `format`; errors on a double quote inside, which none
/// of the formats can escape.
pub(super) fn quoted(s: &str, format: &str) -> Result<String> {
    if s.contains('"') {
        Err(invalid(format!("{format} cannot represent the name {s:?}, which contains a double quote")))
    } else {
        Ok(format!("\"{s}\""))
    }
}

/// Tokens read front to back; `source` names the file in errors. `G` marks the language, so
/// that each reader adds its grammar as inherent methods of its own `Cursor<G>`.
pub(super) struct Cursor<'a, 's, G> {
    pub source: &'s str,
    pub tokens: Vec<Token<'a>>,
    pub pos: usize,
    grammar: std::marker::PhantomData<G>,
}

impl<'a, 's, G> Cursor<'a, 's, G> {
    pub fn new(source: &'s str, tokens: Vec<Token<'a>>) -> Self {
        Cursor { source, tokens, pos: 0, grammar: std::marker::PhantomData }
    }

    pub fn error(&self, line: usize, what: impl std::fmt::Display) -> BelError {
        invalid(format!("{}:{line}: {what}", self.source))
    }

    pub fn peek(&self) -> Option<Token<'a>> {
        self.tokens.get(self.pos).copied()
    }

    pub fn next(&mut self, expected: &str) -> Result<Token<'a>> {
        let t = self.peek().ok_or_else(|| {
            let line = self.tokens.last().map_or(1, |t| t.line);
            self.error(line, format!("unexpected end of file, expected {expected}"))
        })?;
        self.pos += 1;
        Ok(t)
    }

    /// Whether `t` is the delimiter `d`.
    pub fn is(t: Option<Token>, d: &str) -> bool {
        t.is_some_and(|t| t.kind == Kind::Delimiter && t.text == d)
    }

    pub fn expect(&mut self, d: &str) -> Result<Token<'a>> {
        // The expectation is spelt out only for an error: this runs for most tokens of a file.
        let Some(t) = self.peek() else { return self.next(&format!("'{d}'")) };
        self.pos += 1;
        if Self::is(Some(t), d) {
            Ok(t)
        } else {
            Err(self.error(t.line, format!("expected '{d}', found '{}'", t.text)))
        }
    }

    pub fn word(&mut self, expected: &str) -> Result<Token<'a>> {
        let t = self.next(expected)?;
        if t.kind == Kind::Word {
            Ok(t)
        } else {
            Err(self.error(t.line, format!("expected {expected}, found '{}'", t.text)))
        }
    }

    /// Words up to the closing delimiter (consumed), commas between them optional.
    pub fn words_until(&mut self, close: &str, expected: &str) -> Result<Vec<Token<'a>>> {
        let mut words = Vec::new();
        loop {
            if Self::is(self.peek(), close) {
                self.pos += 1;
                return Ok(words);
            }
            if Self::is(self.peek(), ",") && !words.is_empty() {
                self.pos += 1;
                continue;
            }
            words.push(self.word(expected)?);
        }
    }

    /// [`Cursor::words_until`] `;`, each word a probability.
    pub fn numbers_until_semicolon(&mut self) -> Result<Vec<f64>> {
        let mut numbers = Vec::new();
        loop {
            if Self::is(self.peek(), ";") {
                self.pos += 1;
                return Ok(numbers);
            }
            if Self::is(self.peek(), ",") && !numbers.is_empty() {
                self.pos += 1;
                continue;
            }
            let t = self.word("a probability")?;
            match t.text.parse::<f64>() {
                Ok(p) if p.is_finite() && p >= 0.0 => numbers.push(p),
                _ => return Err(self.error(t.line, format!("'{}' is not a probability", t.text))),
            }
        }
    }

    /// A discrete type's states after its `type` keyword: `discrete [ k ]`, then `=` where the
    /// language has one (DSC), then `{ s1, ..., sk } ;`. Errors on another type and on a count
    /// that is not the list's length; `what` names the block (`variable X`, `node X`).
    pub fn discrete_states(&mut self, what: &str, equals: bool) -> Result<Vec<Token<'a>>> {
        let kind = self.word("discrete")?;
        if kind.text != "discrete" {
            return Err(self.error(kind.line, format!("{what}: type '{}' is not supported (only discrete)", kind.text)));
        }
        self.expect("[")?;
        let count = self.word("the number of states")?;
        self.expect("]")?;
        if equals {
            self.expect("=")?;
        }
        self.expect("{")?;
        let list = self.words_until("}", "a state name")?;
        self.expect(";")?;
        match count.text.parse::<usize>() {
            Ok(k) if k == list.len() && k > 0 => Ok(list),
            _ => {
                Err(self
                    .error(count.line, format!("{what} declares [ {} ] states but lists {}", count.text, list.len())))
            }
        }
    }

    /// A probability block's head after its keyword, `( child | p1, p2 ) {` (the bar and the
    /// parents only where there are parents); `what` names a block (`variable`, `node`).
    pub fn family(&mut self, what: &str) -> Result<(Token<'a>, Vec<Token<'a>>)> {
        self.expect("(")?;
        let child = self.word(&format!("the child {what}"))?;
        let parents = if Self::is(self.peek(), "|") {
            self.pos += 1;
            self.words_until(")", &format!("a parent {what}"))?
        } else {
            self.expect(")")?;
            Vec::new()
        };
        self.expect("{")?;
        Ok((child, parents))
    }
}

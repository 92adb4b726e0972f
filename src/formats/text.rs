//! Line- and column-aware reading of delimited text: every token knows where it stands, so
//! every parse error can say `file: line L, column C: expected …`.

use super::error::FormatError;

/// One field of a text line with its 1-based column (in characters).
#[derive(Debug, Clone, Copy)]
pub struct Token<'a> {
    pub text: &'a str,
    pub column: usize,
}

/// One non-blank line, split into tokens.
#[derive(Debug, Clone)]
pub struct Line<'a> {
    /// 1-based line number.
    pub number: usize,
    pub text: &'a str,
    pub tokens: Vec<Token<'a>>,
}

/// How fields are separated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delimiter {
    /// Runs of spaces and tabs.
    Whitespace,
    /// One character (`,`, `;`, `\t`); fields are trimmed.
    Char(char),
}

impl Delimiter {
    /// `"whitespace"`, `","`, `";"`, `"tab"` or `"\t"`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "whitespace" | "space" | " " => Some(Self::Whitespace),
            "tab" | "\t" => Some(Self::Char('\t')),
            _ => {
                let mut chars = s.chars();
                match (chars.next(), chars.next()) {
                    (Some(c), None) => Some(Self::Char(c)),
                    _ => None,
                }
            }
        }
    }
}

/// The file as UTF-8 text (a BOM is skipped), or an error naming the first bad byte's line.
pub fn as_text<'a>(file: &str, bytes: &'a [u8]) -> Result<&'a str, FormatError> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    std::str::from_utf8(bytes).map_err(|e| {
        let good = &bytes[..e.valid_up_to()];
        let line = good.iter().filter(|&&b| b == b'\n').count() + 1;
        let column = good.iter().rev().take_while(|&&b| b != b'\n').count() + 1;
        FormatError::text(file, line, column, "expected UTF-8 text")
    })
}

/// Splits `text` into lines (LF or CRLF), skipping blank lines and lines whose first
/// non-blank character is one of `comments`.
pub fn lines<'a>(text: &'a str, delimiter: Delimiter, comments: &[char]) -> Vec<Line<'a>> {
    let mut out = Vec::new();
    for (i, raw) in text.split('\n').enumerate() {
        let line = raw.strip_suffix('\r').unwrap_or(raw);
        let trimmed = line.trim_start();
        if trimmed.is_empty() || trimmed.starts_with(comments) {
            continue;
        }
        out.push(Line {
            number: i + 1,
            text: line,
            tokens: split(line, delimiter),
        });
    }
    out
}

/// The fields of one line with their columns.
pub fn split(line: &str, delimiter: Delimiter) -> Vec<Token<'_>> {
    let mut tokens = Vec::new();
    match delimiter {
        Delimiter::Whitespace => {
            let mut start: Option<usize> = None;
            for (i, c) in line.char_indices() {
                if c == ' ' || c == '\t' {
                    if let Some(s) = start.take() {
                        tokens.push(token(line, s, i));
                    }
                } else if start.is_none() {
                    start = Some(i);
                }
            }
            if let Some(s) = start {
                tokens.push(token(line, s, line.len()));
            }
        }
        Delimiter::Char(d) => {
            let mut s = 0;
            for (i, c) in line.char_indices() {
                if c == d {
                    tokens.push(trimmed_token(line, s, i));
                    s = i + c.len_utf8();
                }
            }
            tokens.push(trimmed_token(line, s, line.len()));
        }
    }
    tokens
}

fn token(line: &str, start: usize, end: usize) -> Token<'_> {
    Token {
        text: &line[start..end],
        column: line[..start].chars().count() + 1,
    }
}

fn trimmed_token(line: &str, start: usize, end: usize) -> Token<'_> {
    let field = &line[start..end];
    let lead = field.len() - field.trim_start().len();
    Token {
        text: field.trim(),
        column: line[..start + lead].chars().count() + 1,
    }
}

impl<'a> Line<'a> {
    /// The `i`-th token, or an error at the line's end saying what was expected there.
    pub fn get(&self, file: &str, i: usize, what: &str) -> Result<Token<'a>, FormatError> {
        self.tokens.get(i).copied().ok_or_else(|| {
            FormatError::text(
                file,
                self.number,
                self.text.chars().count() + 1,
                format!(
                    "expected {what} (field {}), found the end of the line",
                    i + 1
                ),
            )
        })
    }

    /// The `i`-th token as a finite number.
    pub fn number(&self, file: &str, i: usize, what: &str) -> Result<f64, FormatError> {
        let t = self.get(file, i, what)?;
        parse_number(file, self.number, t, what)
    }

    /// An error at token `i` (or the line start where there is none).
    pub fn error(&self, file: &str, i: usize, message: impl Into<String>) -> FormatError {
        let column = self.tokens.get(i).map_or(1, |t| t.column);
        FormatError::text(file, self.number, column, message)
    }
}

/// A finite number, or an error at the token naming what was expected.
pub fn parse_number(file: &str, line: usize, t: Token<'_>, what: &str) -> Result<f64, FormatError> {
    match t.text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(FormatError::text(
            file,
            line,
            t.column,
            format!("expected {what} (a finite number), found {:?}", t.text),
        )),
    }
}

/// An identifier with surrounding double quotes removed (IGN writes `"1003"`).
pub fn unquote(s: &str) -> &str {
    s.strip_prefix('"')
        .and_then(|s| s.strip_suffix('"'))
        .unwrap_or(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_know_their_columns() {
        let t = split("  a\tbb  ccc", Delimiter::Whitespace);
        let cols: Vec<_> = t.iter().map(|t| (t.text, t.column)).collect();
        assert_eq!(cols, [("a", 3), ("bb", 5), ("ccc", 9)]);
        let t = split("x, y ,,z", Delimiter::Char(','));
        let cols: Vec<_> = t.iter().map(|t| (t.text, t.column)).collect();
        assert_eq!(cols, [("x", 1), ("y", 4), ("", 7), ("z", 8)]);
    }

    #[test]
    fn lines_skip_blanks_and_comments_and_keep_numbers() {
        let l = lines("# c\r\n\r\n1 2\r\n  3\n", Delimiter::Whitespace, &['#']);
        let nums: Vec<_> = l.iter().map(|l| l.number).collect();
        assert_eq!(nums, [3, 4]);
        let e = l[0].number("f.txt", 2, "Z").unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.txt: line 3, column 4: expected Z (field 3), found the end of the line"
        );
    }

    #[test]
    fn bad_utf8_names_its_line() {
        let e = as_text("f", b"ok\nab\xFF").unwrap_err();
        assert_eq!(e.to_string(), "f: line 2, column 3: expected UTF-8 text");
    }
}

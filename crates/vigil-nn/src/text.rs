//! Text read from files and command lines, made safe to print: names and quoted input go
//! through [`printable`] (control characters escaped, so a name cannot break a line or drive
//! the terminal) and, inside error messages, through [`excerpt`] (also cut to
//! [`EXCERPT_CHARS`] characters, so that a 1 MB literal is not echoed whole). An error with
//! its causes becomes one message through [`describe`].
//!
//! ```
//! use vigil_nn::text::{excerpt, printable};
//! assert_eq!(printable("p\n\u{1b}[31mred"), "p\\n\\u{1b}[31mred");
//! assert_eq!(excerpt(&"9".repeat(1000)).chars().count(), vigil_nn::text::EXCERPT_CHARS + 1);
//! ```

use std::borrow::Cow;
use std::fmt::Write as _;

/// Longest quotation of input in an error message, in characters (an ellipsis marks a cut).
pub const EXCERPT_CHARS: usize = 64;

/// Characters that are escaped: control characters (newlines, escape sequences, ...) and the
/// invisible formatting characters that reorder or hide text (bidirectional overrides,
/// zero-width characters, the byte-order mark).
fn needs_escape(c: char) -> bool {
    c.is_control()
        || matches!(c, '\u{200b}'..='\u{200f}' | '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}' | '\u{feff}')
}

fn push_escaped(out: &mut String, c: char) {
    match c {
        '\n' => out.push_str("\\n"),
        '\r' => out.push_str("\\r"),
        '\t' => out.push_str("\\t"),
        c => {
            let _ = write!(out, "\\u{{{:x}}}", c as u32);
        }
    }
}

/// `s` with control and invisible formatting characters escaped (`\n`, `\u{1b}`): one line,
/// no terminal escapes. Borrowed when there is nothing to escape.
pub fn printable(s: &str) -> Cow<'_, str> {
    if !s.chars().any(needs_escape) {
        return Cow::Borrowed(s);
    }
    let mut out = String::with_capacity(s.len() + 8);
    for c in s.chars() {
        if needs_escape(c) {
            push_escaped(&mut out, c);
        } else {
            out.push(c);
        }
    }
    Cow::Owned(out)
}

/// [`printable`] cut to at most [`EXCERPT_CHARS`] characters, with `…` appended when cut: for
/// quoting input (a literal, a name) inside an error message.
pub fn excerpt(s: &str) -> String {
    let mut out = String::new();
    let mut count = 0;
    let mut piece = String::new();
    for c in s.chars() {
        piece.clear();
        if needs_escape(c) {
            push_escaped(&mut piece, c);
        } else {
            piece.push(c);
        }
        let n = piece.chars().count();
        if count + n > EXCERPT_CHARS {
            out.push('…');
            return out;
        }
        out.push_str(&piece);
        count += n;
    }
    out
}

/// A whole message made fit for one line of a terminal: [`printable`], and cut to `max_chars`
/// characters with `…` when longer. The command line passes every error through it last.
pub fn one_line(s: &str, max_chars: usize) -> String {
    let p = printable(s);
    if p.chars().count() <= max_chars {
        return p.into_owned();
    }
    let mut out: String = p.chars().take(max_chars).collect();
    out.push('…');
    out
}

/// 1-based line and column (in characters) of byte `offset` of `text`, for `file:line:column`
/// error locations; an offset past the end or inside a character counts from the character
/// boundary before it.
///
/// ```
/// assert_eq!(vigil_nn::text::line_column("a = 1\nbé = x", 10), (2, 4));
/// ```
pub fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let mut at = offset.min(text.len());
    while !text.is_char_boundary(at) {
        at -= 1;
    }
    let before = &text[..at];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// The error and its causes, joined by ": ", leaving out a cause that the message before it
/// already ends with (library errors print their source themselves): what every command of
/// the command line prints, the message of the Python package's `VigilError` and of the ROS
/// node's errors.
///
/// ```
/// let e = std::io::Error::other("disk full");
/// assert_eq!(vigil_nn::text::describe(&e), "disk full");
/// ```
pub fn describe(e: &(dyn std::error::Error + 'static)) -> String {
    let mut text = String::new();
    let mut cause = Some(e);
    while let Some(c) = cause {
        let message = c.to_string();
        if !text.ends_with(&message) {
            if !text.is_empty() {
                text.push_str(": ");
            }
            text.push_str(&message);
        }
        cause = c.source();
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_and_cuts() {
        assert!(matches!(printable("plain name"), Cow::Borrowed(_)));
        assert_eq!(printable("a\tb\r\n"), "a\\tb\\r\\n");
        assert_eq!(printable("x\u{202e}y"), "x\\u{202e}y");
        assert_eq!(excerpt("short"), "short");
        let long = excerpt(&"\n".repeat(100));
        assert!(long.ends_with('…') && long.chars().count() <= EXCERPT_CHARS + 1, "{long}");
        assert_eq!(one_line("ab\ncd", 3), "ab\\…");
    }

    /// An error with a message and a source, that prints the source itself or not.
    #[derive(Debug)]
    struct Wrapped(&'static str, std::io::Error);

    impl std::fmt::Display for Wrapped {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str(self.0)
        }
    }

    impl std::error::Error for Wrapped {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            Some(&self.1)
        }
    }

    #[test]
    fn describe_joins_causes_once() {
        let io = || std::io::Error::other("disk full");
        assert_eq!(describe(&Wrapped("saving run", io())), "saving run: disk full");
        assert_eq!(describe(&Wrapped("saving run: disk full", io())), "saving run: disk full");
    }
}

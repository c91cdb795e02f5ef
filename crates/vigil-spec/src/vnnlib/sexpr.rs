//! Tokens and s-expression trees of a VNN-LIB file, with the 1-based line and column (in
//! characters) of every token for error messages.

#[derive(Clone, Copy, Debug)]
pub(super) struct Pos {
    pub(super) line: usize,
    pub(super) column: usize,
}

pub(super) enum Tok<'a> {
    Open,
    Close,
    Atom(&'a str),
}

pub(super) fn tokenize(text: &str) -> Vec<(Tok<'_>, Pos)> {
    let mut out = Vec::new();
    let mut line = 1;
    let mut column = 1;
    let mut chars = text.char_indices().peekable();
    while let Some((i, c)) = chars.next() {
        let pos = Pos { line, column };
        match c {
            '\n' => {
                line += 1;
                column = 1;
                continue;
            }
            ';' => {
                column += 1;
                while let Some(&(_, c)) = chars.peek() {
                    if c == '\n' {
                        break;
                    }
                    chars.next();
                    column += 1;
                }
                continue;
            }
            '(' => out.push((Tok::Open, pos)),
            ')' => out.push((Tok::Close, pos)),
            c if c.is_whitespace() => {}
            _ => {
                let mut end = i + c.len_utf8();
                while let Some(&(j, c)) = chars.peek() {
                    if c.is_whitespace() || c == '(' || c == ')' || c == ';' {
                        break;
                    }
                    end = j + c.len_utf8();
                    chars.next();
                    column += 1;
                }
                out.push((Tok::Atom(&text[i..end]), pos));
            }
        }
        column += 1;
    }
    out
}

pub(super) enum SExpr<'a> {
    Atom(&'a str, Pos),
    List(Vec<SExpr<'a>>, Pos),
}

impl SExpr<'_> {
    pub(super) fn pos(&self) -> Pos {
        match self {
            SExpr::Atom(_, p) | SExpr::List(_, p) => *p,
        }
    }
}

pub(super) fn last_pos(text: &str) -> Pos {
    let line = text.split('\n').count();
    let column = text.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    Pos { line, column }
}

//! Reader and writer for the subset of VNN-LIB that VNN-COMP benchmarks use.
//!
//! # What is read
//!
//! - Comments from `;` to the end of the line.
//! - `(declare-const X_i Real)` for the inputs and `(declare-const Y_j Real)` for the outputs,
//!   or their SMT-LIB spelling as functions of no arguments, `(declare-fun X_i () Real)`.
//!   Indices must run from 0 without gaps; the number of outputs is the number of declared `Y`.
//!   A variable must be declared before it is used. Functions with arguments and sorts other
//!   than `Real` are errors.
//! - `(assert F)` where `F` is built from `and`, `or` and comparisons `(op t1 t2 ...)` with `op`
//!   one of `<=`, `>=`, `<`, `>`, `=`. **Strict comparisons are read as their non-strict
//!   versions**: the sets differ only on their boundary, which has measure zero for the sampled
//!   estimator and which sound verifiers treat the same way. A chain `(<= a b c)` means
//!   `a <= b` and `b <= c`. `(and)` with no arguments is true.
//! - Terms are linear: numbers (decimal or scientific, negative literals such as `-0.5`
//!   allowed), variables, `(+ a b ...)`, `(- a b ...)`, `(- a)` and `(* c t)` where all factors
//!   but at most one are constants.
//!
//! A comparison over inputs only that bounds a single `X_i` by a constant (on either side; `=`
//! fixes it) is a bound of the input box; one over several inputs is a linear input constraint
//! `Σ a_i x_i <= b` (the input set is then a polytope, [`InputRegion`]); one whose inputs
//! cancel out is true (and dropped) or false (and its term of the normal form with it). A
//! comparison over outputs only becomes one or more rows `Σ c_j y_j <= rhs`. A comparison that
//! mixes inputs and outputs is an error, and so is a product of two variables.
//!
//! # Meaning
//!
//! The file states the conjunction of its assertions, which is brought into disjunctive normal
//! form (at most [`MAX_DNF_TERMS`] terms). In every term the input bounds are intersected into a
//! box (every input must end up bounded on both sides by bounds alone: the box is what is
//! sampled and split), the input constraints cut it, and the output comparisons form one
//! [`Conjunction`]; a term without output comparisons is a conjunction of zero rows (every output
//! is unsafe). Terms whose input bounds contradict each other are dropped. Terms with identical
//! input sets (box and constraints, in the order written) become one [`Property`] whose unsafe
//! region is the disjunction of their conjunctions,
//! so ACAS Xu's `prop_6` (a union of two boxes) yields two properties. Properties are named after
//! the file stem, with `#k` appended when there are several.
//!
//! Sizes are bounded before anything is built: at most [`MAX_DNF_TERMS`] terms and
//! [`MAX_DNF_ENTRIES`] entries in the normal form, and the properties of one file at most
//! [`MAX_COEFFICIENTS`] numbers (box bounds and dense row coefficients) and
//! [`MAX_ROWS`](crate::property::MAX_ROWS) rows. A leading UTF-8 byte-order mark is skipped.
//!
//! Errors are [`SpecError::Parse`] with the 1-based line and column (in characters) of the
//! offending token; semantic errors point at the comparison, or for an unbounded input at its
//! declaration. No input makes the parser panic.
//!
//! # Writing
//!
//! [`write()`] emits one property per file — the box as bounds, each input constraint as
//! `(assert (<= (+ (* a X_i) ...) b))` — with every number in shortest round-trip form, so
//! that `parse(write(p))` gives back `p` exactly (named after the file stem).

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

use crate::property::{check_region_size, MAX_COEFFICIENTS};
use crate::{BoxRegion, Conjunction, Halfspace, InputRegion, OutputRegion, Property, SpecError};
use vigil_nn::text::excerpt;

/// The largest disjunctive normal form accepted (guards against exponential blow-up).
pub const MAX_DNF_TERMS: usize = 10_000;

/// The most entries (input bounds, and output rows counted as one plus their non-zero
/// coefficients) the disjunctive normal form may hold over all its terms. Each assertion is
/// added to every term, so an `or` of 10⁴ boxes followed by 10⁵ output assertions would copy
/// 10⁹ rows; the size is computed before the copy is made, and past this limit the assertion
/// that would cross it is an error.
pub const MAX_DNF_ENTRIES: usize = 1 << 21;

/// Deepest parenthesis nesting accepted (keeps the recursive evaluation off the stack limit).
const MAX_DEPTH: usize = 200;

/// Parses a VNN-LIB file into one property per distinct input box. `path` names the file in
/// errors and gives the properties their names.
pub fn parse(text: &str, path: &Path) -> Result<Vec<Property>, SpecError> {
    parse_for(text, path, None)
}

/// [`parse`], checking the declared inputs and outputs against a network's `(inputs,
/// outputs)` before the properties are built.
pub fn parse_for(
    text: &str,
    path: &Path,
    network: Option<(usize, usize)>,
) -> Result<Vec<Property>, SpecError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    Parser { path }.run(text, network)
}

// ---------------------------------------------------------------------------------------------
// Tokens and s-expressions

#[derive(Clone, Copy, Debug)]
struct Pos {
    line: usize,
    column: usize,
}

enum Tok<'a> {
    Open,
    Close,
    Atom(&'a str),
}

fn tokenize(text: &str) -> Vec<(Tok<'_>, Pos)> {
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

enum SExpr<'a> {
    Atom(&'a str, Pos),
    List(Vec<SExpr<'a>>, Pos),
}

impl SExpr<'_> {
    fn pos(&self) -> Pos {
        match self {
            SExpr::Atom(_, p) | SExpr::List(_, p) => *p,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Linear expressions and DNF terms

#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
enum Var {
    X(usize),
    Y(usize),
}

/// `Σ coeff·var + constant`, remembering which kinds of variable were written (a row whose
/// coefficients cancel to zero is still an output row).
#[derive(Clone, Default)]
struct Lin {
    terms: Vec<(Var, f64)>,
    constant: f64,
    mentions_x: bool,
    mentions_y: bool,
}

impl Lin {
    fn constant(c: f64) -> Lin {
        Lin { constant: c, ..Lin::default() }
    }

    fn var(v: Var) -> Lin {
        Lin {
            terms: vec![(v, 1.0)],
            constant: 0.0,
            mentions_x: matches!(v, Var::X(_)),
            mentions_y: matches!(v, Var::Y(_)),
        }
    }

    fn is_constant(&self) -> bool {
        !self.mentions_x && !self.mentions_y
    }

    fn add_scaled(&mut self, other: &Lin, scale: f64) {
        for &(v, c) in &other.terms {
            match self.terms.iter_mut().find(|(w, _)| *w == v) {
                Some((_, d)) => *d += scale * c,
                None => self.terms.push((v, scale * c)),
            }
        }
        self.constant += scale * other.constant;
        self.mentions_x |= other.mentions_x;
        self.mentions_y |= other.mentions_y;
    }

    fn scale(&mut self, s: f64) {
        for (_, c) in &mut self.terms {
            *c *= s;
        }
        self.constant *= s;
    }

    fn is_finite(&self) -> bool {
        self.constant.is_finite() && self.terms.iter().all(|(_, c)| c.is_finite())
    }
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Side {
    Lower,
    Upper,
}

/// A row `Σ c·v <= rhs` as a sparse coefficient list (the variable counts are known only at
/// the end).
type SparseRow = (Vec<(usize, f64)>, f64);

/// One term of the disjunctive normal form.
#[derive(Clone, Default)]
struct Term {
    bounds: Vec<(usize, Side, f64)>,
    /// Output rows.
    rows: Vec<SparseRow>,
    /// Input constraints over two or more inputs (an empty row: a constant comparison).
    input_rows: Vec<SparseRow>,
}

impl Term {
    /// Entries held: one per bound, one per row plus its coefficients.
    fn size(&self) -> usize {
        let rows = |r: &[SparseRow]| r.iter().map(|(c, _)| 1 + c.len()).sum::<usize>();
        self.bounds.len() + rows(&self.rows) + rows(&self.input_rows)
    }

    /// Adds the bounds and rows of `other`.
    fn extend(&mut self, other: &Term) {
        self.bounds.extend_from_slice(&other.bounds);
        self.rows.extend(other.rows.iter().cloned());
        self.input_rows.extend(other.input_rows.iter().cloned());
    }

    fn join(&self, other: &Term) -> Term {
        let mut t = self.clone();
        t.extend(other);
        t
    }
}

// ---------------------------------------------------------------------------------------------
// The parser

struct Parser<'p> {
    path: &'p Path,
}

struct Decls {
    pos: HashMap<Var, Pos>,
}

impl Parser<'_> {
    fn err(&self, pos: Pos, message: impl Into<String>) -> SpecError {
        SpecError::Parse {
            path: self.path.to_path_buf(),
            line: pos.line,
            column: pos.column,
            message: message.into(),
        }
    }

    fn run(&self, text: &str, network: Option<(usize, usize)>) -> Result<Vec<Property>, SpecError> {
        let exprs = self.read_sexprs(text)?;
        let mut decls = Decls { pos: HashMap::new() };
        // The conjunction of all assertions, kept in DNF as assertions are read.
        let mut dnf = vec![Term::default()];
        let mut asserted = false;
        for e in &exprs {
            let (items, pos) = match e {
                SExpr::List(items, pos) => (items, *pos),
                SExpr::Atom(a, pos) => {
                    return Err(self.err(
                        *pos,
                        format!("expected a command in parentheses, found `{}`", excerpt(a)),
                    ))
                }
            };
            let (head, head_pos) = match items.first() {
                Some(SExpr::Atom(h, p)) => (*h, *p),
                Some(other) => return Err(self.err(other.pos(), "expected a command name")),
                None => return Err(self.err(pos, "empty command `()`")),
            };
            match head {
                "declare-const" | "declare-fun" => self.declare(items, pos, &mut decls)?,
                "assert" => {
                    if items.len() != 2 {
                        return Err(self.err(head_pos, "`assert` takes exactly one formula"));
                    }
                    let f = self.formula(&items[1], &decls)?;
                    dnf = self.product(dnf, &f, pos)?;
                    asserted = true;
                }
                _ => {
                    return Err(self.err(
                        head_pos,
                        format!(
                            "unknown command `{}` (expected `declare-const`, `declare-fun` or \
                             `assert`)",
                            excerpt(head)
                        ),
                    ))
                }
            }
        }
        let end = last_pos(text);
        let n_in = self.count(&decls, true, end)?;
        let n_out = self.count(&decls, false, end)?;
        if !asserted {
            return Err(self.err(end, "the file has no `assert`"));
        }
        if let Some((ni, no)) = network {
            if n_in != ni {
                let message = format!("the file declares {n_in} inputs but the network has {ni}");
                return Err(self.err(end, message));
            }
            if n_out != no {
                let message = format!("the file declares {n_out} outputs but the network has {no}");
                return Err(self.err(end, message));
            }
        }
        self.properties(dnf, n_in, n_out, &decls, end)
    }

    /// Builds the s-expression trees with an explicit stack, so deep nesting cannot overflow.
    fn read_sexprs<'a>(&self, text: &'a str) -> Result<Vec<SExpr<'a>>, SpecError> {
        let mut stack: Vec<(Vec<SExpr<'a>>, Pos)> = Vec::new();
        let mut top = Vec::new();
        for (tok, pos) in tokenize(text) {
            match tok {
                Tok::Open => {
                    if stack.len() >= MAX_DEPTH {
                        return Err(
                            self.err(pos, format!("nesting deeper than {MAX_DEPTH} levels"))
                        );
                    }
                    stack.push((Vec::new(), pos));
                }
                Tok::Close => {
                    let (items, open) = stack
                        .pop()
                        .ok_or_else(|| self.err(pos, "unbalanced `)` with no matching `(`"))?;
                    let list = SExpr::List(items, open);
                    match stack.last_mut() {
                        Some((parent, _)) => parent.push(list),
                        None => top.push(list),
                    }
                }
                Tok::Atom(a) => match stack.last_mut() {
                    Some((parent, _)) => parent.push(SExpr::Atom(a, pos)),
                    None => top.push(SExpr::Atom(a, pos)),
                },
            }
        }
        if let Some((_, open)) = stack.first() {
            // Report the outermost unclosed parenthesis: that is the command left open.
            return Err(self.err(*open, "unbalanced `(`: not closed before the end of the file"));
        }
        Ok(top)
    }

    /// `(declare-const X_0 Real)`, or its SMT-LIB spelling as a function of no arguments,
    /// `(declare-fun X_0 () Real)`.
    fn declare(&self, items: &[SExpr], pos: Pos, decls: &mut Decls) -> Result<(), SpecError> {
        let items = match items {
            [SExpr::Atom("declare-fun", _), name, SExpr::List(args, _), sort]
                if args.is_empty() =>
            {
                [name, sort]
            }
            [SExpr::Atom("declare-fun", _), _, SExpr::List(_, p), _] => {
                return Err(self.err(
                    *p,
                    "`declare-fun` with arguments declares a function; only constants \
                     (declare-fun X_0 () Real) are supported",
                ))
            }
            [SExpr::Atom("declare-fun", _), _, other, _] => {
                return Err(self.err(
                    other.pos(),
                    "expected the argument list `()`: (declare-fun X_0 () Real)",
                ))
            }
            [SExpr::Atom("declare-fun", _), ..] => {
                return Err(self.err(
                    pos,
                    "`declare-fun` takes a name, an empty argument list and a sort: \
                     (declare-fun X_0 () Real)",
                ))
            }
            [_, name, sort] => [name, sort],
            _ => {
                return Err(self
                    .err(pos, "`declare-const` takes a name and a sort: (declare-const X_0 Real)"))
            }
        };
        let (name, name_pos) = match items[0] {
            SExpr::Atom(a, p) => (*a, *p),
            other => return Err(self.err(other.pos(), "expected a variable name")),
        };
        let var = parse_var_name(name).ok_or_else(|| {
            self.err(
                name_pos,
                format!(
                    "variable `{}` must be named X_<i> (input) or Y_<j> (output)",
                    excerpt(name)
                ),
            )
        })?;
        match items[1] {
            SExpr::Atom("Real", _) => {}
            SExpr::Atom(s, p) => {
                return Err(self.err(
                    *p,
                    format!(
                        "variable `{}` has sort `{}`; only `Real` is supported",
                        excerpt(name),
                        excerpt(s)
                    ),
                ))
            }
            other => return Err(self.err(other.pos(), "expected the sort `Real`")),
        }
        if let Some(prev) = decls.pos.get(&var) {
            return Err(self.err(
                name_pos,
                format!(
                    "`{}` is declared twice (first at {}:{})",
                    excerpt(name),
                    prev.line,
                    prev.column
                ),
            ));
        }
        decls.pos.insert(var, name_pos);
        Ok(())
    }

    /// Number of inputs (or outputs), checking the indices have no gap.
    fn count(&self, decls: &Decls, inputs: bool, end: Pos) -> Result<usize, SpecError> {
        let mut idx: Vec<(usize, Pos)> = decls
            .pos
            .iter()
            .filter_map(|(v, p)| match (v, inputs) {
                (Var::X(i), true) | (Var::Y(i), false) => Some((*i, *p)),
                _ => None,
            })
            .collect();
        idx.sort_by_key(|(i, _)| *i);
        let letter = if inputs { 'X' } else { 'Y' };
        for (expected, (i, p)) in idx.iter().enumerate() {
            if *i != expected {
                return Err(self.err(
                    *p,
                    format!("`{letter}_{i}` is declared but `{letter}_{expected}` is not (indices must run from 0 without gaps)"),
                ));
            }
        }
        if idx.is_empty() {
            let what = if inputs { "input (X_0, ...)" } else { "output (Y_0, ...)" };
            return Err(self.err(end, format!("no {what} variables are declared")));
        }
        Ok(idx.len())
    }

    fn formula(&self, e: &SExpr, decls: &Decls) -> Result<Vec<Term>, SpecError> {
        let (items, pos) = match e {
            SExpr::List(items, pos) => (items, *pos),
            SExpr::Atom(a, pos) => {
                return Err(self.err(
                    *pos,
                    format!("expected a formula such as (<= X_0 1.0), found `{}`", excerpt(a)),
                ))
            }
        };
        let (head, head_pos) = match items.first() {
            Some(SExpr::Atom(h, p)) => (*h, *p),
            Some(other) => return Err(self.err(other.pos(), "expected an operator")),
            None => return Err(self.err(pos, "empty formula `()`")),
        };
        let args = &items[1..];
        match head {
            "and" => {
                let mut acc = vec![Term::default()];
                for a in args {
                    let f = self.formula(a, decls)?;
                    acc = self.product(acc, &f, head_pos)?;
                }
                Ok(acc)
            }
            "or" => {
                if args.is_empty() {
                    return Err(self.err(head_pos, "`or` needs at least one argument"));
                }
                let mut acc = Vec::new();
                let mut size = 0usize;
                for a in args {
                    let f = self.formula(a, decls)?;
                    size = size.saturating_add(f.iter().map(Term::size).sum::<usize>());
                    if size > MAX_DNF_ENTRIES {
                        return Err(self.too_big(head_pos, size, acc.len() + f.len()));
                    }
                    acc.extend(f);
                    if acc.len() > MAX_DNF_TERMS {
                        return Err(self.too_many(head_pos));
                    }
                }
                Ok(acc)
            }
            "<=" | ">=" | "<" | ">" | "=" => {
                if args.len() < 2 {
                    return Err(self.err(
                        head_pos,
                        format!("`{}` needs at least two arguments", excerpt(head)),
                    ));
                }
                let terms: Vec<Lin> =
                    args.iter().map(|a| self.term(a, decls)).collect::<Result<_, _>>()?;
                let mut t = Term::default();
                for pair in terms.windows(2) {
                    // Each comparison becomes `lhs - rhs <= 0` (and its mirror for `=`).
                    let mut d = pair[0].clone();
                    d.add_scaled(&pair[1], -1.0);
                    match head {
                        "<=" | "<" => self.atom(d, pos, &mut t)?,
                        ">=" | ">" => {
                            d.scale(-1.0);
                            self.atom(d, pos, &mut t)?
                        }
                        _ => {
                            let mut neg = d.clone();
                            neg.scale(-1.0);
                            self.atom(d, pos, &mut t)?;
                            self.atom(neg, pos, &mut t)?;
                        }
                    }
                }
                Ok(vec![t])
            }
            _ => {
                Err(self
                    .err(head_pos, format!("unknown operator `{}` in a formula", excerpt(head))))
            }
        }
    }

    /// Adds the constraint `d <= 0` to `t`.
    fn atom(&self, d: Lin, pos: Pos, t: &mut Term) -> Result<(), SpecError> {
        if !d.is_finite() {
            return Err(self.err(pos, "a number in this comparison overflows"));
        }
        match (d.mentions_x, d.mentions_y) {
            (true, true) => Err(self.err(
                pos,
                "comparison mixes inputs (X) and outputs (Y); input constraints may use only X and output constraints only Y",
            )),
            (false, false) => Err(self.err(pos, "comparison has no variables")),
            (true, false) => {
                let nz: Vec<(usize, f64)> = d
                    .terms
                    .iter()
                    .filter_map(|&(v, c)| match v {
                        Var::X(i) if c != 0.0 => Some((i, c)),
                        _ => None,
                    })
                    .collect();
                let [(i, c)] = nz[..] else {
                    // A linear constraint over several inputs (or none: a constant comparison,
                    // checked when the properties are built).
                    t.input_rows.push((nz, 0.0 - d.constant));
                    return Ok(());
                };
                // c·x + k <= 0  ⇔  x <= -k/c (c > 0) or x >= -k/c (c < 0).
                let value = (0.0 - d.constant) / c;
                if !value.is_finite() {
                    return Err(self.err(pos, "the bound in this comparison overflows"));
                }
                let side = if c > 0.0 { Side::Upper } else { Side::Lower };
                t.bounds.push((i, side, value));
                Ok(())
            }
            (false, true) => {
                let coeffs: Vec<(usize, f64)> = d
                    .terms
                    .iter()
                    .filter_map(|&(v, c)| match v {
                        Var::Y(j) => Some((j, c)),
                        Var::X(_) => None,
                    })
                    .collect();
                // `0.0 - k` rather than `-k` so that a zero constant gives rhs +0.0.
                t.rows.push((coeffs, 0.0 - d.constant));
                Ok(())
            }
        }
    }

    fn term(&self, e: &SExpr, decls: &Decls) -> Result<Lin, SpecError> {
        match e {
            SExpr::Atom(a, pos) => self.leaf(a, *pos, decls),
            SExpr::List(items, pos) => {
                let (head, head_pos) = match items.first() {
                    Some(SExpr::Atom(h, p)) => (*h, *p),
                    Some(other) => return Err(self.err(other.pos(), "expected an operator")),
                    None => return Err(self.err(*pos, "empty term `()`")),
                };
                let args: Vec<Lin> =
                    items[1..].iter().map(|a| self.term(a, decls)).collect::<Result<_, _>>()?;
                if args.is_empty() {
                    return Err(self.err(
                        head_pos,
                        format!("`{}` needs at least one argument", excerpt(head)),
                    ));
                }
                let out = match head {
                    "+" => {
                        let mut acc = Lin::constant(0.0);
                        for a in &args {
                            acc.add_scaled(a, 1.0);
                        }
                        acc
                    }
                    "-" if args.len() == 1 => {
                        let mut acc = Lin::constant(0.0);
                        acc.add_scaled(&args[0], -1.0);
                        acc
                    }
                    "-" => {
                        let mut acc = args[0].clone();
                        for a in &args[1..] {
                            acc.add_scaled(a, -1.0);
                        }
                        acc
                    }
                    "*" => {
                        let mut factor = 1.0;
                        let mut linear: Option<&Lin> = None;
                        for a in &args {
                            if a.is_constant() {
                                factor *= a.constant;
                            } else if linear.is_some() {
                                return Err(self.err(
                                    head_pos,
                                    "product of two variable terms: only constant factors are supported",
                                ));
                            } else {
                                linear = Some(a);
                            }
                        }
                        let mut acc = Lin::constant(0.0);
                        match linear {
                            Some(l) => acc.add_scaled(l, factor),
                            None => acc.constant = factor,
                        }
                        acc
                    }
                    _ => {
                        return Err(self.err(
                            head_pos,
                            format!("unknown operator `{}` in a term", excerpt(head)),
                        ))
                    }
                };
                Ok(out)
            }
        }
    }

    fn leaf(&self, a: &str, pos: Pos, decls: &Decls) -> Result<Lin, SpecError> {
        let first = a.chars().next().unwrap_or(' ');
        if first.is_ascii_digit() || first == '-' || first == '+' || first == '.' {
            return parse_number(a).map(Lin::constant).ok_or_else(|| {
                self.err(pos, format!("`{}` is not a valid finite number", excerpt(a)))
            });
        }
        match parse_var_name(a) {
            Some(v) if decls.pos.contains_key(&v) => Ok(Lin::var(v)),
            Some(_) => Err(self.err(pos, format!("undeclared variable `{}`", excerpt(a)))),
            None => Err(self.err(
                pos,
                format!(
                    "unknown symbol `{}` (expected a number or a declared X_i / Y_j)",
                    excerpt(a)
                ),
            )),
        }
    }

    /// The DNF of `a ∧ b`.
    fn product(&self, mut a: Vec<Term>, b: &[Term], pos: Pos) -> Result<Vec<Term>, SpecError> {
        if a.len().saturating_mul(b.len()) > MAX_DNF_TERMS {
            return Err(self.too_many(pos));
        }
        // Size of the product, before it is built: every term of `a` joined with every term
        // of `b`.
        let size_a: usize = a.iter().map(Term::size).sum();
        let size_b: usize = b.iter().map(Term::size).sum();
        let size = b.len().saturating_mul(size_a).saturating_add(a.len().saturating_mul(size_b));
        if size > MAX_DNF_ENTRIES {
            return Err(self.too_big(pos, size, a.len() * b.len()));
        }
        if let [only] = b {
            // The common case (one more bound or row): extend in place, so that a file of n
            // plain assertions costs O(n), not O(n²) copies.
            for x in &mut a {
                x.extend(only);
            }
            return Ok(a);
        }
        Ok(a.iter().flat_map(|x| b.iter().map(move |y| x.join(y))).collect())
    }

    fn too_big(&self, pos: Pos, size: usize, terms: usize) -> SpecError {
        self.err(
            pos,
            format!(
                "the disjunctive normal form would hold {size} bounds and row entries over \
                 {terms} terms (at most {MAX_DNF_ENTRIES}: every assertion is copied into every \
                 term of an `or` before it)"
            ),
        )
    }

    fn too_many(&self, pos: Pos) -> SpecError {
        self.err(pos, format!("the disjunctive normal form has more than {MAX_DNF_TERMS} terms"))
    }

    fn properties(
        &self,
        dnf: Vec<Term>,
        n_in: usize,
        n_out: usize,
        decls: &Decls,
        end: Pos,
    ) -> Result<Vec<Property>, SpecError> {
        // Everything below is dense: check its size before building it.
        let rows: usize = dnf.iter().map(|t| t.rows.len()).sum();
        check_region_size(rows, n_out).map_err(|e| self.err(end, strip_invalid(e)))?;
        let input_rows: usize = dnf.iter().map(|t| t.input_rows.len()).sum();
        let numbers = dnf
            .len()
            .checked_mul(2 * n_in)
            .and_then(|b| rows.checked_mul(n_out).and_then(|c| c.checked_add(b)))
            .and_then(|b| input_rows.checked_mul(n_in).and_then(|c| c.checked_add(b)));
        if numbers.is_none_or(|n| n > MAX_COEFFICIENTS) {
            return Err(self.err(
                end,
                format!(
                    "the properties would hold {} box bounds, {rows} rows × {n_out} outputs and \
                     {input_rows} input constraints × {n_in} inputs of coefficients, more than \
                     the {MAX_COEFFICIENTS} numbers supported",
                    dnf.len().saturating_mul(2 * n_in)
                ),
            ));
        }
        // (box, input constraints, disjuncts) in order of first appearance; input sets found
        // by their bits.
        type Group = (Vec<f64>, Vec<f64>, Vec<Halfspace>, Vec<Conjunction>);
        let mut groups: Vec<Group> = Vec::new();
        let mut index: HashMap<(usize, Vec<u64>), usize> = HashMap::new();
        let mut contradiction = None;
        for term in dnf {
            let mut lo = vec![f64::NEG_INFINITY; n_in];
            let mut hi = vec![f64::INFINITY; n_in];
            for &(i, side, v) in &term.bounds {
                // Bounds on undeclared inputs cannot occur: variables are declared before use.
                match side {
                    Side::Lower => lo[i] = lo[i].max(v),
                    Side::Upper => hi[i] = hi[i].min(v),
                }
            }
            if let Some(i) = (0..n_in).find(|&i| lo[i] > hi[i]) {
                contradiction.get_or_insert((i, lo[i], hi[i]));
                continue;
            }
            // A constant input comparison: always true (dropped) or never (the term is).
            if term.input_rows.iter().any(|(c, rhs)| c.is_empty() && *rhs < 0.0) {
                continue;
            }
            for i in 0..n_in {
                let missing = match (lo[i].is_finite(), hi[i].is_finite()) {
                    (false, false) => Some("bounds"),
                    (false, true) => Some("lower bound"),
                    (true, false) => Some("upper bound"),
                    (true, true) => None,
                };
                if let Some(what) = missing {
                    return Err(
                        self.err(decls.pos[&Var::X(i)], format!("input `X_{i}` has no {what}"))
                    );
                }
            }
            let rows = term
                .rows
                .into_iter()
                .map(|(sparse, rhs)| {
                    let mut coeffs = vec![0.0; n_out];
                    for (j, c) in sparse {
                        coeffs[j] += c;
                    }
                    Halfspace { coeffs, rhs }
                })
                .collect();
            let conj = Conjunction { rows };
            let constraints: Vec<Halfspace> = term
                .input_rows
                .into_iter()
                .filter(|(c, _)| !c.is_empty())
                .map(|(sparse, rhs)| {
                    let mut coeffs = vec![0.0; n_in];
                    for (i, c) in sparse {
                        coeffs[i] += c;
                    }
                    Halfspace { coeffs, rhs }
                })
                .collect();
            // +0.0 and -0.0 are one number.
            let key: Vec<u64> = lo
                .iter()
                .chain(&hi)
                .chain(constraints.iter().flat_map(|c| c.coeffs.iter().chain([&c.rhs])))
                .map(|v| (v + 0.0).to_bits())
                .collect();
            match index.get(&(constraints.len(), key.clone())) {
                Some(&g) => groups[g].3.push(conj),
                None => {
                    index.insert((constraints.len(), key), groups.len());
                    groups.push((lo, hi, constraints, vec![conj]));
                }
            }
        }
        if groups.is_empty() {
            let (i, l, h) = contradiction.unwrap_or((0, 0.0, 0.0));
            return Err(self.err(
                decls.pos[&Var::X(i)],
                format!("the input constraints are contradictory: `X_{i}` must lie in [{l}, {h}]"),
            ));
        }
        let stem = self
            .path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "property".into());
        let several = groups.len() > 1;
        groups
            .into_iter()
            .enumerate()
            .map(|(k, (lo, hi, constraints, disjuncts))| {
                let name = if several { format!("{stem}#{k}") } else { stem.clone() };
                let file = |e: SpecError| SpecError::File {
                    path: self.path.to_path_buf(),
                    message: format!("property `{}`: {}", excerpt(&name), strip_invalid(e)),
                };
                let input = BoxRegion::new(lo, hi)
                    .and_then(|b| InputRegion::new(b, constraints))
                    .map_err(file)?;
                let region = OutputRegion::new(n_out, disjuncts).map_err(file)?;
                Ok(Property::new(name, input, region))
            })
            .collect()
    }
}

/// The message of a validation error without its `invalid property: ` prefix.
fn strip_invalid(e: SpecError) -> String {
    match e {
        SpecError::Invalid(m) => m,
        other => other.to_string(),
    }
}

fn last_pos(text: &str) -> Pos {
    let line = text.split('\n').count();
    let column = text.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    Pos { line, column }
}

/// `X_<i>` / `Y_<j>` with a canonical decimal index (`X_01` is rejected so that two spellings
/// cannot name one variable).
fn parse_var_name(name: &str) -> Option<Var> {
    let (kind, digits) = if let Some(d) = name.strip_prefix("X_") {
        (true, d)
    } else if let Some(d) = name.strip_prefix("Y_") {
        (false, d)
    } else {
        return None;
    };
    if digits.is_empty()
        || !digits.bytes().all(|b| b.is_ascii_digit())
        || (digits.len() > 1 && digits.starts_with('0'))
    {
        return None;
    }
    let i: usize = digits.parse().ok()?;
    Some(if kind { Var::X(i) } else { Var::Y(i) })
}

/// A finite decimal or scientific literal. Rust's parser alone would also take `inf`, `NaN`.
fn parse_number(s: &str) -> Option<f64> {
    let body = s.strip_prefix(['-', '+']).unwrap_or(s);
    if !body.starts_with(|c: char| c.is_ascii_digit() || c == '.') {
        return None;
    }
    if !body.bytes().all(|b| b.is_ascii_digit() || matches!(b, b'.' | b'e' | b'E' | b'+' | b'-')) {
        return None;
    }
    s.parse::<f64>().ok().filter(|v| v.is_finite())
}

// ---------------------------------------------------------------------------------------------
// Writer

/// Shortest text that parses back to the same f64. Validated properties hold only finite
/// numbers; should an unvalidated one hold an infinity it is written as the largest finite f64
/// of that sign (and NaN as 0.0) so that the output always stays a readable file.
fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v:?}")
    } else if v.is_nan() {
        "0.0".into()
    } else if v > 0.0 {
        format!("{:?}", f64::MAX)
    } else {
        format!("{:?}", f64::MIN)
    }
}

fn row_text(row: &Halfspace) -> String {
    let nz: Vec<(usize, f64)> =
        row.coeffs.iter().copied().enumerate().filter(|(_, c)| *c != 0.0).collect();
    match nz[..] {
        [(a, ca), (b, cb)] if row.rhs == 0.0 && ca == -cb && ca.abs() == 1.0 => {
            let (p, m) = if ca > 0.0 { (a, b) } else { (b, a) };
            format!("(<= Y_{p} Y_{m})")
        }
        [(a, 1.0)] => format!("(<= Y_{a} {})", num(row.rhs)),
        [(a, -1.0)] => format!("(>= Y_{a} {})", num(0.0 - row.rhs)),
        _ => linear_text(row, 'Y'),
    }
}

/// `(<= (+ (* c v_i) ...) rhs)` over the variables `X_i` or `Y_i` (`letter`). An all-zero row
/// still names a variable, so that it reads back as a row over the same kind.
fn linear_text(row: &Halfspace, letter: char) -> String {
    let parts: Vec<String> = row
        .coeffs
        .iter()
        .enumerate()
        .filter(|(_, c)| **c != 0.0)
        .map(|(j, c)| format!("(* {} {letter}_{j})", num(*c)))
        .collect();
    let lhs = match &parts[..] {
        [] => format!("(* 0.0 {letter}_0)"),
        [one] => one.clone(),
        _ => format!("(+ {})", parts.join(" ")),
    };
    format!("(<= {lhs} {})", num(row.rhs))
}

/// Writes one property as VNN-LIB: declarations, the box bounds, and the unsafe region (one
/// `assert` per row when it is a single conjunction, an `or` of `and`s otherwise).
pub fn write(property: &Property) -> String {
    let mut s = String::new();
    let name = property.name.replace('\n', " ");
    let _ = writeln!(
        s,
        "; {name}: a point of the input box whose outputs satisfy the output assertions is unsafe"
    );
    let n_in = property.input.dim();
    let n_out = property.unsafe_region.outputs;
    s.push('\n');
    for i in 0..n_in {
        let _ = writeln!(s, "(declare-const X_{i} Real)");
    }
    s.push('\n');
    for j in 0..n_out {
        let _ = writeln!(s, "(declare-const Y_{j} Real)");
    }
    s.push_str("\n; input box\n");
    let b = property.input.bounds();
    for i in 0..n_in {
        let _ = writeln!(s, "(assert (>= X_{i} {}))", num(b.lo[i]));
        let _ = writeln!(s, "(assert (<= X_{i} {}))", num(b.hi[i]));
    }
    if !property.input.is_box() {
        s.push_str("\n; input constraints\n");
        for c in property.input.constraints() {
            let _ = writeln!(s, "(assert {})", linear_text(c, 'X'));
        }
    }
    s.push_str("\n; unsafe outputs\n");
    match &property.unsafe_region.disjuncts[..] {
        [one] => {
            for row in &one.rows {
                let _ = writeln!(s, "(assert {})", row_text(row));
            }
        }
        many => {
            s.push_str("(assert (or\n");
            for conj in many {
                let rows: Vec<String> = conj.rows.iter().map(row_text).collect();
                if rows.is_empty() {
                    s.push_str("    (and)\n");
                } else {
                    let _ = writeln!(s, "    (and {})", rows.join(" "));
                }
            }
            s.push_str("))\n");
        }
    }
    s
}

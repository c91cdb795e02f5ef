//! The parser: s-expressions to declarations and assertions, the disjunctive normal form,
//! and the properties (one per distinct input set).

use std::collections::HashMap;
use std::path::Path;

use super::linear::{parse_number, parse_var_name, Lin, Side, Term, Var};
use super::sexpr::{last_pos, tokenize, Pos, SExpr, Tok};
use super::{MAX_DEPTH, MAX_DNF_ENTRIES, MAX_DNF_TERMS};
use crate::property::{check_region_size, MAX_COEFFICIENTS};
use crate::{BoxRegion, Conjunction, Halfspace, InputRegion, OutputRegion, Property, SpecError};
use vigil_nn::text::excerpt;

pub(super) struct Parser<'p> {
    pub(super) path: &'p Path,
}

pub(super) struct Decls {
    pub(super) pos: HashMap<Var, Pos>,
}

impl Parser<'_> {
    pub(super) fn err(&self, pos: Pos, message: impl Into<String>) -> SpecError {
        SpecError::Parse {
            path: self.path.to_path_buf(),
            line: pos.line,
            column: pos.column,
            message: message.into(),
        }
    }

    pub(super) fn run(
        &self,
        text: &str,
        network: Option<(usize, usize)>,
    ) -> Result<Vec<Property>, SpecError> {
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
    pub(super) fn read_sexprs<'a>(&self, text: &'a str) -> Result<Vec<SExpr<'a>>, SpecError> {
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
    pub(super) fn declare(
        &self,
        items: &[SExpr],
        pos: Pos,
        decls: &mut Decls,
    ) -> Result<(), SpecError> {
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
    pub(super) fn count(&self, decls: &Decls, inputs: bool, end: Pos) -> Result<usize, SpecError> {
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

    pub(super) fn formula(&self, e: &SExpr, decls: &Decls) -> Result<Vec<Term>, SpecError> {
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
    pub(super) fn atom(&self, d: Lin, pos: Pos, t: &mut Term) -> Result<(), SpecError> {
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

    pub(super) fn term(&self, e: &SExpr, decls: &Decls) -> Result<Lin, SpecError> {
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

    pub(super) fn leaf(&self, a: &str, pos: Pos, decls: &Decls) -> Result<Lin, SpecError> {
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
    pub(super) fn product(
        &self,
        mut a: Vec<Term>,
        b: &[Term],
        pos: Pos,
    ) -> Result<Vec<Term>, SpecError> {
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

    pub(super) fn too_big(&self, pos: Pos, size: usize, terms: usize) -> SpecError {
        self.err(
            pos,
            format!(
                "the disjunctive normal form would hold {size} bounds and row entries over \
                 {terms} terms (at most {MAX_DNF_ENTRIES}: every assertion is copied into every \
                 term of an `or` before it)"
            ),
        )
    }

    pub(super) fn too_many(&self, pos: Pos) -> SpecError {
        self.err(pos, format!("the disjunctive normal form has more than {MAX_DNF_TERMS} terms"))
    }

    pub(super) fn properties(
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
        let mut never: Option<f64> = None; // the rhs of a constraint `0 <= rhs` with rhs < 0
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
            if let Some((_, rhs)) =
                term.input_rows.iter().find(|(c, rhs)| c.is_empty() && *rhs < 0.0)
            {
                never.get_or_insert(*rhs);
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
            if let Some((i, l, h)) = contradiction {
                // + 0.0: a zero bound prints as 0, not -0.
                let (l, h) = (l + 0.0, h + 0.0);
                return Err(self.err(
                    decls.pos[&Var::X(i)],
                    format!(
                        "the input constraints are contradictory: `X_{i}` must lie in [{l}, {h}]"
                    ),
                ));
            }
            let rhs = never.unwrap_or(-1.0) + 0.0;
            return Err(SpecError::File {
                path: self.path.to_path_buf(),
                message: format!(
                    "an input constraint reads 0 <= {rhs} (all its coefficients are zero), which \
                     no input satisfies"
                ),
            });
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
pub(super) fn strip_invalid(e: SpecError) -> String {
    match e {
        SpecError::Invalid(m) => m,
        other => other.to_string(),
    }
}

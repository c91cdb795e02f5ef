//! Linear expressions over the declared variables, and the terms of the disjunctive normal
//! form the assertions are kept in.

#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub(super) enum Var {
    X(usize),
    Y(usize),
}

/// `Σ coeff·var + constant`, remembering which kinds of variable were written (a row whose
/// coefficients cancel to zero is still an output row).
#[derive(Clone, Default)]
pub(super) struct Lin {
    pub(super) terms: Vec<(Var, f64)>,
    pub(super) constant: f64,
    pub(super) mentions_x: bool,
    pub(super) mentions_y: bool,
}

impl Lin {
    pub(super) fn constant(c: f64) -> Lin {
        Lin { constant: c, ..Lin::default() }
    }

    pub(super) fn var(v: Var) -> Lin {
        Lin {
            terms: vec![(v, 1.0)],
            constant: 0.0,
            mentions_x: matches!(v, Var::X(_)),
            mentions_y: matches!(v, Var::Y(_)),
        }
    }

    pub(super) fn is_constant(&self) -> bool {
        !self.mentions_x && !self.mentions_y
    }

    pub(super) fn add_scaled(&mut self, other: &Lin, scale: f64) {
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

    pub(super) fn scale(&mut self, s: f64) {
        for (_, c) in &mut self.terms {
            *c *= s;
        }
        self.constant *= s;
    }

    pub(super) fn is_finite(&self) -> bool {
        self.constant.is_finite() && self.terms.iter().all(|(_, c)| c.is_finite())
    }
}

#[derive(Clone, Copy, PartialEq, Debug)]
pub(super) enum Side {
    Lower,
    Upper,
}

/// A row `Σ c·v <= rhs` as a sparse coefficient list (the variable counts are known only at
/// the end).
pub(super) type SparseRow = (Vec<(usize, f64)>, f64);

/// One term of the disjunctive normal form.
#[derive(Clone, Default)]
pub(super) struct Term {
    pub(super) bounds: Vec<(usize, Side, f64)>,
    /// Output rows.
    pub(super) rows: Vec<SparseRow>,
    /// Input constraints over two or more inputs (an empty row: a constant comparison).
    pub(super) input_rows: Vec<SparseRow>,
}

impl Term {
    /// Entries held: one per bound, one per row plus its coefficients.
    pub(super) fn size(&self) -> usize {
        let rows = |r: &[SparseRow]| r.iter().map(|(c, _)| 1 + c.len()).sum::<usize>();
        self.bounds.len() + rows(&self.rows) + rows(&self.input_rows)
    }

    /// Adds the bounds and rows of `other`.
    pub(super) fn extend(&mut self, other: &Term) {
        self.bounds.extend_from_slice(&other.bounds);
        self.rows.extend(other.rows.iter().cloned());
        self.input_rows.extend(other.input_rows.iter().cloned());
    }

    pub(super) fn join(&self, other: &Term) -> Term {
        let mut t = self.clone();
        t.extend(other);
        t
    }
}

/// `X_<i>` / `Y_<j>` with a canonical decimal index (`X_01` is rejected so that two spellings
/// cannot name one variable).
pub(super) fn parse_var_name(name: &str) -> Option<Var> {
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
pub(super) fn parse_number(s: &str) -> Option<f64> {
    let body = s.strip_prefix(['-', '+']).unwrap_or(s);
    if !body.starts_with(|c: char| c.is_ascii_digit() || c == '.') {
        return None;
    }
    if !body.bytes().all(|b| b.is_ascii_digit() || matches!(b, b'.' | b'e' | b'E' | b'+' | b'-')) {
        return None;
    }
    s.parse::<f64>().ok().filter(|v| v.is_finite())
}

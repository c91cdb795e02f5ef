//! The writer: one property per file, every number in shortest round-trip form.

use std::fmt::Write as _;

use crate::{Halfspace, Property};

/// Shortest text that parses back to the same f64. Validated properties hold only finite
/// numbers; should an unvalidated one hold an infinity it is written as the largest finite f64
/// of that sign (and NaN as 0.0) so that the output always stays a readable file.
pub(super) fn num(v: f64) -> String {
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

pub(super) fn row_text(row: &Halfspace) -> String {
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
pub(super) fn linear_text(row: &Halfspace, letter: char) -> String {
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
    let n_out = property.unsafe_region.outputs();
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
        let _ = writeln!(s, "(assert (>= X_{i} {}))", num(b.lo()[i]));
        let _ = writeln!(s, "(assert (<= X_{i} {}))", num(b.hi()[i]));
    }
    if !property.input.is_box() {
        s.push_str("\n; input constraints\n");
        for c in property.input.constraints() {
            let _ = writeln!(s, "(assert {})", linear_text(c, 'X'));
        }
    }
    s.push_str("\n; unsafe outputs\n");
    match property.unsafe_region.disjuncts() {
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

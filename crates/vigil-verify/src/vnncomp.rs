//! VNN-COMP result files: the first line is `sat`, `unsat`, `unknown` or `timeout`; a `sat`
//! line is followed by the counterexample as an s-expression of `(X_i value)` and `(Y_j value)`
//! pairs, which the competition's scripts re-check with onnxruntime.

use crate::{combined_verdict, Counterexample, Report, Verdict};

/// The result-file text for an instance made of `reports` (one per input box of the VNN-LIB
/// file). `unknown` becomes `timeout` when any box stopped on the time budget, as the
/// competition's scripts expect.
pub fn result_text(reports: &[Report]) -> String {
    match combined_verdict(reports) {
        Verdict::Sat => {
            let cex = reports
                .iter()
                .find_map(|r| r.counterexample.as_ref())
                .expect("a sat report carries its counterexample");
            format!("sat\n{}", assignment(cex))
        }
        Verdict::Unsat => "unsat\n".to_string(),
        Verdict::Unknown => {
            if reports.iter().any(|r| r.stop == crate::Stop::Timeout) {
                "timeout\n".to_string()
            } else {
                "unknown\n".to_string()
            }
        }
    }
}

/// The result-file text of a decided verdict: `sat` with its counterexample, or `unsat` (the
/// file [`result_text`] writes for the finished instance, available as soon as the verdict is
/// known). `None` for `unknown`, or `sat` without a counterexample.
pub fn verdict_text(verdict: Verdict, counterexample: Option<&Counterexample>) -> Option<String> {
    match verdict {
        Verdict::Sat => counterexample.map(|c| format!("sat\n{}", assignment(c))),
        Verdict::Unsat => Some("unsat\n".to_string()),
        Verdict::Unknown => None,
    }
}

/// `((X_0 v) (X_1 v) ... (Y_0 v) ...)`, one pair per line, with values printed exactly (an f32
/// printed through f64's shortest round-trip form parses back to the same f32).
pub fn assignment(cex: &Counterexample) -> String {
    let mut lines = Vec::with_capacity(cex.inputs.len() + cex.outputs.len());
    for (i, v) in cex.inputs.iter().enumerate() {
        lines.push(format!("(X_{i} {:e})", *v as f64));
    }
    for (j, v) in cex.outputs.iter().enumerate() {
        lines.push(format!("(Y_{j} {:e})", *v as f64));
    }
    format!("({})\n", lines.join("\n "))
}

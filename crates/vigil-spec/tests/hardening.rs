//! Issue 9, vigil-spec: every class of hostile property file, built inside the test.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;
use vigil_spec::{toml_format, vnnlib, BoxRegion, OutputRegion, SpecError};
use vigil_spec::{MAX_COEFFICIENTS, MAX_DIMS};

fn toml_err(text: &str) -> String {
    toml_format::parse(text, Path::new("p.toml")).unwrap_err().to_string()
}

fn vnnlib_err(text: &str) -> String {
    vnnlib::parse(text, Path::new("p.vnnlib")).unwrap_err().to_string()
}

/// One-line, bounded, escaped.
fn assert_clean(msg: &str) {
    assert!(!msg.contains('\n') && !msg.contains('\u{1b}'), "{msg:?}");
    assert!(msg.chars().count() < 600, "{} chars: {msg}", msg.chars().count());
}

fn nav_toml(name: &str, extra: &str) -> String {
    format!(
        "[[property]]\nname = \"{name}\"\ninputs = 13\noutputs = 6\ninput.default = [0.0, 1.0]\n\
         {extra}\nunsafe.argmax = 4\n"
    )
}

const TWO_IN_TWO_OUT: &str = "(declare-const X_0 Real)\n(declare-const X_1 Real)\n\
                              (declare-const Y_0 Real)\n(declare-const Y_1 Real)\n";

// --- Box widths in f32 -------------------------------------------------------------------

#[test]
fn boxes_that_overflow_f32_are_refused_naming_property_and_input() {
    // Width 6e38 overflows f32, although both bounds fit.
    let msg = toml_err(&nav_toml("wide", "input.bounds = { 3 = [-3e38, 3e38] }"));
    assert!(msg.contains("property `wide`: input: input 3 spans"), "{msg}");
    assert!(msg.contains("overflows f32"), "{msg}");
    // A bound beyond f32.
    let msg = toml_err(&nav_toml("far", "input.bounds = { 0 = [0.0, 1e39] }"));
    assert!(msg.contains("property `far`") && msg.contains("input 0 has a bound beyond"), "{msg}");

    let text = format!(
        "{TWO_IN_TWO_OUT}(assert (>= X_0 -3e38))\n(assert (<= X_0 3e38))\n\
         (assert (>= X_1 0))\n(assert (<= X_1 1))\n(assert (>= Y_0 Y_1))\n"
    );
    let msg = vnnlib_err(&text);
    assert!(msg.contains("property `p`: input 0 spans"), "{msg}");
    // Directly.
    assert!(BoxRegion::new(vec![-2e38], vec![2e38]).is_err());
    assert!(BoxRegion::new(vec![-1.7e38], vec![1.7e38]).is_ok());
}

// --- State precision ---------------------------------------------------------------------

#[test]
fn a_state_on_an_edge_is_inside() {
    let b = BoxRegion::new(vec![0.0, -1.0], vec![0.05, 1.0]).unwrap();
    assert!(b.contains_f64(&[0.05, 1.0]));
    assert!(b.contains_f64(&[0.0, -1.0]));
    assert!(!b.contains_f64(&[0.050000001, 0.0]));
    // The f32 path: 0.05f32 is above 0.05 in f64, but it is the f32 the bound rounds to.
    assert!((0.05f32 as f64) > 0.05);
    assert!(b.contains(&[0.05f32, 1.0]));
    assert!(!b.contains(&[0.05f32.next_up(), 1.0]));
    assert!(!b.contains(&[0.0f32.next_down(), 0.0]));
}

// --- Non-finite outputs ------------------------------------------------------------------

#[test]
fn non_finite_outputs_are_not_classified() {
    let r = OutputRegion::argmax_is(3, 0).unwrap();
    assert_eq!(r.contains_finite(&[1.0, 0.0, 0.0]), Some(true));
    assert_eq!(r.contains_finite(&[0.0, 1.0, 0.0]), Some(false));
    assert_eq!(r.contains_finite(&[f32::NAN, 0.0, 0.0]), None);
    assert_eq!(r.contains_finite(&[0.0, f32::INFINITY, 0.0]), None);
    // What `contains` alone says about NaN: never unsafe for a region with rows — the reason
    // callers must check finiteness first.
    assert!(!r.contains(&[f32::NAN, f32::NAN, f32::NAN]));
}

// --- Sizes before allocation -------------------------------------------------------------

#[test]
fn toml_sizes_are_checked_before_allocating() {
    let start = Instant::now();
    let sized = |inputs: &str, outputs: &str| {
        format!(
            "[[property]]\nname = \"big\"\ninputs = {inputs}\noutputs = {outputs}\n\
             input.default = [0.0, 1.0]\nunsafe.argmax = 0\n"
        )
    };
    let msg = toml_err(&sized("10000000000000000000", "6"));
    assert!(
        msg.contains("inputs = 10000000000000000000 is more than the 1048576 supported"),
        "{msg}"
    );
    let msg = toml_err(&sized("1000000000", "6"));
    assert!(msg.contains("inputs = 1000000000 is more than"), "{msg}");
    // 10^5 outputs: "arg-max is 0" would be 10^10 coefficients.
    let msg = toml_err(&sized("13", "100000"));
    assert!(msg.contains("99999 rows over 100000 outputs would take the file past"), "{msg}");
    // Many properties that each fit but together do not: 4096 outputs take 4095 · 4096.
    let mut text = String::new();
    for k in 0..3 {
        text.push_str(&sized("13", "4096").replace("\"big\"", &format!("\"p{k}\"")));
    }
    let msg = toml_err(&text);
    assert!(msg.contains("property `p1`") && msg.contains("past 16777216 numbers"), "{msg}");
    assert_clean(&msg);
    assert!(start.elapsed().as_secs_f64() < 5.0, "{:?}", start.elapsed());
    assert_eq!(MAX_DIMS, 1 << 20);
    assert_eq!(MAX_COEFFICIENTS, 1 << 24);
}

#[test]
fn toml_checked_against_the_network_first() {
    let text = nav_toml("p", "");
    let err = toml_format::parse_for(&text, Path::new("p.toml"), Some((5, 5))).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("property `p` has 13 inputs but the network has 5"), "{msg}");
    assert!(toml_format::parse_for(&text, Path::new("p.toml"), Some((13, 6))).is_ok());
}

#[test]
fn vnnlib_dnf_blow_up_is_refused_at_the_line_that_causes_it() {
    // An `or` of 10^4 input boxes, then 10^5 output assertions: 10^9 rows if copied.
    let mut text = String::from(TWO_IN_TWO_OUT);
    text.push_str("(assert (or\n");
    for i in 0..10_000 {
        let _ = writeln!(text, "  (and (>= X_0 {i}) (<= X_0 {}) (>= X_1 0) (<= X_1 1))", i + 1);
    }
    text.push_str("))\n");
    for _ in 0..100_000 {
        text.push_str("(assert (>= Y_0 Y_1))\n");
    }
    assert!(text.len() > 2_000_000);
    let start = Instant::now();
    let err = vnnlib::parse(&text, Path::new("blow.vnnlib")).unwrap_err();
    let msg = err.to_string();
    let SpecError::Parse { line, .. } = err else { panic!("{msg}") };
    assert!(line > 10_006, "{msg}");
    assert!(msg.contains("disjunctive normal form would hold"), "{msg}");
    assert!(start.elapsed().as_secs_f64() < 10.0, "{:?}", start.elapsed());
    assert_clean(&msg);

    // The same number of boxes with one output assertion is fine (10^4 properties).
    let mut small = String::from(TWO_IN_TWO_OUT);
    small.push_str("(assert (or\n");
    for i in 0..10_000 {
        let _ = writeln!(small, "  (and (>= X_0 {i}) (<= X_0 {}) (>= X_1 0) (<= X_1 1))", i + 1);
    }
    small.push_str("))\n(assert (>= Y_0 Y_1))\n");
    let start = Instant::now();
    let props = vnnlib::parse(&small, Path::new("boxes.vnnlib")).unwrap();
    assert_eq!(props.len(), 10_000);
    assert!(start.elapsed().as_secs_f64() < 5.0, "{:?}", start.elapsed());
}

#[test]
fn vnnlib_dense_rows_are_bounded() {
    // 3000 outputs declared, 10^4 rows: 3·10^7 dense coefficients.
    let mut text = String::from("(declare-const X_0 Real)\n");
    for j in 0..3000 {
        let _ = writeln!(text, "(declare-const Y_{j} Real)");
    }
    text.push_str("(assert (>= X_0 0))\n(assert (<= X_0 1))\n");
    for _ in 0..10_000 {
        text.push_str("(assert (>= Y_0 Y_1))\n");
    }
    let msg = vnnlib_err(&text);
    assert!(msg.contains("rows × 3000 outputs") && msg.contains("16777216"), "{msg}");
}

#[test]
fn vnnlib_checked_against_the_network() {
    let text = format!(
        "{TWO_IN_TWO_OUT}(assert (>= X_0 0))\n(assert (<= X_0 1))\n(assert (>= X_1 0))\n\
         (assert (<= X_1 1))\n(assert (>= Y_0 Y_1))\n"
    );
    let msg =
        vnnlib::parse_for(&text, Path::new("p.vnnlib"), Some((13, 6))).unwrap_err().to_string();
    assert!(msg.contains("declares 2 inputs but the network has 13"), "{msg}");
}

// --- Messages ----------------------------------------------------------------------------

#[test]
fn a_huge_bad_literal_is_not_echoed_whole() {
    let literal = format!("1{}x", "2".repeat(1 << 20));
    let text = format!("{TWO_IN_TWO_OUT}(assert (>= X_0 {literal}))\n");
    let msg = vnnlib_err(&text);
    assert!(msg.contains("is not a valid finite number") && msg.contains('…'), "{msg}");
    assert_clean(&msg);

    let msg = toml_err(&nav_toml("p", &format!("input.bounds = {{ 3 = [0.0, {literal}] }}")));
    assert_clean(&msg);
    let key = "k".repeat(100_000);
    let msg = toml_err(&nav_toml("p", &format!("input.bounds = {{ {key} = [0.0, 1.0] }}")));
    assert!(msg.contains("is not an input index"), "{msg}");
    assert_clean(&msg);
}

#[test]
fn a_byte_order_mark_is_accepted_in_both_formats() {
    let toml = format!("\u{feff}{}", nav_toml("p", ""));
    assert_eq!(toml_format::parse(&toml, Path::new("p.toml")).unwrap().len(), 1);
    let v = format!(
        "\u{feff}{TWO_IN_TWO_OUT}(assert (>= X_0 0))\n(assert (<= X_0 1))\n(assert (>= X_1 0))\n\
         (assert (<= X_1 1))\n(assert (>= Y_0 Y_1))\n"
    );
    assert_eq!(vnnlib::parse(&v, Path::new("p.vnnlib")).unwrap().len(), 1);
}

#[test]
fn names_are_escaped_in_messages() {
    let evil = "p\\n\\u001b[31mred";
    let text = format!("{}{}", nav_toml(evil, ""), nav_toml(evil, ""));
    let msg = toml_err(&text);
    assert!(msg.contains("is used twice"), "{msg}");
    assert!(msg.contains("p\\n\\u{1b}[31mred"), "{msg}");
    assert_clean(&msg);
    let msg = toml_err(&nav_toml(evil, "input.bounds = { 99 = [0.0, 1.0] }"));
    assert_clean(&msg);
}

// --- Silently accepted -------------------------------------------------------------------

#[test]
fn an_input_listed_twice_is_an_error() {
    let msg = toml_err(&nav_toml("p", "input.bounds = { 1 = [0.0, 0.5], \"01\" = [0.5, 1.0] }"));
    assert!(msg.contains("input.bounds lists input 1 twice (keys `01` and `1`)"), "{msg}");
    let msg = toml_err(&nav_toml("p", "input.bounds = { 2 = [0.0, 0.5], \" 2\" = [0.5, 1.0] }"));
    assert!(msg.contains("lists input 2 twice"), "{msg}");
}

#[test]
fn duplicate_property_names_are_an_error() {
    let msg = toml_err(&format!("{}{}", nav_toml("same", ""), nav_toml("same", "")));
    assert!(msg.contains("property name `same` is used twice"), "{msg}");
    // VNN-LIB names its properties after the file, `#k` per box: never twice.
    let text = format!(
        "{TWO_IN_TWO_OUT}(assert (or (and (>= X_0 0) (<= X_0 1)) (and (>= X_0 2) (<= X_0 3))))\n\
         (assert (>= X_1 0))\n(assert (<= X_1 1))\n(assert (>= Y_0 Y_1))\n"
    );
    let props = vnnlib::parse(&text, Path::new("two.vnnlib")).unwrap();
    let names: Vec<&str> = props.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["two#0", "two#1"]);
}

// --- Trivially unsafe disjuncts ------------------------------------------------------------

#[test]
fn a_disjunct_without_output_constraints_makes_everything_unsafe() {
    // Mixed: `(or (<= X_0 0.5) (>= Y_0 Y_1))` gives a box X_0 ≤ 0.5 with no output row.
    let text = format!(
        "{TWO_IN_TWO_OUT}(assert (>= X_0 0))\n(assert (<= X_0 1))\n(assert (>= X_1 0))\n\
         (assert (<= X_1 1))\n(assert (or (<= X_0 0.5) (>= Y_0 Y_1)))\n"
    );
    let props = vnnlib::parse(&text, Path::new("mixed.vnnlib")).unwrap();
    let trivial = props.iter().find(|p| p.input.bounds().hi()[0] == 0.5).unwrap();
    assert!(trivial.unsafe_region.disjuncts().iter().any(|c| c.rows.is_empty()));
    assert!(trivial.unsafe_region.contains(&[0.0, 1.0]));
    // No `Y` assertion at all.
    let text = format!(
        "{TWO_IN_TWO_OUT}(assert (>= X_0 0))\n(assert (<= X_0 1))\n(assert (>= X_1 0))\n\
         (assert (<= X_1 1))\n"
    );
    let props = vnnlib::parse(&text, Path::new("none.vnnlib")).unwrap();
    assert_eq!(props.len(), 1);
    assert!(props[0].unsafe_region.disjuncts()[0].rows.is_empty());
}

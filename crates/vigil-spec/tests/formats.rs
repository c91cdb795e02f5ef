//! Property file formats: VNN-LIB (against the ACAS Xu and navigation benchmark files) and the
//! TOML format, including the shipped example files.
//!
//! The example VNN-LIB files are generated from `examples/properties/nav.toml` by the writer;
//! run with `VIGIL_BLESS=1` to rewrite them after a deliberate change of the writer.

use std::path::{Path, PathBuf};

use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use vigil_spec::{
    toml_format, vnnlib, BoxRegion, Conjunction, Halfspace, OutputRegion, Property, SpecError,
};

/// The repository's test data folder, `data/` (see `data/README.md`).
fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data")
}

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/properties")
}

fn acas_path(k: usize) -> PathBuf {
    data_dir().join(format!("acasxu/vnnlib/prop_{k}.vnnlib"))
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn parse_file(path: &Path) -> Vec<Property> {
    vnnlib::parse(&read(path), path).unwrap_or_else(|e| panic!("{e}"))
}

fn acas(k: usize) -> Vec<Property> {
    parse_file(&acas_path(k))
}

fn nav_files() -> Vec<PathBuf> {
    vec![data_dir().join("nav/p_forward.vnnlib"), data_dir().join("nav/p_forward_slice5.vnnlib")]
}

fn row(n: usize, entries: &[(usize, f64)], rhs: f64) -> Halfspace {
    let mut coeffs = vec![0.0; n];
    for &(j, c) in entries {
        coeffs[j] = c;
    }
    Halfspace { coeffs, rhs }
}

/// The rows of a single-conjunction region as a sorted list, to compare regardless of order.
fn row_set(c: &Conjunction) -> Vec<(Vec<u64>, u64)> {
    let mut v: Vec<_> = c
        .rows
        .iter()
        .map(|r| {
            // +0.0 for -0.0 so that equal numbers compare equal bit for bit.
            let bits = |x: f64| (x + 0.0).to_bits();
            (r.coeffs.iter().map(|c| bits(*c)).collect(), bits(r.rhs))
        })
        .collect();
    v.sort();
    v
}

fn vnn_err(text: &str) -> (usize, usize, String) {
    match vnnlib::parse(text, Path::new("t.vnnlib")) {
        Err(SpecError::Parse { line, column, message, path }) => {
            assert_eq!(path, Path::new("t.vnnlib"));
            (line, column, message)
        }
        Err(other) => panic!("expected a parse error, got {other}"),
        Ok(p) => panic!("expected a parse error, got {p:?}"),
    }
}

fn vnn_ok(text: &str) -> Vec<Property> {
    vnnlib::parse(text, Path::new("t.vnnlib")).unwrap_or_else(|e| panic!("{e}"))
}

const HEADER: &str = "(declare-const X_0 Real)\n(declare-const X_1 Real)\n(declare-const Y_0 Real)\n(declare-const Y_1 Real)\n(declare-const Y_2 Real)\n";
const BOX: &str =
    "(assert (>= X_0 0.0))\n(assert (<= X_0 1.0))\n(assert (>= X_1 -1.0))\n(assert (<= X_1 1.0))\n";

// ------------------------------------------------------------------------------------------
// VNN-LIB: the benchmark files

#[test]
fn all_acas_properties_parse() {
    for k in 1..=10 {
        let props = acas(k);
        let expected = if k == 6 { 2 } else { 1 };
        assert_eq!(props.len(), expected, "prop_{k}");
        for p in &props {
            p.check_dims(5, 5).unwrap();
        }
        if k != 6 {
            assert_eq!(props[0].name, format!("prop_{k}"));
        }
    }
}

#[test]
fn acas_prop_1_box_and_row() {
    let p = &acas(1)[0];
    assert_eq!(p.input.bounds().lo(), vec![0.6, -0.5, -0.5, 0.45, -0.5]);
    assert_eq!(p.input.bounds().hi(), vec![0.679857769, 0.5, 0.5, 0.5, -0.45]);
    assert_eq!(p.unsafe_region.disjuncts().len(), 1);
    assert_eq!(p.unsafe_region.disjuncts()[0].rows, vec![row(5, &[(0, -1.0)], -3.991125645861615)]);
}

#[test]
fn acas_prop_3_is_coc_minimal() {
    // (assert (<= Y_0 Y_j)) for j = 1..4: y0 - yj <= 0, in the file's order.
    let p = &acas(3)[0];
    let expected: Vec<Halfspace> = (1..5).map(|j| row(5, &[(0, 1.0), (j, -1.0)], 0.0)).collect();
    assert_eq!(p.unsafe_region.disjuncts().len(), 1);
    assert_eq!(p.unsafe_region.disjuncts()[0].rows, expected);
    assert_eq!(p.input.bounds().lo(), vec![-0.303531156, -0.009549297, 0.493380324, 0.3, 0.3]);
    assert_eq!(p.input.bounds().hi(), vec![-0.298552812, 0.009549297, 0.5, 0.5, 0.5]);
    // The output (0, 1, 1, 1, 1) has COC minimal: unsafe; (1, 0, 1, 1, 1) does not.
    assert!(p.unsafe_region.contains(&[0.0, 1.0, 1.0, 1.0, 1.0]));
    assert!(!p.unsafe_region.contains(&[1.0, 0.0, 1.0, 1.0, 1.0]));
}

#[test]
fn acas_prop_4_fixes_an_input() {
    let p = &acas(4)[0];
    assert_eq!(p.input.bounds().lo()[2], 0.0);
    assert_eq!(p.input.bounds().hi()[2], 0.0);
    assert_eq!(p.input.bounds().free_dims(), vec![0, 1, 3, 4]);
}

#[test]
fn acas_prop_6_gives_two_boxes() {
    let props = acas(6);
    assert_eq!(props[0].name, "prop_6#0");
    assert_eq!(props[1].name, "prop_6#1");
    assert_eq!(
        props[0].input.bounds().lo(),
        vec![-0.129289109, 0.11140846, -0.499999896, -0.5, -0.5]
    );
    assert_eq!(
        props[0].input.bounds().hi(),
        vec![0.700434925, 0.499999896, -0.499204121, 0.5, 0.5]
    );
    assert_eq!(
        props[1].input.bounds().lo(),
        vec![-0.129289109, -0.499999896, -0.499999896, -0.5, -0.5]
    );
    assert_eq!(
        props[1].input.bounds().hi(),
        vec![0.700434925, -0.11140846, -0.499204121, 0.5, 0.5]
    );
    // Both boxes share the output disjunction "COC is not minimal": (<= Y_j Y_0), j = 1..4.
    let expected: Vec<Conjunction> =
        (1..5).map(|j| Conjunction { rows: vec![row(5, &[(j, 1.0), (0, -1.0)], 0.0)] }).collect();
    for p in &props {
        assert_eq!(p.unsafe_region.disjuncts(), expected);
    }
}

#[test]
fn acas_output_disjunctions() {
    // prop_k -> (number of disjuncts, rows per disjunct), read off the files.
    for (k, disjuncts, rows) in [(2, 1, 4), (5, 4, 1), (7, 2, 3), (8, 3, 2), (9, 4, 1), (10, 4, 1)]
    {
        let p = &acas(k)[0];
        assert_eq!(p.unsafe_region.disjuncts().len(), disjuncts, "prop_{k}");
        for c in p.unsafe_region.disjuncts() {
            assert_eq!(c.rows.len(), rows, "prop_{k}");
        }
    }
    // prop_7: (and (<= Y_4 Y_0) (<= Y_4 Y_1) (<= Y_4 Y_2)) is the second disjunct.
    let p = &acas(7)[0];
    let expected: Vec<Halfspace> = (0..3).map(|j| row(5, &[(4, 1.0), (j, -1.0)], 0.0)).collect();
    assert_eq!(p.unsafe_region.disjuncts()[1].rows, expected);
}

#[test]
fn nav_files_are_argmax_forward() {
    let argmax = OutputRegion::argmax_is(6, 4).unwrap();
    for path in nav_files() {
        let props = parse_file(&path);
        assert_eq!(props.len(), 1);
        let p = &props[0];
        p.check_dims(13, 6).unwrap();
        assert_eq!(p.unsafe_region.disjuncts().len(), 1);
        assert_eq!(row_set(&p.unsafe_region.disjuncts()[0]), row_set(&argmax.disjuncts()[0]));
        assert_eq!((p.input.bounds().lo()[5], p.input.bounds().hi()[5]), (0.0, 0.05));
        assert_eq!((p.input.bounds().lo()[11], p.input.bounds().hi()[11]), (-1.0, 1.0));
    }
    let slice = &parse_file(&nav_files()[1])[0];
    assert_eq!(slice.input.bounds().free_dims(), vec![0, 1, 5, 11, 12]);
    assert_eq!(slice.input.bounds().lo()[2], 1.0);
}

// ------------------------------------------------------------------------------------------
// VNN-LIB: round trips

fn assert_round_trip(p: &Property) {
    let text = vnnlib::write(p);
    assert!(!text.contains("inf") && !text.contains("NaN"));
    let back = vnnlib::parse(&text, Path::new(&format!("{}.vnnlib", p.name)))
        .unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert_eq!(back, vec![p.clone()], "{text}");
}

#[test]
fn vnnlib_round_trip_benchmarks() {
    let mut all: Vec<Property> = (1..=10).flat_map(acas).collect();
    for path in nav_files() {
        all.extend(parse_file(&path));
    }
    all.extend(nav_toml());
    assert_eq!(all.len(), 11 + 2 + 3);
    for p in &all {
        assert_round_trip(p);
    }
}

#[test]
fn vnnlib_round_trip_awkward_numbers_and_rows() {
    let n = 3;
    let input = BoxRegion::new(
        vec![-1e-300, 0.1 + 0.2, -123456789.125],
        vec![5e-324, 3.0e38, -123456789.125],
    )
    .unwrap();
    let rows = vec![
        row(n, &[(0, 1.0), (2, -1.0)], 0.0), // (<= Y_0 Y_2)
        row(n, &[(2, 1.0), (0, -1.0)], 0.0), // (<= Y_2 Y_0)
        row(n, &[(1, 1.0)], -2.5e-7),        // (<= Y_1 c)
        row(n, &[(1, -1.0)], 1.0 / 3.0),     // (>= Y_1 c)
        row(n, &[(0, 1.0), (1, -1.0)], 0.5), // general: rhs is not 0
        row(n, &[(0, 0.3), (1, -2.0), (2, 1e-12)], -7.0),
        row(n, &[], 1.0), // all-zero coefficients
    ];
    let single = OutputRegion::new(n, vec![Conjunction { rows: rows.clone() }]).unwrap();
    assert_round_trip(&Property::new("single", input.clone(), single));
    let several = OutputRegion::new(
        n,
        vec![
            Conjunction { rows: rows[..3].to_vec() },
            Conjunction { rows: vec![] },
            Conjunction { rows: rows[3..].to_vec() },
        ],
    )
    .unwrap();
    assert_round_trip(&Property::new("several", input.clone(), several));
    let everything = OutputRegion::new(n, vec![Conjunction { rows: vec![] }]).unwrap();
    assert_round_trip(&Property::new("everything", input.clone(), everything));
    let near = OutputRegion::near(&[0.1, -0.7, 3.0], 0.05).unwrap();
    assert_round_trip(&Property::new("near", input, near));
}

#[test]
fn vnnlib_round_trip_large_box() {
    // An image-sized box (CIFAR: 3072 inputs) with a 10-way arg-max.
    let n = 3072;
    let lo: Vec<f64> = (0..n).map(|i| i as f64 / n as f64 - 0.5).collect();
    let hi: Vec<f64> = lo.iter().map(|l| l + 1.0 / 255.0).collect();
    let p = Property::new(
        "big",
        BoxRegion::new(lo, hi).unwrap(),
        OutputRegion::argmax_in(10, &[3, 7]).unwrap(),
    );
    assert_round_trip(&p);
}

#[test]
fn writer_uses_readable_rows() {
    let p = &acas(7)[0];
    let text = vnnlib::write(p);
    assert!(text.contains("(assert (or\n"));
    assert!(text.contains("    (and (<= Y_3 Y_0) (<= Y_3 Y_1) (<= Y_3 Y_2))\n"), "{text}");
    assert!(text.contains("(declare-const X_4 Real)\n"));
    assert!(text.contains("(assert (>= X_0 -0.328422877))\n"));
    let text = vnnlib::write(&acas(1)[0]);
    assert!(text.contains("(assert (>= Y_0 3.991125645861615))\n"), "{text}");
    let general = Property::new(
        "g",
        BoxRegion::new(vec![0.0], vec![1.0]).unwrap(),
        OutputRegion::new(2, vec![Conjunction { rows: vec![row(2, &[(0, 2.0), (1, -0.5)], 1.0)] }])
            .unwrap(),
    );
    assert!(vnnlib::write(&general).contains("(assert (<= (+ (* 2.0 Y_0) (* -0.5 Y_1)) 1.0))"));
}

// ------------------------------------------------------------------------------------------
// VNN-LIB: the accepted language

#[test]
fn linear_terms_and_operators() {
    let text = format!(
        "{HEADER}; comment (with parens\n(assert (= X_0 2.5e-1)) (assert (< -1 X_1)) (assert (> 1E0 X_1))\n\
         (assert (<= (+ (* 2 Y_0) (- Y_1) -1e-1) (* Y_2 0.5)))\n\
         (assert (>= (- Y_0 Y_1 Y_2) (* 2 (- 3))))\n\
         (assert (<= Y_0 Y_1 Y_2))\n\
         (assert (= Y_2 (+ Y_0 1)))\n"
    );
    let props = vnn_ok(&text);
    assert_eq!(props.len(), 1);
    let p = &props[0];
    assert_eq!(p.name, "t");
    assert_eq!(p.input.bounds().lo(), vec![0.25, -1.0]);
    assert_eq!(p.input.bounds().hi(), vec![0.25, 1.0]);
    let rows = &p.unsafe_region.disjuncts()[0].rows;
    let expected = vec![
        // 2 y0 - y1 - 0.1 - 0.5 y2 <= 0
        row(3, &[(0, 2.0), (1, -1.0), (2, -0.5)], 0.1),
        // -(y0 - y1 - y2) + (-6) <= 0  ->  -y0 + y1 + y2 <= 6
        row(3, &[(0, -1.0), (1, 1.0), (2, 1.0)], 6.0),
        row(3, &[(0, 1.0), (1, -1.0)], 0.0),
        row(3, &[(1, 1.0), (2, -1.0)], 0.0),
        // y2 = y0 + 1: y2 - y0 <= 1 and y0 - y2 <= -1
        row(3, &[(2, 1.0), (0, -1.0)], 1.0),
        row(3, &[(2, -1.0), (0, 1.0)], -1.0),
    ];
    assert_eq!(rows, &expected);
}

#[test]
fn input_bounds_on_either_side_and_scaled() {
    let text = format!(
        "{HEADER}(assert (<= 0 X_0)) (assert (>= 1 X_0)) (assert (<= (* 2 X_1) 4)) (assert (<= (- X_1) 2))\n(assert (<= Y_0 Y_1))"
    );
    let p = &vnn_ok(&text)[0];
    assert_eq!(p.input.bounds().lo(), vec![0.0, -2.0]);
    assert_eq!(p.input.bounds().hi(), vec![1.0, 2.0]);
}

#[test]
fn no_output_atoms_means_everything_unsafe() {
    let p = &vnn_ok(&format!("{HEADER}{BOX}"))[0];
    assert_eq!(p.unsafe_region.disjuncts(), vec![Conjunction { rows: vec![] }]);
    assert!(p.unsafe_region.contains(&[5.0, -3.0, 0.0]));
    assert_eq!(p.unsafe_region.outputs(), 3);
}

#[test]
fn input_disjunction_groups_identical_boxes_and_drops_empty_ones() {
    // (X_0 in [0, 0.5] or X_0 in [0.5, 1]) and (y0 <= y1 or y2 <= 0) gives two boxes with two
    // disjuncts each; the contradictory combination with X_0 >= 2 disappears.
    let text = format!(
        "{HEADER}(assert (or (and (>= X_0 0) (<= X_0 0.5)) (and (>= X_0 0.5) (<= X_0 1)) (and (>= X_0 2) (<= X_0 1))))\n\
         (assert (>= X_1 0)) (assert (<= X_1 1))\n(assert (or (<= Y_0 Y_1) (<= Y_2 0)))"
    );
    let props = vnnlib::parse(&text, Path::new("dir/split.vnnlib")).unwrap();
    assert_eq!(props.len(), 2);
    assert_eq!(props[0].name, "split#0");
    assert_eq!(props[1].name, "split#1");
    assert_eq!(props[0].input.bounds().hi()[0], 0.5);
    assert_eq!(props[1].input.bounds().lo()[0], 0.5);
    for p in &props {
        assert_eq!(p.unsafe_region.disjuncts().len(), 2);
    }
}

// ------------------------------------------------------------------------------------------
// VNN-LIB: errors with positions

#[test]
fn errors_name_line_and_column() {
    // Unclosed `(`: reported where the command opens.
    let (l, c, m) = vnn_err("(declare-const X_0 Real)\n  (assert (<= X_0 1.0)\n");
    assert_eq!((l, c), (2, 3), "{m}");
    assert!(m.contains("unbalanced"), "{m}");
    // Stray `)`.
    let (l, c, m) = vnn_err("(declare-const X_0 Real))\n");
    assert_eq!((l, c), (1, 25), "{m}");
    // Unknown operator inside a formula.
    let (l, c, m) = vnn_err(&format!("{HEADER}{BOX}(assert (and (<= Y_0 1) (foo Y_1 2)))"));
    assert_eq!((l, c), (10, 26), "{m}");
    assert!(m.contains("`foo`"), "{m}");
    // Unknown operator inside a term.
    let (l, c, m) = vnn_err(&format!("{HEADER}{BOX}(assert (<= (/ Y_0 2) 1))"));
    assert_eq!((l, c), (10, 14), "{m}");
    assert!(m.contains("`/`"), "{m}");
    // Undeclared variable.
    let (l, c, m) = vnn_err(&format!("{HEADER}{BOX}\n\n   (assert (<= Y_3 1.0))"));
    assert_eq!((l, c), (12, 16), "{m}");
    assert!(m.contains("undeclared variable `Y_3`"), "{m}");
    // Used before being declared.
    let (l, c, _) = vnn_err("(assert (<= X_0 1))\n(declare-const X_0 Real)");
    assert_eq!((l, c), (1, 13));
    // Index gap: X_2 without X_1.
    let (l, c, m) = vnn_err("(declare-const X_0 Real)\n(declare-const X_2 Real)\n(declare-const Y_0 Real)\n(assert (<= Y_0 1))");
    assert_eq!((l, c), (2, 16), "{m}");
    assert!(m.contains("X_1"), "{m}");
    // Non-Real sort.
    let (l, c, m) = vnn_err("(declare-const X_0 Int)");
    assert_eq!((l, c), (1, 20), "{m}");
    assert!(m.contains("`Int`"), "{m}");
    // Duplicate declaration.
    let (l, c, m) = vnn_err("(declare-const X_0 Real)\n(declare-const X_0 Real)");
    assert_eq!((l, c), (2, 16), "{m}");
    assert!(m.contains("twice"), "{m}");
    // Numbers that do not parse or are not finite.
    for bad in ["1.2.3", "inf", "-NaN", "1e999", "0x10", "--1", "1e"] {
        let (l, c, m) = vnn_err(&format!("{HEADER}{BOX}(assert (<= Y_0 {bad}))"));
        assert_eq!((l, c), (10, 17), "{bad}: {m}");
    }
    let (_, _, m) = vnn_err(&format!("{HEADER}{BOX}(assert (<= Y_0 1e999))"));
    assert!(m.contains("`1e999`"), "{m}");
    // Columns count characters, not bytes.
    let (l, c, _) = vnn_err("; é\n(declare-const é Real)");
    assert_eq!((l, c), (2, 16));
    // Unknown command.
    let (l, c, m) = vnn_err(&format!("{HEADER}(check-sat)"));
    assert_eq!((l, c), (6, 2), "{m}");
}

#[test]
fn semantic_errors_name_the_place() {
    // Mixing inputs and outputs: reported at the comparison.
    let (l, c, m) = vnn_err(&format!("{HEADER}{BOX}(assert (or (<= Y_0 1)\n  (<= X_0 Y_0)))"));
    assert_eq!((l, c), (11, 3), "{m}");
    assert!(m.contains("mixes inputs"), "{m}");
    // A product of two inputs (a linear comparison of two inputs is an input constraint).
    let (l, c, m) = vnn_err(&format!("{HEADER}{BOX}(assert (<= (* X_0 X_1) 0.5))"));
    assert_eq!((l, c), (10, 14), "{m}");
    assert!(m.contains("constant factors"), "{m}");
    // Nonlinear product.
    let (l, c, m) = vnn_err(&format!("{HEADER}{BOX}(assert (<= (* Y_0 Y_1) 1))"));
    assert_eq!((l, c), (10, 14), "{m}");
    assert!(m.contains("constant factors"), "{m}");
    // An input without an upper bound: reported at its declaration, naming it.
    let (l, c, m) =
        vnn_err(&format!("{HEADER}(assert (>= X_0 0)) (assert (<= X_0 1)) (assert (>= X_1 0))"));
    assert_eq!((l, c), (2, 16), "{m}");
    assert!(m.contains("`X_1` has no upper bound"), "{m}");
    let (_, _, m) = vnn_err(&format!("{HEADER}(assert (>= X_0 0)) (assert (<= X_0 1))"));
    assert!(m.contains("`X_1` has no bounds"), "{m}");
    // Contradictory bounds everywhere.
    let (_, _, m) = vnn_err(&format!("{HEADER}{BOX}(assert (>= X_1 2))"));
    assert!(m.contains("contradictory") && m.contains("X_1"), "{m}");
    // Constant comparison, no output variables, no assert.
    let (_, _, m) = vnn_err(&format!("{HEADER}{BOX}(assert (<= 1 2))"));
    assert!(m.contains("no variables"), "{m}");
    let (_, _, m) = vnn_err("(declare-const X_0 Real)\n(assert (>= X_0 0)) (assert (<= X_0 1))");
    assert!(m.contains("no output"), "{m}");
    let (_, _, m) = vnn_err(HEADER);
    assert!(m.contains("no `assert`"), "{m}");
    // An empty file.
    let (l, c, _) = vnn_err("");
    assert_eq!((l, c), (1, 1));
}

#[test]
fn dnf_blow_up_is_an_error() {
    // 2^14 = 16384 terms > 10,000.
    let mut text = format!("{HEADER}{BOX}");
    for _ in 0..14 {
        text.push_str("(assert (or (<= Y_0 1) (<= Y_1 1)))\n");
    }
    let (l, _, m) = vnn_err(&text);
    assert_eq!(l, 9 + 14, "{m}");
    assert!(m.contains("10000"), "{m}");
    // 2^13 = 8192 terms is fine and stays one property.
    let mut text = format!("{HEADER}{BOX}");
    for _ in 0..13 {
        text.push_str("(assert (or (<= Y_0 1) (<= Y_1 1)))\n");
    }
    assert_eq!(vnn_ok(&text)[0].unsafe_region.disjuncts().len(), 8192);
}

#[test]
fn deep_nesting_is_an_error_not_a_crash() {
    let text = format!("{HEADER}{BOX}(assert {}", "(".repeat(100_000));
    let (_, _, m) = vnn_err(&text);
    assert!(m.contains("nesting"), "{m}");
    let text = format!("{HEADER}{BOX}(assert (<= Y_0 {}1{}))", "(- ".repeat(150), ")".repeat(150));
    assert_eq!(vnn_ok(&text)[0].unsafe_region.disjuncts()[0].rows[0].rhs, 1.0);
}

#[test]
fn random_mutations_never_panic() {
    let mut sources: Vec<String> = (1..=10).map(|k| read(&acas_path(k))).collect();
    sources.extend(nav_files().iter().map(|p| read(p)));
    let alphabet: Vec<char> = "()_ \n;-+.eE0123456789XYé=<>*aor".chars().collect();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(20230529);
    let (mut ok, mut err) = (0, 0);
    for case in 0..4000 {
        let src = &sources[case % sources.len()];
        let mut chars: Vec<char> = src.chars().collect();
        let edits = 1 + rng.next_u64() % 4;
        for _ in 0..edits {
            let len = chars.len().max(1);
            let at = (rng.next_u64() as usize) % len;
            match rng.next_u64() % 5 {
                0 => chars.truncate(at),
                1 if !chars.is_empty() => {
                    chars.remove(at.min(chars.len() - 1));
                }
                2 if !chars.is_empty() => {
                    let c = chars[at.min(chars.len() - 1)];
                    chars.insert(at, c);
                }
                _ => {
                    let c = alphabet[(rng.next_u64() as usize) % alphabet.len()];
                    chars.insert(at.min(chars.len()), c);
                }
            }
        }
        let text: String = chars.into_iter().collect();
        let result = std::panic::catch_unwind(|| vnnlib::parse(&text, Path::new("m.vnnlib")));
        match result {
            Ok(Ok(props)) => {
                ok += 1;
                // Whatever parses must be valid properties that survive a round trip.
                for p in &props {
                    assert_eq!(p.input.dim(), p.input.bounds().hi().len());
                    assert_round_trip(p);
                }
            }
            Ok(Err(SpecError::Parse { line, column, .. })) => {
                err += 1;
                assert!(line >= 1 && column >= 1);
            }
            Ok(Err(_)) => err += 1,
            Err(_) => panic!("parse panicked on case {case}:\n{text}"),
        }
    }
    // Both outcomes occur, so the mutations exercise the parser beyond its first error.
    assert!(ok > 100 && err > 100, "ok {ok}, err {err}");
}

// ------------------------------------------------------------------------------------------
// TOML

fn toml_err(text: &str) -> (usize, usize, String) {
    match toml_format::parse(text, Path::new("t.toml")) {
        Err(SpecError::Parse { line, column, message, .. }) => (line, column, message),
        Err(other) => panic!("expected a parse error, got {other}"),
        Ok(p) => panic!("expected an error, got {p:?}"),
    }
}

fn nav_toml() -> Vec<Property> {
    let path = examples().join("nav.toml");
    toml_format::parse(&read(&path), &path).unwrap_or_else(|e| panic!("{e}"))
}

/// The navigation properties built from NAVIGATION.md's definitions.
fn nav_expected() -> Vec<Property> {
    let build = |name: &str, near: usize, unsafe_set: &[usize]| {
        let mut lo = vec![0.0; 13];
        let mut hi = vec![1.0; 13];
        lo[11] = -1.0;
        lo[12] = -1.0;
        hi[near] = 0.05;
        Property::new(
            name,
            BoxRegion::new(lo, hi).unwrap(),
            OutputRegion::argmax_in(6, unsafe_set).unwrap(),
        )
    };
    vec![build("p_forward", 5, &[4]), build("p_left", 3, &[0, 1]), build("p_right", 7, &[2, 3])]
}

#[test]
fn nav_toml_is_the_papers_properties() {
    assert_eq!(nav_toml(), nav_expected());
    // p_forward agrees with the benchmark's VNN-LIB file (same box, same set of rows).
    let benchmark = &parse_file(&nav_files()[0])[0];
    let ours = &nav_toml()[0];
    assert_eq!(benchmark.input, ours.input);
    assert_eq!(
        row_set(&benchmark.unsafe_region.disjuncts()[0]),
        row_set(&ours.unsafe_region.disjuncts()[0])
    );
}

#[test]
fn example_vnnlib_files_match_the_toml() {
    let bless = std::env::var_os("VIGIL_BLESS").is_some();
    for p in nav_toml() {
        let path = examples().join(format!("{}.vnnlib", p.name));
        let text = vnnlib::write(&p);
        if bless {
            std::fs::write(&path, &text).unwrap();
        }
        assert_eq!(read(&path), text, "{} is stale: rerun with VIGIL_BLESS=1", path.display());
        assert_eq!(parse_file(&path), vec![p]);
    }
}

#[test]
fn toml_round_trip() {
    let mut all: Vec<Property> = (1..=10).flat_map(acas).collect();
    all.extend(nav_toml());
    let input = BoxRegion::new(vec![-1e-300, 0.1 + 0.2], vec![5e-324, 3.0e38]).unwrap();
    all.push(Property::new("near", input.clone(), OutputRegion::near(&[0.1, -0.7], 0.05).unwrap()));
    all.push(Property::new(
        "everything \"quoted\"\\",
        input.clone(),
        OutputRegion::new(
            2,
            vec![
                Conjunction { rows: vec![] },
                Conjunction { rows: vec![row(2, &[(0, 1.0)], 1.0)] },
            ],
        )
        .unwrap(),
    ));
    // A region that looks like argmax_in at first glance but has one row changed.
    let mut changed = OutputRegion::argmax_is(3, 1).unwrap().disjuncts().to_vec();
    changed[0].rows[1].rhs = 0.25;
    let almost = OutputRegion::new(3, changed).unwrap();
    all.push(Property::new("almost", BoxRegion::new(vec![0.0], vec![1.0]).unwrap(), almost));
    let text = toml_format::to_string(&all);
    let back =
        toml_format::parse(&text, Path::new("all.toml")).unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert_eq!(back, all);
    // The arg-max regions use the short forms, the others the general one.
    let nav_text = toml_format::to_string(&nav_toml());
    assert!(nav_text.contains("unsafe.argmax = 4\n"), "{nav_text}");
    assert!(nav_text.contains("unsafe.argmax_in = [0, 1]\n"), "{nav_text}");
    assert!(!nav_text.contains("unsafe.any"));
    assert!(toml_format::to_string(&acas(1)).contains("[[property.unsafe.any]]"));
}

#[test]
fn toml_accepts_integers_lo_hi_and_all_forms() {
    let text = r#"
[[property]]
name = "a"
inputs = 2
outputs = 2
input.lo = [0, -1]
input.hi = [1, 1]
unsafe.near = { point = [0, 0.5], radius = 0.1 }

[[property]]
name = "b"
inputs = 2
outputs = 3
input.bounds = { 0 = [0.0, 1.0], 1 = [2.0, 2.0] }
unsafe.any = [ { rows = [ { coeffs = [1.0, -1.0, 0.0], rhs = 0.0 } ] }, { rows = [] } ]
"#;
    let props = toml_format::parse(text, Path::new("t.toml")).unwrap();
    assert_eq!(props[0].input.bounds().lo(), vec![0.0, -1.0]);
    assert_eq!(props[0].unsafe_region, OutputRegion::near(&[0.0, 0.5], 0.1).unwrap());
    assert_eq!(props[1].input.bounds().hi(), vec![1.0, 2.0]);
    assert_eq!(props[1].unsafe_region.disjuncts().len(), 2);
    assert_eq!(
        props[1].unsafe_region.disjuncts()[0].rows,
        vec![row(3, &[(0, 1.0), (1, -1.0)], 0.0)]
    );
}

const P_LEFT_HEAD: &str = "# comment\n[[property]]\nname = \"p_left\"\ninputs = 13\noutputs = 6\n";

#[test]
fn toml_semantic_errors_name_property_and_field() {
    let cases: &[(&str, &str)] = &[
        (
            "input.default = [0.0, 1.0]\ninput.bounds = { 13 = [0.0, 0.05] }\nunsafe.argmax = 4\n",
            "property `p_left`: input.bounds key 13 is out of range for 13 inputs",
        ),
        (
            "input.default = [0.0, 1.0]\ninput.bounds = { x3 = [0.0, 0.05] }\nunsafe.argmax = 4\n",
            "property `p_left`: input.bounds key `x3` is not an input index",
        ),
        (
            "input.bounds = { 3 = [0.0, 0.05] }\nunsafe.argmax = 4\n",
            "property `p_left`: input 0 has no bounds: list it in input.bounds or give input.default",
        ),
        (
            "input.default = [1.0, 0.0]\nunsafe.argmax = 4\n",
            "property `p_left`: input: input 0 has an empty interval: lower bound 1 > upper bound 0",
        ),
        (
            "input.lo = [0.0]\ninput.hi = [1.0]\nunsafe.argmax = 4\n",
            "property `p_left`: input.lo has 1 values for 13 inputs",
        ),
        (
            "input.default = [0.0, 1.0, 2.0]\nunsafe.argmax = 4\n",
            "property `p_left`: input.default must be [lower, upper], got 3 values",
        ),
        (
            "input.default = [0.0, 1.0]\ninput.bounds = { 4 = [0.5] }\nunsafe.argmax = 4\n",
            "property `p_left`: input.bounds key 4 must be [lower, upper], got 1 values",
        ),
        (
            "input.lo = [0.0]\nunsafe.argmax = 4\n",
            "property `p_left`: input.lo is given without input.hi",
        ),
        (
            "input.lo = [0.0]\ninput.hi = [1.0]\ninput.default = [0.0, 1.0]\nunsafe.argmax = 4\n",
            "property `p_left`: input.lo/input.hi cannot be combined with input.default/input.bounds",
        ),
        (
            "input.default = [0.0, 1.0]\nunsafe.argmax = 4\nunsafe.argmax_in = [0, 1]\n",
            "property `p_left`: unsafe needs exactly one of argmax, argmax_in, near, any (found: argmax, argmax_in)",
        ),
        (
            "input.default = [0.0, 1.0]\nunsafe = {}\n",
            "property `p_left`: unsafe needs exactly one of argmax, argmax_in, near, any (found: none)",
        ),
        (
            "input.default = [0.0, 1.0]\nunsafe.argmax = 6\n",
            "property `p_left`: unsafe.argmax: arg-max index 6 is out of range for 6 outputs",
        ),
        (
            "input.default = [0.0, 1.0]\nunsafe.argmax_in = []\n",
            "property `p_left`: unsafe.argmax_in: arg-max set is empty",
        ),
        (
            "input.default = [0.0, 1.0]\nunsafe.near = { point = [0.0], radius = 0.1 }\n",
            "property `p_left`: unsafe.near.point has 1 values for 6 outputs",
        ),
        (
            "input.default = [0.0, 1.0]\nunsafe.near = { point = [0, 0, 0, 0, 0, 0], radius = -0.1 }\n",
            "property `p_left`: unsafe.near: radius must be a finite non-negative number, got -0.1",
        ),
        (
            "input.default = [0.0, 1.0]\nunsafe.any = []\n",
            "property `p_left`: unsafe.any is empty: give at least one { rows = [...] }",
        ),
        (
            "input.default = [0.0, 1.0]\nunsafe.any = [{ rows = [] }, { rows = [{ coeffs = [1.0], rhs = 0.0 }] }]\n",
            "property `p_left`: unsafe.any[1].rows[0].coeffs has 1 values for 6 outputs",
        ),
        (
            "input.default = [0.0, 1.0]\nunsafe.any = [{ rows = [{ coeffs = [1, 0, 0, 0, 0, 0], rhs = inf }] }]\n",
            "property `p_left`: unsafe.any[0].rows[0] has a non-finite number",
        ),
        (
            "input.default = [0.0, inf]\nunsafe.argmax = 0\n",
            "property `p_left`: input: input 0 has a non-finite bound [0, inf]",
        ),
    ];
    for (body, expected) in cases {
        let (l, c, m) = toml_err(&format!("{P_LEFT_HEAD}{body}"));
        assert_eq!(&m, expected);
        // Reported at the property's `[[property]]` header.
        assert_eq!((l, c), (2, 1), "{m}");
    }
}

#[test]
fn toml_structural_errors_have_positions() {
    // Syntax error: the toml crate's span becomes line and column.
    let (l, c, m) = toml_err("[[property]]\nname = \"a\"\ninputs = [1, 2\n");
    assert_eq!(l, 3, "{m}");
    assert!(c > 1, "{m}");
    // Unknown field.
    let (l, c, m) = toml_err(&format!(
        "{P_LEFT_HEAD}input.default = [0.0, 1.0]\nunsafe.argmax = 4\nweight = 3\n"
    ));
    assert_eq!((l, c), (8, 1), "{m}");
    assert!(m.contains("unknown field `weight`"), "{m}");
    let (l, c, m) = toml_err(&format!("{P_LEFT_HEAD}input.default = [0.0, 1.0]\ninput.hi = [1.0]\ninput.lower = 3\nunsafe.argmax = 4\n"));
    assert_eq!((l, c), (8, 7), "{m}");
    assert!(m.contains("unknown field `lower`"), "{m}");
    // Missing field and wrong type.
    let (l, _, m) =
        toml_err("# c\n[[property]]\nname = \"a\"\ninputs = 2\noutputs = 2\nunsafe.argmax = 0\n");
    assert_eq!(l, 2, "{m}");
    assert!(m.contains("missing field `input`"), "{m}");
    let (l, c, m) = toml_err("[[property]]\nname = \"a\"\ninputs = -2\n");
    assert_eq!((l, c), (3, 10), "{m}");
    // Duplicate names, reported at the second one.
    let one = "[[property]]\nname = \"a\"\ninputs = 1\noutputs = 2\ninput.default = [0, 1]\nunsafe.argmax = 0\n";
    let (l, _, m) = toml_err(&format!("{one}{one}"));
    assert_eq!(l, 7, "{m}");
    assert!(m.contains("`a` is used twice"), "{m}");
    // A file without properties.
    match toml_format::parse("# nothing\n", Path::new("e.toml")) {
        Err(SpecError::File { message, .. }) => assert!(message.contains("no [[property]]")),
        other => panic!("{other:?}"),
    }
}

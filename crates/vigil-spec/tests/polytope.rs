//! Input sets cut by linear constraints: closed-form violations of the sampled estimator, the
//! active-property test, round trips through both formats and located errors.

use std::path::Path;
use vigil_nn::{Activation, Dense, Network};
use vigil_spec::{
    toml_format, vnnlib, BatchEstimator, BoxRegion, Halfspace, InputRegion, OutputRegion, Property,
    SpecError, ViolationEstimator,
};

/// y = x on two inputs.
fn identity() -> Network {
    let layer = Dense::new(2, 2, vec![1.0, 0.0, 0.0, 1.0], vec![0.0, 0.0], Activation::Identity);
    Network::new(vec![layer.unwrap()]).unwrap()
}

fn row(coeffs: &[f64], rhs: f64) -> Halfspace {
    Halfspace { coeffs: coeffs.to_vec(), rhs }
}

/// The triangle x0 + x1 <= s of the unit square (s <= 1), unsafe where y0 = x0 >= s/2:
/// the part of the triangle right of x0 = s/2 has area s²/8 of the triangle's s²/2, so the
/// violation is 1/4 whatever s.
fn triangle(s: f64) -> Property {
    let square = BoxRegion::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap();
    let input = InputRegion::new(square, vec![row(&[1.0, 1.0], s)]).unwrap();
    let unsafe_right = OutputRegion::new(
        2,
        vec![vigil_spec::Conjunction { rows: vec![row(&[-1.0, 0.0], -s / 2.0)] }],
    )
    .unwrap();
    Property::new("triangle", input, unsafe_right)
}

#[test]
fn the_triangle_has_a_quarter_violating_by_rejection_from_the_box_and_from_a_cover() {
    let net = identity();
    // s = 1: half the box (rejection from the box is fine); s = 0.02: 2e-4 of it (the cover).
    for s in [1.0, 0.02] {
        let p = triangle(s);
        let mut est = ViolationEstimator::new(200_000, 11).unwrap();
        let e = est.estimate(&net, None, std::slice::from_ref(&p)).unwrap();
        let (lo, hi) = e.active[0].interval(0.999).unwrap();
        assert!(lo <= 0.25 && 0.25 <= hi, "s = {s}: {} in [{lo}, {hi}]", e.violation);
        // A biased sampler (e.g. uniform over the box's cells, not the polytope) is far off.
        assert!((e.violation - 0.25).abs() < 0.01, "s = {s}: {}", e.violation);
    }
}

#[test]
fn samples_lie_in_the_polytope() {
    // Unsafe outside the triangle (y0 + y1 >= s): no sample may be there.
    let s = 0.3;
    let square = BoxRegion::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap();
    let input = InputRegion::new(square, vec![row(&[1.0, 1.0], s)]).unwrap();
    let outside = OutputRegion::new(
        2,
        vec![vigil_spec::Conjunction { rows: vec![row(&[-1.0, -1.0], -s * 1.000_001)] }],
    )
    .unwrap();
    let p = Property::new("outside", input, outside);
    let mut est = ViolationEstimator::new(50_000, 2).unwrap();
    let e = est.estimate(&identity(), None, &[p]).unwrap();
    assert_eq!(e.violations, 0);
}

#[test]
fn results_depend_on_the_seed_only_not_on_the_threads() {
    let net = identity();
    let props = [triangle(0.05), triangle(1.0)];
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut est = ViolationEstimator::new(40_000, 5).unwrap();
            let a = est.estimate(&net, None, &props).unwrap();
            let b = est.estimate(&net, None, &props).unwrap();
            (a, b)
        })
    };
    let one = run(1);
    assert_eq!(one, run(3));
    assert_ne!(one.0, one.1, "two calls draw different samples");
}

#[test]
fn a_state_is_active_only_inside_the_polytope() {
    let p = triangle(1.0);
    assert!(p.input.contains(&[0.2, 0.7]));
    assert!(!p.input.contains(&[0.6, 0.7]), "in the box, outside the triangle");
    assert!(p.input.contains_f64(&[0.5, 0.5]), "on the constraint's edge");
    assert!(!p.input.contains_f64(&[0.5, 0.5000001]));
    let mut est = BatchEstimator::new(2, 2, 64, 1).unwrap();
    let (mut v, mut active) = ([0.0f32; 2], [0u32; 2]);
    est.penalties(&identity(), &[0.2, 0.7, 0.6, 0.7], &[p], &mut v, &mut active).unwrap();
    assert_eq!(active, [1, 0]);
}

#[test]
fn an_empty_polytope_is_never_active_and_an_error_to_sample_whole() {
    let square = BoxRegion::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap();
    let input = InputRegion::new(square, vec![row(&[1.0, 1.0], -0.5)]).unwrap();
    let p = Property::new("nowhere", input, OutputRegion::argmax_is(2, 0).unwrap());
    let mut est = ViolationEstimator::new(100, 1).unwrap();
    let at = est.estimate(&identity(), Some(&[0.0, 0.0]), std::slice::from_ref(&p)).unwrap();
    assert!(at.active.is_empty());
    let err = est.estimate(&identity(), None, &[p]).unwrap_err().to_string();
    assert!(err.contains("nowhere") && err.contains("empty"), "{err}");
}

#[test]
fn one_input_constraints_fold_into_the_box() {
    let square = BoxRegion::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap();
    let r = InputRegion::new(
        square.clone(),
        vec![row(&[2.0, 0.0], 1.0), row(&[0.0, -1.0], -0.25), row(&[0.0, 0.0], 3.0)],
    )
    .unwrap();
    assert!(r.is_box());
    assert_eq!(
        (r.bounds().lo().to_vec(), r.bounds().hi().to_vec()),
        (vec![0.0, 0.25], vec![0.5, 1.0])
    );
    let e = InputRegion::new(square.clone(), vec![row(&[0.0, 1.0], -1.0)]).unwrap_err();
    assert!(e.to_string().contains("empty interval"), "{e}");
    let e = InputRegion::new(square.clone(), vec![row(&[0.0, 0.0], -1.0)]).unwrap_err();
    assert!(e.to_string().contains("0 <= -1"), "{e}");
    let e = InputRegion::new(square, vec![row(&[1.0], 1.0)]).unwrap_err();
    assert!(e.to_string().contains("1 coefficients for 2 inputs"), "{e}");
}

const ACC: &str = "; adaptive cruise control style pre-condition
(declare-fun X_0 () Real)
(declare-fun X_1 () Real)
(declare-fun X_2 () Real)
(declare-fun Y_0 () Real)
(assert (>= X_0 0.0))
(assert (<= X_0 1.0))
(assert (>= X_1 -10.0))
(assert (<= X_1 10.0))
(assert (>= X_2 -10.0))
(assert (<= X_2 10.0))
(assert (<= (- (* 1.5 X_1) X_2) -5.0))
(assert (<= Y_0 0.0))
";

#[test]
fn declare_fun_and_a_linear_pre_condition_are_read() {
    let props = vnnlib::parse(ACC, Path::new("acc.vnnlib")).unwrap();
    assert_eq!(props.len(), 1);
    let p = &props[0];
    assert_eq!(p.input.bounds().lo(), vec![0.0, -10.0, -10.0]);
    assert_eq!(p.input.constraints(), &[row(&[0.0, 1.5, -1.0], -5.0)]);
    assert!(p.input.contains_f64(&[0.5, 0.0, 5.0]));
    assert!(!p.input.contains_f64(&[0.5, 0.0, 4.0]));
}

#[test]
fn input_constraints_inside_or_give_one_property_per_input_set() {
    let text = "(declare-const X_0 Real)\n(declare-const X_1 Real)\n(declare-const Y_0 Real)\n\
        (assert (and (>= X_0 0) (<= X_0 1) (>= X_1 0) (<= X_1 1)))\n\
        (assert (or (and (<= (+ X_0 X_1) 1) (<= Y_0 0)) (and (<= (+ X_0 X_1) 1) (>= Y_0 2))\n\
                    (and (>= (- X_0 X_1) 0.5) (<= Y_0 0))))\n";
    let props = vnnlib::parse(text, Path::new("or.vnnlib")).unwrap();
    assert_eq!(props.len(), 2, "{props:?}");
    assert_eq!(props[0].input.constraints(), &[row(&[1.0, 1.0], 1.0)]);
    assert_eq!(props[0].unsafe_region.disjuncts().len(), 2);
    assert_eq!(props[1].input.constraints(), &[row(&[-1.0, 1.0], -0.5)]);
}

/// Properties with awkward numbers, several constraints and fixed inputs.
fn samples() -> Vec<Property> {
    let b = BoxRegion::new(vec![-1.5, 0.1, 0.0, 2.0], vec![1.0 / 3.0, 0.7, 1e-7, 2.0]).unwrap();
    let input = InputRegion::new(
        b,
        vec![
            row(&[0.1, -0.2, 0.0, 0.0], 1.0 / 7.0),
            row(&[1e-300, 3.0, -2.5, 0.0], -0.0),
            row(&[-1.0, 0.0, 0.0, 4.0], 1e10),
        ],
    )
    .unwrap();
    let near = OutputRegion::near(&[0.25, -1.0 / 3.0], 0.05).unwrap();
    let arg = OutputRegion::argmax_in(2, &[0, 1]).unwrap();
    vec![Property::new("near", input.clone(), near), Property::new("arg", input, arg)]
}

#[test]
fn the_new_syntax_round_trips_through_both_writers() {
    for p in samples() {
        let text = vnnlib::write(&p);
        let path = Path::new(&format!("{}.vnnlib", p.name)).to_path_buf();
        let back = vnnlib::parse(&text, &path).unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(back, vec![p.clone()], "{text}");
    }
    let text = toml_format::to_string(&samples());
    let back =
        toml_format::parse(&text, Path::new("p.toml")).unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert_eq!(back, samples(), "{text}");
}

const TOML_HEAD: &str = "[[property]]\nname = \"p\"\ninputs = 3\noutputs = 2\n\
    input.default = [0.0, 1.0]\nunsafe.argmax = 0\n";

fn toml_err(extra: &str) -> (usize, usize, String) {
    match toml_format::parse(&format!("{TOML_HEAD}{extra}"), Path::new("t.toml")) {
        Err(SpecError::Parse { line, column, message, .. }) => (line, column, message),
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn toml_constraints_are_read_and_malformed_ones_located() {
    let ok = format!(
        "{TOML_HEAD}input.constraints = [{{ coeffs = {{ 0 = 1.0, 2 = -1 }}, rhs = 0.5 }}]\n"
    );
    let p = toml_format::parse(&ok, Path::new("t.toml")).unwrap();
    assert_eq!(p[0].input.constraints(), &[row(&[1.0, 0.0, -1.0], 0.5)]);
    let cases = [
        (
            "input.constraints = [{ coeffs = { 3 = 1.0, 0 = 1.0 }, rhs = 0.5 }]",
            "key 3 is out of range for 3 inputs",
        ),
        (
            "input.constraints = [{ coeffs = { 1 = 1.0, \"01\" = 1.0 }, rhs = 0.5 }]",
            "lists input 1 twice",
        ),
        ("input.constraints = [{ coeffs = {}, rhs = 0.5 }]", "coeffs is empty"),
        ("input.constraints = [{ coeffs = { 0 = 1.0, 1 = 1.0 } }]", "missing field `rhs`"),
        (
            "input.constraints = [{ coeffs = { 0 = 1.0, 1 = nan }, rhs = 0.5 }]",
            "expected a finite number",
        ),
        ("input.constraints = [{ coeffs = { x = 1.0 }, rhs = 0.5 }]", "`x` is not an input index"),
        (
            "input.constraints = [{ coeffs = { 0 = 1.0 }, rhs = 0.5, lhs = 1 }]",
            "unknown field `lhs`",
        ),
    ];
    for (extra, want) in cases {
        let (l, c, m) = toml_err(&format!("{extra}\n"));
        assert!(m.contains(want), "{extra}: {m}");
        assert!(l >= 1 && c >= 1);
    }
    // Errors of the constraints' semantics point at the property table.
    let (l, c, m) = toml_err("input.constraints = [{ coeffs = { 0 = 1.0 }, rhs = -1.0 }]\n");
    assert_eq!((l, c), (1, 1), "{m}");
    assert!(m.contains("property `p`: input.constraints"), "{m}");
}

fn vnn_err(text: &str) -> (usize, usize, String) {
    match vnnlib::parse(text, Path::new("t.vnnlib")) {
        Err(SpecError::Parse { line, column, message, .. }) => (line, column, message),
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn out_of_scope_vnnlib_is_an_error_at_its_place() {
    let head = "(declare-fun X_0 () Real)\n(declare-const X_1 Real)\n(declare-const Y_0 Real)\n";
    let (l, c, m) = vnn_err("(declare-fun f (Real) Real)\n");
    assert_eq!((l, c), (1, 16), "{m}");
    assert!(m.contains("only constants"), "{m}");
    let (l, c, m) = vnn_err("(declare-fun X_0 () Int)\n");
    assert_eq!((l, c), (1, 21), "{m}");
    assert!(m.contains("sort `Int`"), "{m}");
    let (l, c, m) = vnn_err("(declare-const X_0 Bool)\n");
    assert_eq!((l, c), (1, 20), "{m}");
    assert!(m.contains("sort `Bool`"), "{m}");
    let (l, c, m) = vnn_err("(declare-fun X_0 Real)\n");
    assert_eq!((l, c), (1, 1), "{m}");
    assert!(m.contains("empty argument list"), "{m}");
    let (l, c, m) = vnn_err(&format!("{head}(assert (<= (* X_0 X_1) 1.0))\n"));
    assert_eq!((l, c), (4, 14), "{m}");
    assert!(m.contains("constant factors"), "{m}");
    let (l, c, m) = vnn_err(&format!("{head}(assert (<= (+ X_0 (* 2 X_1 X_0)) 1.0))\n"));
    assert_eq!((l, c), (4, 21), "{m}");
    assert!(m.contains("constant factors"), "{m}");
    let (l, c, m) = vnn_err(&format!("{head}(assert (<= (+ X_0 Y_0) 1.0))\n"));
    assert_eq!((l, c), (4, 9), "{m}");
    assert!(m.contains("mixes inputs"), "{m}");
}

#[test]
fn a_constant_input_comparison_keeps_or_drops_its_term() {
    let head = "(declare-const X_0 Real)\n(declare-const X_1 Real)\n(declare-const Y_0 Real)\n\
        (assert (>= X_0 0)) (assert (<= X_0 1)) (assert (>= X_1 0)) (assert (<= X_1 1))\n";
    let kept = vnnlib::parse(&format!("{head}(assert (<= (- X_0 X_0) 1))"), Path::new("k.vnnlib"));
    assert!(kept.unwrap()[0].input.is_box());
    // A constraint whose coefficients are all zero and that no input satisfies says what it
    // reads, as the TOML reader does — not a box bound on a variable it never mentioned.
    for zero in ["(+ X_0 (- X_0))", "(* 0 X_1)"] {
        let text = format!("{head}(assert (<= {zero} -0.1))");
        let e = vnnlib::parse(&text, Path::new("z.vnnlib")).unwrap_err().to_string();
        assert!(e.contains("reads 0 <= -0.1") && !e.contains("X_0` must lie"), "{e}");
    }
    // A contradictory box prints a zero bound as 0, not -0.
    let (_, _, m) = vnn_err(&format!("{head}(assert (<= X_0 -0.0)) (assert (>= X_0 0.5))"));
    assert!(m.contains("contradictory") && !m.contains("-0"), "{m}");
}

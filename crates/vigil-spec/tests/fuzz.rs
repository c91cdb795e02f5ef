//! Fuzzing the property parsers: thousands of mutated VNN-LIB and TOML files built
//! from valid seeds; no input may panic or take more than `fuzzing::LIMIT` bytes of memory, and
//! whatever parses is a valid property. (Task TOML files are vigil-env's and fuzzed there.)

#[path = "../../vigil-nn/tests/fuzzing/mod.rs"]
mod fuzzing;

use fuzzing::{apply, check_case, config, mutated, Bounded, SERIAL};
use proptest::prelude::*;
use std::path::Path;
use vigil_spec::{toml_format, vnnlib, Property};

#[global_allocator]
static ALLOCATOR: Bounded = Bounded;

const ACAS_PROP_1: &str = "; ACAS Xu property 1
(declare-const X_0 Real)
(declare-const X_1 Real)
(declare-const X_2 Real)
(declare-const X_3 Real)
(declare-const X_4 Real)
(declare-const Y_0 Real)
(declare-const Y_1 Real)
(declare-const Y_2 Real)
(declare-const Y_3 Real)
(declare-const Y_4 Real)
(assert (<= X_0 0.679857769))
(assert (>= X_0 0.6))
(assert (<= X_1 0.5))
(assert (>= X_1 -0.5))
(assert (<= X_2 0.5))
(assert (>= X_2 -0.5))
(assert (<= X_3 0.5))
(assert (>= X_3 0.45))
(assert (<= X_4 -0.45))
(assert (>= X_4 -0.5))
(assert (>= Y_0 3.991125645861615))
";

const DISJUNCTIVE: &str = "(declare-const X_0 Real)
(declare-const X_1 Real)
(declare-const Y_0 Real)
(declare-const Y_1 Real)
(declare-const Y_2 Real)
(assert (or
    (and (>= X_0 -0.129) (<= X_0 0.7) (>= X_1 -0.5) (<= X_1 -0.11))
    (and (>= X_0 -0.129) (<= X_0 0.7) (>= X_1 0.11) (<= X_1 0.5))))
(assert (or
    (and (<= Y_0 Y_1) (<= Y_0 Y_2))
    (and (>= (+ Y_2 (* -2.5 Y_1)) 1e-3) (< Y_1 (- 4)))
    (and)))
";

const NAV_TOML: &str = r#"[[property]]
name = "p_forward"
inputs = 13
outputs = 6
input.default = [0.0, 1.0]
input.bounds = { 5 = [0.0, 0.05], 11 = [-1.0, 1.0], 12 = [-1.0, 1.0] }
unsafe.argmax = 4

[[property]]
name = "p_left"
inputs = 13
outputs = 6
input.lo = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, -1.0]
input.hi = [1.0, 1.0, 1.0, 0.05, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
unsafe.argmax_in = [0, 1]

[[property]]
name = "hold_still"
inputs = 2
outputs = 2
input.default = [-1.0, 1.0]
unsafe.near = { point = [0.0, 0.5], radius = 0.05 }
"#;

const GENERAL_TOML: &str = r#"[[property]]
name = "general"
inputs = 2
outputs = 3
input.lo = [0.0, 0.0]
input.hi = [1.0, 0.5]
[[property.unsafe.any]]
rows = [
    { coeffs = [1.0, -1.0, 0.0], rhs = 0.0 },
    { coeffs = [1.0, 0.0, -1.0], rhs = 0.0 },
]
[[property.unsafe.any]]
rows = [{ coeffs = [0.0, 0.0, -1.0], rhs = -3.5 }]
"#;

/// What every parsed property must be: validated boxes (finite in f32) and regions.
fn valid(props: &[Property]) -> Result<(), TestCaseError> {
    for p in props {
        prop_assert!(!p.input.bounds().lo().is_empty());
        for (l, h) in p.input.bounds().lo().iter().zip(p.input.bounds().hi()) {
            prop_assert!(l <= h && ((*h as f32) - (*l as f32)).is_finite());
        }
        for c in p.unsafe_region.disjuncts() {
            for r in &c.rows {
                prop_assert_eq!(r.coeffs.len(), p.unsafe_region.outputs());
                prop_assert!(r.rhs.is_finite() && r.coeffs.iter().all(|v| v.is_finite()));
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(5000))]

    #[test]
    fn vnnlib_text_never_panics_nor_blows_up((seed, mutations) in mutated(2)) {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let seed = [ACAS_PROP_1, DISJUNCTIVE][seed].as_bytes();
        let text = String::from_utf8_lossy(&apply(seed, &mutations)).into_owned();
        let result = check_case(|| vnnlib::parse(&text, Path::new("fuzz.vnnlib")))?;
        match result {
            Ok(props) => valid(&props)?,
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(!msg.contains('\n'), "{}", msg);
                prop_assert!(msg.chars().count() < 1000, "{}", msg);
            }
        }
    }

    #[test]
    fn property_toml_text_never_panics_nor_blows_up((seed, mutations) in mutated(2)) {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let seed = [NAV_TOML, GENERAL_TOML][seed].as_bytes();
        let text = String::from_utf8_lossy(&apply(seed, &mutations)).into_owned();
        let result = check_case(|| toml_format::parse(&text, Path::new("fuzz.toml")))?;
        match result {
            Ok(props) => valid(&props)?,
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(!msg.contains('\n'), "{}", msg);
                prop_assert!(msg.chars().count() < 1000, "{}", msg);
            }
        }
    }
}

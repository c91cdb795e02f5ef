//! The estimator on real networks: for every ACAS Xu instance of `violation_rates_dev.csv`, our
//! sampled violation's 99.9% interval must overlap the reference one (independent Monte-Carlo
//! estimates by the data's authors). This exercises ONNX import with its input normalisation,
//! VNN-LIB output regions and zero-width inputs (prop_4) together.

use std::path::{Path, PathBuf};
use vigil_spec::ViolationEstimator;

/// The ACAS Xu files of the repository's test data (`data/acasxu`, see `data/README.md`).
fn acas_dir() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/acasxu");
    assert!(p.is_dir(), "test data not found at {}", p.display());
    p
}

#[test]
fn sampled_violations_agree_with_the_reference_rates() {
    let csv = std::fs::read_to_string(acas_dir().join("violation_rates_dev.csv")).unwrap();
    let mut checked = 0;
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (network, property) = (f[0], f[1]);
        let (ref_lo, ref_hi): (f64, f64) = (f[6].parse().unwrap(), f[7].parse().unwrap());
        let net = vigil_nn::load(
            &acas_dir().join(format!("onnx/ACASXU_run2a_{network}_batch_2000.onnx")),
        )
        .unwrap();
        let props =
            vigil_spec::load_properties(&acas_dir().join(format!("vnnlib/{property}.vnnlib")))
                .unwrap();
        let mut est = ViolationEstimator::new(100_000, 17).unwrap();
        let e = est.estimate(&net, None, &props).unwrap();
        let (lo, hi) = e.interval(0.999).unwrap();
        assert!(
            lo <= ref_hi && ref_lo <= hi,
            "{network} {property}: ours {} [{lo:.3e}, {hi:.3e}], reference [{ref_lo:.3e}, {ref_hi:.3e}]",
            e.violation
        );
        if f[2] == "unsat" {
            assert_eq!(e.violations, 0, "{network} {property} is unsat: no sample may violate it");
        }
        checked += 1;
    }
    assert_eq!(checked, 36);
}

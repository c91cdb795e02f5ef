//! The example policy in `examples/` is exactly what its generator makes, in both formats.

#[allow(dead_code)]
#[path = "../examples/nav_policy.rs"]
mod nav_policy;

use std::path::Path;

#[test]
fn shipped_policy_files_match_their_generator() {
    let expected = nav_policy::nav_policy();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples");
    let from_safetensors = vigil_nn::load(&dir.join("nav-policy.safetensors")).unwrap();
    assert_eq!(from_safetensors, expected, "regenerate with: cargo run --release -p vigil-nn --example nav_policy -- examples/nav-policy");
    let from_onnx = vigil_nn::load(&dir.join("nav-policy.onnx")).unwrap();
    assert_eq!(from_onnx.layers(), expected.layers());
}

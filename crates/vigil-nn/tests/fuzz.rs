//! Fuzzing the model parsers: a few thousand mutated ONNX and safetensors files
//! each, built from valid seeds; no input may panic or take more than `fuzzing::LIMIT` bytes
//! of memory. Stable-toolchain stand-in for `cargo fuzz`; runs in CI with the other tests.

mod fuzzing;

use fuzzing::{apply, check_case, config, mutated, Bounded, SERIAL};
use proptest::prelude::*;
use std::path::Path;
use vigil_nn::{onnx, safetensors_io, Activation, Init, Network, Normalization};

#[global_allocator]
static ALLOCATOR: Bounded = Bounded;

fn networks() -> Vec<Network> {
    let mut small =
        Network::random(&[3, 4, 2], Activation::Tanh, Activation::Identity, Init::Xavier, 3);
    small.metadata.input_names = vec!["a".into(), "b".into(), "c".into()];
    small.metadata.description = "seed".into();
    let normed = Network::with_normalization(
        Network::random(&[2, 5, 5, 3], Activation::Relu, Activation::Relu, Init::Xavier, 4)
            .layers()
            .to_vec(),
        Some(Normalization { mean: vec![0.5, -1.0], std: vec![2.0, 0.25] }),
    )
    .unwrap();
    let nav = Network::random(
        &[13, 64, 64, 6],
        Activation::Relu,
        Activation::Identity,
        Init::Orthogonal { gain: 2f32.sqrt() },
        5,
    );
    vec![small, normed, nav]
}

proptest! {
    #![proptest_config(config(10_000))]

    #[test]
    fn onnx_bytes_never_panic_nor_blow_up((seed, mutations) in mutated(3)) {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        thread_local!(static SEEDS: Vec<Vec<u8>> = networks().iter().map(onnx::to_bytes).collect());
        let bytes = SEEDS.with(|s| apply(&s[seed], &mutations));
        let result = check_case(|| onnx::from_bytes(&bytes, Path::new("fuzz.onnx")))?;
        if let Ok(net) = result {
            // Whatever loads is a valid network: finite parameters, consistent shapes.
            prop_assert!(net.layers().iter().all(|l| l.weight.iter().chain(&l.bias).all(|v| v.is_finite())));
            prop_assert!(net.forward(&vec![0.5; net.inputs()]).is_ok());
        }
    }

    #[test]
    fn safetensors_bytes_never_panic_nor_blow_up((seed, mutations) in mutated(3)) {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        thread_local!(static SEEDS: Vec<Vec<u8>> =
            networks().iter().map(safetensors_io::to_bytes).collect());
        let bytes = SEEDS.with(|s| apply(&s[seed], &mutations));
        let result =
            check_case(|| safetensors_io::from_bytes(&bytes, Path::new("fuzz.safetensors")))?;
        if let Ok(net) = result {
            prop_assert!(net.layers().iter().all(|l| l.weight.iter().chain(&l.bias).all(|v| v.is_finite())));
            prop_assert!(net.forward(&vec![0.5; net.inputs()]).is_ok());
        }
    }
}

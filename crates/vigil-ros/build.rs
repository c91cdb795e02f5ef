//! Generates the Rust types of the vendored ROS message definitions (msgs/) into OUT_DIR.

use std::path::PathBuf;

fn main() {
    let dir = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("set by cargo"));
    let msgs = dir.join("msgs");
    let (source, files) =
        roslibrust_codegen::find_and_generate_ros_messages_without_ros_package_path(vec![
            msgs.clone()
        ])
        .expect("the vendored message definitions in msgs/ generate");
    println!("cargo:rerun-if-changed={}", msgs.display());
    for f in files {
        println!("cargo:rerun-if-changed={}", f.display());
    }
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("set by cargo")).join("messages.rs");
    std::fs::write(&out, source.to_string()).expect("OUT_DIR is writable");
}

//! A missing ONNX Runtime library fails with the install command. Its own test binary, so no
//! other test has initialised the runtime in this process.

use std::path::Path;

#[test]
fn a_missing_runtime_library_is_reported_with_the_pip_install_command() {
    let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/tiny_u2net.onnx");
    let err = econ_learned::runtime::load_model(Path::new("/nonexistent/libonnxruntime.so"), Path::new(fixture), "cpu", 1)
        .err()
        .expect("loading from a missing library is an error");
    let message = err.to_string();
    assert!(message.contains("/nonexistent/libonnxruntime.so"), "{message}");
    assert!(message.contains("pip download onnxruntime==1.24.4"), "{message}");
    assert!(message.contains("tools/onnx/install_onnxruntime.sh"), "{message}");
    assert!(!econ_learned::runtime::is_initialised());
}

#[test]
fn a_file_that_is_not_a_runtime_library_is_reported_with_the_install_command() {
    // This very test source is not a shared library: dlopen fails.
    let not_a_library = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/runtime_missing.rs");
    let message = econ_learned::init_onnxruntime(Path::new(not_a_library)).err().expect("not a library").to_string();
    assert!(message.contains("cannot load ONNX Runtime") && message.contains("onnxruntime==1.24.4"), "{message}");
}

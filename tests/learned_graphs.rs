//! The graphs that need learned weights (`econ_if.ron`, `econ_ex_photo.ron`): without the
//! weights, validation fails before any work and names each missing file and how to get it;
//! with files at those paths (the committed tiny test models), the same graphs validate.

use std::path::Path;
use std::process::{Command, Output};

mod common;
use common::Scratch;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// `econ check <graph> [--set …]` run in `dir`, so relative model paths resolve there.
fn check(dir: &Path, graph: &str, sets: &[String]) -> Output {
    check_with_smplx(dir, graph, sets, None)
}

/// `econ check` with `ECON_SMPLX` unset or set to `smplx`.
fn check_with_smplx(dir: &Path, graph: &str, sets: &[String], smplx: Option<&str>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_econ"));
    c.current_dir(dir).arg("check").arg(root().join("graphs").join(graph)).env_remove("ECON_SMPLX");
    if let Some(path) = smplx {
        c.env("ECON_SMPLX", path);
    }
    for s in sets {
        c.args(["--set", s]);
    }
    c.output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn econ_if_without_the_ifnet_weights_fails_validation_naming_the_file_and_the_conversion_command() {
    let dir = Scratch::new("learned-graphs-if");
    let out = check(&dir.0, "econ_if.ron", &[]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains(".econ/models/econ_ifnet.onnx"), "{err}");
    assert!(err.contains("python3 tools/onnx/convert_econ.py ifnet --ckpt"), "{err}");

    let tiny = root().join("nodes/learned/tests/fixtures/ifnet/tiny_ifnet.onnx");
    let out = check(&dir.0, "econ_if.ron", &[format!("ifnet.model={}", tiny.display())]);
    assert!(out.status.success(), "{}", stderr(&out));
}

#[test]
fn econ_ex_photo_without_weights_or_inputs_fails_validation_naming_every_missing_file() {
    let dir = Scratch::new("learned-graphs-photo");
    let out = check(&dir.0, "econ_ex_photo.ron", &[]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    for needle in [
        ".econ/models/econ_normal_front.onnx",
        ".econ/models/econ_normal_back.onnx",
        "python3 tools/onnx/convert_econ.py normal --ckpt",
        ".econ/models/u2net.onnx",
        "SMPL-X",
    ] {
        assert!(err.contains(needle), "`{needle}` missing from:\n{err}");
    }

    let fixtures = root().join("nodes/learned/tests/fixtures");
    let f = |name: &str| fixtures.join(name).display().to_string();
    dir.write("params.json", r#"{"global_orient": [3.14159, 0, 0], "cam": [1.1, 0.0, 0.3]}"#);
    dir.write("SMPLX_NEUTRAL.npz", "stands in for the user's model: validation only checks that it exists");
    let models = [
        format!("segment.model={}", f("tiny_u2net.onnx")),
        format!("normals.model_front={}", f("tiny_normal_front.onnx")),
        format!("normals.model_back={}", f("tiny_normal_back.onnx")),
        format!("normals_estimate.model_front={}", f("tiny_normal_front.onnx")),
        format!("normals_estimate.model_back={}", f("tiny_normal_back.onnx")),
    ];
    // With every model present, the missing inputs are named (the files check runs once the
    // params are valid).
    let out = check_with_smplx(&dir.0, "econ_ex_photo.ron", &models, Some("SMPLX_NEUTRAL.npz"));
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains(".econ/photo/photo.png") && err.contains(".econ/photo/smplx_params.json"), "{err}");

    let mut sets = models.to_vec();
    sets.push(format!("photo={}", f("segment_input.png")));
    sets.push("body_params=params.json".to_string());
    let out = check_with_smplx(&dir.0, "econ_ex_photo.ron", &sets, Some("SMPLX_NEUTRAL.npz"));
    assert!(out.status.success(), "{}", stderr(&out));
    // ECON_SMPLX is what fills the body model file of both SMPL-X nodes.
    let out = check(&dir.0, "econ_ex_photo.ron", &sets);
    assert_eq!(out.status.code(), Some(2), "without ECON_SMPLX: {}", stderr(&out));
}

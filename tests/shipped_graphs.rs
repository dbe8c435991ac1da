//! Every graph shipped in `graphs/` loads and validates against the built-in nodes (files
//! its loaders name included), so an edited node or a renamed port cannot break one silently.

use std::process::Command;

/// Graphs whose learned weights are the user's: they must fail validation without them.
const NEEDS_WEIGHTS: &[&str] = &["econ_if.ron", "econ_ex_photo.ron"];

#[test]
fn every_shipped_graph_validates() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut graphs: Vec<_> = std::fs::read_dir(root.join("graphs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "ron"))
        .collect();
    graphs.sort();
    assert!(graphs.len() >= 10, "{graphs:?}");
    let mut failures = Vec::new();
    for g in &graphs {
        if std::fs::read_to_string(g).unwrap().contains("axes:") {
            continue; // a sweep file, checked by `econ sweep --dry-run` elsewhere
        }
        if NEEDS_WEIGHTS.iter().any(|name| g.ends_with(name)) {
            continue; // validated with and without the weights in tests/learned_graphs.rs
        }
        let out = Command::new(env!("CARGO_BIN_EXE_econ")).current_dir(root).arg("check").arg(g).env_remove("ECON_SMPLX").output().unwrap();
        if !out.status.success() {
            failures.push(format!("{}:\n{}", g.display(), String::from_utf8_lossy(&out.stderr)));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Regression: a bare word in `--set` is a string, whether it sets a var or a node param
/// (RON reads `outfits` as an identifier; the README's `--set family=outfits` relied on it).
#[test]
fn a_bare_word_in_set_is_a_string_for_vars_and_params() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let check = |set: &str| {
        Command::new(env!("CARGO_BIN_EXE_econ")).current_dir(root).args(["check", "graphs/econ_ex.ron", "--set", set]).output().unwrap()
    };
    for set in ["family=outfits", "subject.family=outfits", "family=\"outfits\""] {
        let out = check(set);
        assert!(out.status.success(), "{set}: {}", String::from_utf8_lossy(&out.stderr));
    }
    let wrong = check("family=gowns");
    assert_eq!(wrong.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&wrong.stderr).contains("gowns"), "{}", String::from_utf8_lossy(&wrong.stderr));
}

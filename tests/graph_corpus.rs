//! The malformed-graph corpus: every file in tests/data/graphs/err is rejected before any
//! work with exit code 2 and exactly the diagnostics in its `.stderr` golden; every file in
//! tests/data/graphs/ok validates and prints the DOT in its `.dot` golden.
//! Regenerate goldens with `UPDATE_GOLDEN=1 cargo test --test graph_corpus`.

use std::path::{Path, PathBuf};
use std::process::Command;

fn econ() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_econ"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn corpus(dir: &str) -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files: Vec<PathBuf> = std::fs::read_dir(root.join(dir))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "ron"))
        .map(|p| p.strip_prefix(root).unwrap().to_path_buf())
        .collect();
    files.sort();
    files
}

fn check_golden(golden: &Path, actual: &str, failures: &mut Vec<String>) {
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join(golden);
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::write(&golden, actual).unwrap();
        return;
    }
    match std::fs::read_to_string(&golden) {
        Ok(expected) if expected == actual => {}
        Ok(expected) => failures.push(format!("{}:\n--- expected\n{expected}\n--- actual\n{actual}", golden.display())),
        Err(_) => failures.push(format!("{} is missing; run with UPDATE_GOLDEN=1\n--- actual\n{actual}", golden.display())),
    }
}

#[test]
fn every_malformed_graph_is_rejected_with_its_golden_diagnostics() {
    let files = corpus("tests/data/graphs/err");
    assert!(files.len() >= 30, "the corpus has only {} files", files.len());
    let mut failures = Vec::new();
    for f in &files {
        let out = econ().args(["--toy-nodes", "check"]).arg(f).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{} should fail validation with exit code 2", f.display());
        let stderr = String::from_utf8(out.stderr).unwrap();
        assert!(stderr.contains("error: "), "{}: {stderr}", f.display());
        check_golden(&f.with_extension("stderr"), &stderr, &mut failures);
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

#[test]
fn every_valid_graph_checks_and_prints_its_golden_dot() {
    let mut failures = Vec::new();
    for f in corpus("tests/data/graphs/ok") {
        let out = econ().args(["--toy-nodes", "graph", "dot"]).arg(&f).output().unwrap();
        assert!(out.status.success(), "{}: {}", f.display(), String::from_utf8_lossy(&out.stderr));
        check_golden(&f.with_extension("dot"), &String::from_utf8(out.stdout).unwrap(), &mut failures);
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

#[test]
fn an_invalid_graph_writes_nothing() {
    let dir = std::env::temp_dir().join(format!("econ-invalid-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = econ()
        .args(["--toy-nodes", "run", "tests/data/graphs/err/multiple_errors.ron", "--cache"])
        .arg(dir.join("cache"))
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(!dir.exists(), "validation failure must create neither cache nor output");
}

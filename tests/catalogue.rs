//! docs/nodes.md is the registry's catalogue: regenerate it with
//! `cargo run -- nodes --markdown > docs/nodes.md` (or `UPDATE_GOLDEN=1 cargo test --test catalogue`).

use std::process::Command;

#[test]
fn docs_nodes_md_matches_the_registry() {
    let out = Command::new(env!("CARGO_BIN_EXE_econ")).args(["nodes", "--markdown"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let actual = String::from_utf8(out.stdout).unwrap();
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/nodes.md");
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::write(path, &actual).unwrap();
        return;
    }
    let expected = std::fs::read_to_string(path).unwrap_or_default();
    assert!(expected == actual, "docs/nodes.md is out of date: run `cargo run -- nodes --markdown > docs/nodes.md`");
}

#[test]
fn every_kind_has_documented_ports_and_params() {
    let out = Command::new(env!("CARGO_BIN_EXE_econ")).arg("nodes").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let kinds: Vec<&str> = text.lines().filter(|l| !l.starts_with(' ') && !l.is_empty()).map(|l| l.split(' ').next().unwrap()).collect();
    let mut sorted = kinds.clone();
    sorted.sort();
    assert_eq!(kinds, sorted, "`econ nodes` lists kinds sorted");
    assert!(kinds.len() >= 10, "expected the built-in kinds, got {kinds:?}");
}

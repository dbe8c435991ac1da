//! `ECON_SMPLX` fills `body.smplx`'s `model_file` where a graph leaves it out (SMPL-X is
//! licensed: its path belongs to the machine, not to graph files), and a graph's own value wins.

use std::process::{Command, Output};

mod common;
use common::Scratch;

const GRAPH: &str = r#"(
    nodes: {
        "body": (kind: "body.smplx", params: (frame: "world")),
    },
    outputs: { "mesh": "body.mesh" },
)"#;

fn check(dir: &Scratch, graph: &str, smplx: Option<&std::path::Path>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_econ"));
    c.current_dir(&dir.0).args(["check", graph]).env_remove("ECON_SMPLX");
    if let Some(p) = smplx {
        c.env("ECON_SMPLX", p);
    }
    c.output().unwrap()
}

#[test]
fn econ_smplx_fills_a_missing_model_file_and_a_written_one_wins() {
    let dir = Scratch::new("smplx-env");
    dir.write("g.ron", GRAPH);
    let stderr = |o: &Output| String::from_utf8_lossy(&o.stderr).into_owned();

    let without = check(&dir, "g.ron", None);
    assert_eq!(without.status.code(), Some(2), "{}", stderr(&without));
    assert!(stderr(&without).contains("no SMPL-X file"), "{}", stderr(&without));

    // Validation only needs the file to exist; its content is read when the node runs.
    let model = dir.write("SMPLX_NEUTRAL.npz", "not read by check");
    let with = check(&dir, "g.ron", Some(&model));
    assert!(with.status.success(), "{}", stderr(&with));

    let missing = check(&dir, "g.ron", Some(&dir.path("nowhere/SMPLX_NEUTRAL.npz")));
    assert_eq!(missing.status.code(), Some(2));
    assert!(stderr(&missing).contains("nowhere/SMPLX_NEUTRAL.npz") && stderr(&missing).contains("model_file"), "{}", stderr(&missing));

    // A path written in the graph is kept even when the variable is set.
    dir.write("own.ron", &GRAPH.replace(r#"frame: "world""#, r#"frame: "world", model_file: "mine.npz""#));
    let own = check(&dir, "own.ron", Some(&model));
    assert_eq!(own.status.code(), Some(2));
    assert!(stderr(&own).contains("mine.npz"), "{}", stderr(&own));
}

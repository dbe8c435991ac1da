//! The `econ` binary end to end on toy graphs: outputs and run.json, explain, nodes, dot,
//! cache stats/gc/clear, four processes sharing one cache, and a kill in the middle of a run.

use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::Duration;

mod common;
use common::{econ_toy as econ, Scratch};

fn ok(out: Output) -> String {
    assert!(out.status.success(), "exit {:?}\nstdout:\n{}\nstderr:\n{}", out.status, String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

fn statuses(run_json: &Path) -> Vec<(String, String)> {
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run_json).unwrap()).unwrap();
    v["nodes"].as_array().unwrap().iter().map(|n| (n["id"].as_str().unwrap().to_string(), n["status"].as_str().unwrap().to_string())).collect()
}

const CHAIN: &str = r#"(
    vars: { "a": 1.0 },
    nodes: {
        "a": (kind: "toy.const", params: (value: "$a")),
        "b": (kind: "toy.const", params: (value: 10.0)),
        "sum": (kind: "toy.add", inputs: { a: "a.value", b: "b.value" }),
        "round": (kind: "toy.round", params: (step: 100.0), inputs: { x: "sum.sum" }),
        "scaled": (kind: "toy.scale", params: (factor: 2.0), inputs: { x: "round.y" }),
    },
    outputs: { result: "scaled.y", total: (from: "sum.sum", format: "json") },
)"#;

#[test]
fn run_writes_outputs_and_run_json_then_hits_the_cache() {
    let s = Scratch::new("cli-run");
    s.write("g.ron", CHAIN);
    let stdout = ok(econ(&s.0).args(["run", "g.ron", "-q", "--jobs", "2"]).output().unwrap());
    assert!(stdout.contains("out/g/result.txt"), "{stdout}");
    assert_eq!(std::fs::read_to_string(s.path("out/g/result.txt")).unwrap(), "0\n");
    assert_eq!(std::fs::read_to_string(s.path("out/g/total.json")).unwrap(), "{\"value\": 11}\n");
    let run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(s.path("out/g/run.json")).unwrap()).unwrap();
    assert_eq!(run["graph"], "g");
    let sum = run["nodes"].as_array().unwrap().iter().find(|n| n["id"] == "sum").unwrap();
    assert_eq!(sum["kind"], "toy.add");
    assert_eq!(sum["version"], 1);
    assert_eq!(sum["status"], "ran");
    assert_eq!(sum["key"].as_str().unwrap().len(), 64);
    assert_eq!(sum["outputs"]["sum"].as_str().unwrap().len(), 64);
    ok(econ(&s.0).args(["run", "g.ron", "-q"]).output().unwrap());
    assert!(statuses(&s.path("out/g/run.json")).iter().all(|(_, st)| st == "hit"));
}

#[test]
fn explain_says_which_nodes_rerun_and_why() {
    let s = Scratch::new("cli-explain");
    s.write("g.ron", CHAIN);
    ok(econ(&s.0).args(["run", "g.ron", "-q"]).output().unwrap());
    let text = ok(econ(&s.0).args(["explain", "g.ron", "--set", "round.step=1.0"]).output().unwrap());
    assert_eq!(
        text,
        "hit  a (toy.const)\n\
         hit  b (toy.const)\n\
         hit  sum (toy.add)\n\
         run  round (toy.round)\n\
        \x20      - param `step` changed: 100.0 → 1.0\n\
         run  scaled (toy.scale)\n\
        \x20      - input `x` comes from `round`, which reruns (this node stays cached if that output is byte-identical)\n"
    );
}

#[test]
fn nodes_lists_every_kind_sorted_and_shows_one() {
    let s = Scratch::new("cli-nodes");
    let all = ok(econ(&s.0).arg("nodes").output().unwrap());
    let kinds: Vec<&str> = all.lines().filter(|l| !l.starts_with(' ') && !l.is_empty()).map(|l| l.split(' ').next().unwrap()).collect();
    assert_eq!(kinds, ["toy.add", "toy.const", "toy.fail", "toy.file", "toy.round", "toy.scale"]);
    let one = ok(econ(&s.0).args(["nodes", "toy.add"]).output().unwrap());
    assert!(one.contains("c                number           (optional) optional third term"), "{one}");
    assert!(one.contains("offset           f64          = 0.0"), "{one}");
    let bad = econ(&s.0).args(["nodes", "toy.ad"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("did you mean `toy.add`?"));
}

#[test]
fn cache_stats_gc_and_clear_report_and_remove_entries() {
    let s = Scratch::new("cli-cache");
    s.write("g.ron", CHAIN);
    ok(econ(&s.0).args(["run", "g.ron", "-q"]).output().unwrap());
    let stats = ok(econ(&s.0).args(["cache", "stats"]).output().unwrap());
    assert!(stats.contains("keys: 5\n"), "{stats}");
    assert!(stats.contains("blobs: 4 "), "{stats}"); // sum and round both hold 0? no: 1, 10, 11, 0 → 4 distinct
    let gc = ok(econ(&s.0).args(["cache", "gc", "--max-age-days", "1"]).output().unwrap());
    assert_eq!(gc, "removed 0 keys and 0 blobs (0.0 MB)\n");
    let gc = ok(econ(&s.0).args(["cache", "gc", "--max-size-mb", "0"]).output().unwrap());
    assert!(gc.starts_with("removed 5 keys and 4 blobs"), "{gc}");
    ok(econ(&s.0).args(["cache", "clear"]).output().unwrap());
    let stats = ok(econ(&s.0).args(["cache", "stats"]).output().unwrap());
    assert!(stats.contains("keys: 0\n"), "{stats}");
}

#[test]
fn graph_dot_prints_nodes_and_edges() {
    let s = Scratch::new("cli-dot");
    s.write("g.ron", CHAIN);
    let dot = ok(econ(&s.0).args(["graph", "dot", "g.ron"]).output().unwrap());
    assert!(dot.starts_with("digraph \"g\" {"));
    assert!(dot.contains("\"sum\" -> \"round\" [label=\"sum→x\"];"), "{dot}");
}

const SLOW: &str = r#"(
    nodes: {
        "fast": (kind: "toy.const", params: (value: 3.0)),
        "slow": (kind: "toy.add", params: (delay_ms: DELAY), inputs: { a: "fast.value", b: "fast.value" }),
        "after": (kind: "toy.scale", params: (factor: 2.0), inputs: { x: "slow.sum" }),
    },
    outputs: { result: "after.y" },
)"#;

#[test]
fn four_processes_sharing_a_cache_compute_each_key_once() {
    let s = Scratch::new("cli-concurrent");
    s.write("g.ron", &SLOW.replace("DELAY", "1500"));
    let children: Vec<_> = (0..4)
        .map(|i| econ(&s.0).args(["run", "g.ron", "-q", "--cache", "shared", "--out"]).arg(format!("out{i}")).spawn().unwrap())
        .collect();
    for mut c in children {
        assert!(c.wait().unwrap().success());
    }
    let mut ran = Vec::new();
    for i in 0..4 {
        for (id, status) in statuses(&s.path(&format!("out{i}/run.json"))) {
            if status == "ran" {
                ran.push(id);
            }
        }
        assert_eq!(std::fs::read_to_string(s.path(&format!("out{i}/result.txt"))).unwrap(), "12\n");
    }
    ran.sort();
    assert_eq!(ran, ["after", "fast", "slow"], "each node ran in exactly one process");
}

#[test]
fn a_run_killed_midway_leaves_no_partial_artifacts_and_resumes() {
    let s = Scratch::new("cli-kill");
    s.write("g.ron", &SLOW.replace("DELAY", "20000"));
    let mut child = econ(&s.0).args(["run", "g.ron", "-q", "--cache", "c", "--out", "o"]).spawn().unwrap();
    // Wait until `fast` is recorded, then kill during `slow`.
    let keys = s.path("c/keys");
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while walk(&keys).is_empty() {
        assert!(std::time::Instant::now() < deadline, "the first node never finished");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(200));
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(walk(&keys).len(), 1, "only the finished node is recorded");
    assert!(!s.path("o/result.txt").exists() && !s.path("o/run.json").exists(), "no output was written");
    for blob in walk(&s.path("c/blobs")) {
        let bytes = std::fs::read(&blob).unwrap();
        let name = blob.file_name().unwrap().to_string_lossy().into_owned();
        assert_eq!(blake3::hash(&bytes).to_hex().as_str(), name, "every blob is complete");
    }
    // Resume: the finished node is a hit, the rest runs.
    s.write("g.ron", &SLOW.replace("DELAY", "20000").replace("delay_ms: 20000", "delay_ms: 0"));
    ok(econ(&s.0).args(["run", "g.ron", "-q", "--cache", "c", "--out", "o"]).output().unwrap());
    let st = statuses(&s.path("o/run.json"));
    assert_eq!(st, [("fast".into(), "hit".into()), ("slow".into(), "ran".into()), ("after".into(), "ran".into())]);
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else { continue };
        for e in entries.flatten() {
            if e.path().is_dir() {
                stack.push(e.path());
            } else {
                out.push(e.path());
            }
        }
    }
    out
}

#[test]
fn a_failing_node_makes_the_run_exit_1_with_its_error() {
    let s = Scratch::new("cli-fail");
    s.write("g.ron", r#"(nodes: { "a": (kind: "toy.const"), "bad": (kind: "toy.fail", params: (message: "no luck"), inputs: { x: "a.value" }) })"#);
    let out = econ(&s.0).args(["run", "g.ron", "-q"]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("error: node `bad` (toy.fail v1) failed: invalid input: no luck"));
}

#[test]
fn a_sweep_writes_a_results_table_with_a_row_per_variant() {
    let s = Scratch::new("cli-sweep");
    s.write("g.ron", CHAIN);
    s.write("s.ron", r#"(graph: "g.ron", axes: [(name: "a", param: "a.value", values: [1.0, 250.0]), (name: "mode", values: [(label: "ok"), (label: "broken", set: ["round.step=-1.0"])])], collect: ["result"])"#);
    let out = econ(&s.0).args(["sweep", "s.ron", "-q", "--out", "res"]).output().unwrap();
    assert_eq!(out.status.code(), Some(1), "one variant is invalid");
    let csv = std::fs::read_to_string(s.path("res/results.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().map(|l| l.split(',').collect()).collect();
    assert_eq!(rows[0], ["variant", "a", "mode", "status", "secs", "nodes_ran", "result.value"]);
    assert_eq!(rows.len(), 5);
    assert_eq!((rows[1][3], rows[1][6]), ("ok", "0.000000"));
    assert_eq!((rows[2][2], rows[2][3]), ("broken", "invalid"));
    assert_eq!((rows[3][3], rows[3][6]), ("ok", "600.000000")); // 250 + 10 → 300 → × 2
    assert!(std::fs::read_to_string(s.path("res/results.md")).unwrap().contains("## Failures"));
}

/// `econ nodes | head -1` used to panic in `println!` ("failed printing to stdout: Broken
/// pipe") with a backtrace; a closed pipe now ends the listing quietly.
#[cfg(unix)]
#[test]
fn a_closed_stdout_pipe_ends_the_listing_without_a_panic() {
    use std::process::Stdio;
    let s = Scratch::new("cli-pipe");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_econ"))
        .current_dir(&s.0)
        .args(["nodes"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Close the pipe's read end before the child (still starting up) prints anything.
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.is_empty(), "status {:?}, stderr:\n{stderr}", out.status);
}

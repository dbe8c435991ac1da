//! The Slurm executor of `econ sweep` end to end on a real (one-node) Slurm cluster: started
//! by `tools/slurm/start_test_cluster.sh`, which this test does not run itself. Without
//! `sbatch` it fails, unless ECON_SKIP_SLURM=1 opts out explicitly.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Output};

mod common;
use common::{econ_toy as econ, Scratch};

fn show(out: &Output) -> String {
    format!("exit {:?}\nstdout:\n{}\nstderr:\n{}", out.status, String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr))
}

/// `Some(reason)` when no Slurm cluster answers here.
fn slurm_missing() -> Option<String> {
    match Command::new("sbatch").arg("--version").output() {
        Err(_) => return Some("`sbatch` is not installed".into()),
        Ok(o) if !o.status.success() => return Some("`sbatch --version` fails".into()),
        Ok(_) => {}
    }
    match Command::new("sinfo").args(["-h", "-o", "%t"]).output() {
        Ok(o) if o.status.success() && !o.stdout.is_empty() => None,
        Ok(o) => Some(format!("`sinfo` reaches no controller: {}", String::from_utf8_lossy(&o.stderr).trim())),
        Err(e) => Some(format!("`sinfo` cannot run: {e}")),
    }
}

/// The CSV as rows of cells, without the `secs` column (and without `nodes_ran` when asked).
fn table(path: &Path, drop_nodes_ran: bool) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let rows: Vec<Vec<String>> = text.lines().map(|l| l.split(',').map(str::to_string).collect()).collect();
    let drop: Vec<usize> = rows[0].iter().enumerate().filter(|(_, h)| *h == "secs" || (drop_nodes_ran && *h == "nodes_ran")).map(|(i, _)| i).collect();
    rows.into_iter().map(|r| r.into_iter().enumerate().filter(|(i, _)| !drop.contains(i)).map(|(_, c)| c).collect()).collect()
}

/// node id → how many of the given variants' run.json say it "ran".
fn ran_counts(out_dir: &Path, variants: &[usize]) -> BTreeMap<String, usize> {
    let mut counts = BTreeMap::new();
    for v in variants {
        let path = out_dir.join(format!("variants/{v}/run.json"));
        let run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap();
        for n in run["nodes"].as_array().unwrap() {
            if n["status"] == "ran" {
                *counts.entry(n["id"].as_str().unwrap().to_string()).or_default() += 1;
            }
        }
    }
    counts
}

/// `base` is shared by all 6 variants and slow enough (300 ms) that concurrent tasks meet on
/// its lock; `sum` is shared by the 3 variants of each `x`; the `broken` value swaps `scaled`
/// for `toy.fail`, so 2 variants fail at run time.
const GRAPH: &str = r#"(
    vars: { "x": 1.0 },
    nodes: {
        "base": (kind: "toy.const", params: (value: 10.0, delay_ms: 300)),
        "x": (kind: "toy.const", params: (value: "$x")),
        "sum": (kind: "toy.add", inputs: { a: "base.value", b: "x.value" }),
        "scaled": (kind: "toy.scale", inputs: { x: "sum.sum" }),
    },
    outputs: { result: "scaled.y" },
)"#;
const SWEEP: &str = r#"(
    graph: "g.ron",
    axes: [
        (name: "x", param: "x.value", values: [1.0, 2.0]),
        (name: "scale", values: [
            (label: "double", set: ["scaled.factor=2.0"]),
            (label: "broken", kinds: { "scaled": "toy.fail" }),
            (label: "triple", set: ["scaled.factor=3.0"]),
        ]),
    ],
    collect: ["result"],
)"#;

#[test]
fn a_slurm_sweep_matches_the_local_one_computes_shared_prefixes_once_and_reports_failures() {
    if let Some(reason) = slurm_missing() {
        if std::env::var("ECON_SKIP_SLURM").as_deref() == Ok("1") {
            eprintln!("skipping the Slurm executor test (ECON_SKIP_SLURM=1): {reason}");
            return;
        }
        panic!("{reason}: start the test cluster with `tools/slurm/start_test_cluster.sh` (as root), or set ECON_SKIP_SLURM=1 to skip this test explicitly");
    }
    let s = Scratch::new("slurm-sweep");
    s.write("g.ron", GRAPH);
    s.write("s.ron", SWEEP);

    // The reference: the local executor.
    let local = econ(&s.0).args(["sweep", "s.ron", "-q", "--out", "local", "--cache", "cache-local"]).output().unwrap();
    assert_eq!(local.status.code(), Some(1), "two variants fail: {}", show(&local));
    let local_table = table(&s.path("local/results.csv"), false);
    assert_eq!(local_table.len(), 7);
    let statuses: Vec<&str> = local_table[1..].iter().map(|r| r[3].as_str()).collect();
    assert_eq!(statuses, ["ok", "failed", "ok", "ok", "failed", "ok"]);

    // --dry-run prints both scripts and submits nothing.
    let dry = econ(&s.0).args(["sweep", "s.ron", "--executor", "slurm", "--dry-run", "--out", "dry", "--cache", "cache-dry", "--partition", "debug"]).output().unwrap();
    let dry_text = String::from_utf8_lossy(&dry.stdout);
    assert!(dry.status.success(), "{}", show(&dry));
    assert!(dry_text.contains("#SBATCH --array=0-5\n") && dry_text.contains("--dependency=afterany:") && dry_text.contains("sweep-collect"), "{dry_text}");
    assert!(dry_text.contains("#SBATCH --partition=debug\n"), "{dry_text}");
    assert!(!s.path("dry").exists(), "a dry run writes nothing");

    // One task at a time: the same order as the local executor, so every column but the
    // seconds must agree, `nodes_ran` included.
    let slurm = econ(&s.0)
        .args(["sweep", "s.ron", "-q", "--executor", "slurm", "--wait", "--array-limit", "1", "--out", "slurm", "--cache", "cache-slurm"])
        .output()
        .unwrap();
    assert_eq!(slurm.status.code(), Some(1), "two variants fail: {}", show(&slurm));
    assert_eq!(table(&s.path("slurm/results.csv"), false), local_table);
    let counts = ran_counts(&s.path("slurm"), &[0, 1, 2, 3, 4, 5]);
    assert_eq!(counts["base"], 1, "the prefix shared by all variants ran once: {counts:?}");
    assert_eq!(counts["sum"], 2, "`sum` ran once per value of x: {counts:?}");
    let md = std::fs::read_to_string(s.path("slurm/results.md")).unwrap();
    assert!(md.contains("## Failures") && md.contains("variant 1:") && md.contains("variant 4:"), "{md}");

    // --status: 4 done, 2 failed.
    let status = econ(&s.0).args(["sweep", "s.ron", "--status", "slurm"]).output().unwrap();
    let status_text = String::from_utf8_lossy(&status.stdout);
    assert!(status_text.contains("4 done") && status_text.contains("2 failed"), "{}", show(&status));

    // --resume after two rows went missing, on a fresh cache, tasks running concurrently:
    // only those two are resubmitted, and they meet on `base`'s lock and compute it once.
    for v in [0, 3] {
        std::fs::remove_dir_all(s.path(&format!("slurm/variants/{v}"))).unwrap();
    }
    let resume = econ(&s.0).args(["sweep", "s.ron", "-q", "--resume", "slurm", "--wait", "--cache", "cache-resume"]).output().unwrap();
    assert_eq!(resume.status.code(), Some(1), "the two failed rows stay failed: {}", show(&resume));
    let log: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(s.path("slurm/slurm/submissions.json")).unwrap()).unwrap();
    assert_eq!(log["submissions"][1]["tasks"], serde_json::json!([[0], [3]]));
    assert_eq!(ran_counts(&s.path("slurm"), &[0, 3])["base"], 1, "concurrent tasks computed the shared prefix once");
    // Which of the two computed `base` depends on timing, so `nodes_ran` is left out here.
    assert_eq!(table(&s.path("slurm/results.csv"), true), table(&s.path("local/results.csv"), true));
}

//! The default job (graphs/demo_body.ron) end to end at a small size: body → renders →
//! d-BiNI → Poisson → metrics, then a Poisson-depth change that reruns only the nodes from
//! `poisson` on.

use std::path::Path;
use std::process::Command;

/// Runs `econ run GRAPH -q` with `sets` on the cache and output folder under `dir`; returns
/// the ids of the nodes that ran (in run.json order) and the exported metrics.
fn run_graph(dir: &Path, graph: &str, sets: &[String]) -> (Vec<String>, serde_json::Value) {
    let mut command = Command::new(env!("CARGO_BIN_EXE_econ"));
    command.current_dir(env!("CARGO_MANIFEST_DIR")).args(["run", graph, "-q"]);
    for set in sets {
        command.arg("--set").arg(set);
    }
    let out = command.arg("--cache").arg(dir.join("cache")).arg("--out").arg(dir.join("out")).output().unwrap();
    assert!(out.status.success(), "{graph}: {}", String::from_utf8_lossy(&out.stderr));
    let read = |name: &str| -> serde_json::Value { serde_json::from_str(&std::fs::read_to_string(dir.join("out").join(name)).unwrap()).unwrap() };
    let run = read("run.json");
    let ran = run["nodes"].as_array().unwrap().iter().filter(|n| n["status"] == "ran").map(|n| n["id"].as_str().unwrap().to_string()).collect();
    (ran, read("metrics.json"))
}

#[test]
fn the_default_graph_reconstructs_the_body_and_reruns_only_downstream_of_a_changed_param() {
    let dir = std::env::temp_dir().join(format!("econ-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let run = |depth: u32| {
        let sets = ["resolution=256".to_string(), "decimate.target_faces=8000".to_string(), format!("depth={depth}")];
        let (mut ran, metrics) = run_graph(&dir, "graphs/demo_body.ron", &sets);
        ran.sort();
        (ran, metrics["chamfer_cm"].as_f64().unwrap())
    };
    let (ran, chamfer_cm) = run(7);
    assert_eq!(ran.len(), 11, "cold run: every node runs ({ran:?})");
    // At 256² and depth 7 the fused surface stays within a centimetre of the body on average
    // (measured 0.14 cm at 512² / depth 9).
    assert!(chamfer_cm < 1.0, "chamfer {chamfer_cm} cm");
    let (ran, _) = run(6);
    assert_eq!(ran, ["clean", "decimate", "metrics", "poisson", "strip"]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The README's main job (graphs/econ_ex.ron) end to end at 256², then its no-swap variant
/// on the same cache: everything upstream of the swap (subject, body, fit, renders, d-BiNI) is
/// reused, the swap and what depends on it reruns; then the no-fit variant, which reuses the
/// subject, the estimate and the normals and is worse without the fit.
#[test]
fn econ_ex_runs_at_a_small_size_and_its_noswap_variant_reuses_the_shared_prefix() {
    let dir = std::env::temp_dir().join(format!("econ-ex-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let sets: Vec<String> = [
        "resolution=256",
        "depth=7",
        "points.n_samples=60000",
        "decimate.target_faces=8000",
        "metrics.n_samples=20000",
        "metrics.normal_resolution_px=128",
    ]
    .map(String::from)
    .to_vec();
    let run = |graph: &str| run_graph(&dir, graph, &sets);
    let (ran, metrics) = run("graphs/econ_ex.ron");
    assert_eq!(ran.len(), 20, "cold run: every node runs ({ran:?})");
    for out in ["mesh.obj", "normals.png", "normals_gt.png", "rgb.png"] {
        assert!(dir.join("out").join(out).is_file(), "{out}");
    }
    // Seed 0 at 512² / depth 9 measures 1.24 cm (1.99 cm without fitting); a broken stage (no
    // prior, no completion, a flipped back side) costs several centimetres.
    let chamfer_cm = metrics["chamfer_cm"].as_f64().unwrap();
    println!("econ_ex at 256², depth 7: chamfer {chamfer_cm:.3} cm");
    assert!(chamfer_cm < 2.5, "chamfer {chamfer_cm} cm (1.42 measured)");
    assert!(metrics["normal_l2"].as_f64().unwrap() < 0.3, "{metrics}");
    let (ran, _) = run("graphs/econ_ex_noswap.ron");
    assert_eq!(
        ran,
        ["swap", "completion", "uncovered", "fuse", "points", "poisson", "clean", "decimate", "metrics", "strip"],
        "the swap's params changed: it and its dependents rerun, the shared prefix is cached"
    );
    let (ran, nofit_metrics) = run("graphs/econ_ex_nofit.ron");
    for cached in ["subject", "estimate", "oracle", "strip_gt"] {
        assert!(!ran.iter().any(|r| r == cached), "{cached} is shared with econ_ex and must be reused ({ran:?})");
    }
    assert!(ran.iter().any(|r| r == "dbini"), "the prior changed: d-BiNI reruns ({ran:?})");
    let nofit_chamfer_cm = nofit_metrics["chamfer_cm"].as_f64().unwrap();
    println!("econ_ex_nofit at 256², depth 7: chamfer {nofit_chamfer_cm:.3} cm");
    assert!(chamfer_cm < nofit_chamfer_cm, "fitting must help on seed 0: {chamfer_cm} vs {nofit_chamfer_cm} cm");
    let _ = std::fs::remove_dir_all(&dir);
}

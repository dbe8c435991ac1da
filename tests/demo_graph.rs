//! The default job (graphs/demo_body.ron) end to end at a small size: body → renders →
//! d-BiNI → Poisson → metrics, then a Poisson-depth change that reruns only the nodes from
//! `poisson` on.

use std::process::Command;

#[test]
fn the_default_graph_reconstructs_the_body_and_reruns_only_downstream_of_a_changed_param() {
    let dir = std::env::temp_dir().join(format!("econ-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let run = |depth: u32| {
        let out = Command::new(env!("CARGO_BIN_EXE_econ"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .args(["run", "graphs/demo_body.ron", "-q", "--set", "resolution=256", "--set", "decimate.target_faces=8000"])
            .arg("--set")
            .arg(format!("depth={depth}"))
            .arg("--cache")
            .arg(dir.join("cache"))
            .arg("--out")
            .arg(dir.join("out"))
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("out/run.json")).unwrap()).unwrap();
        let mut ran: Vec<String> =
            run["nodes"].as_array().unwrap().iter().filter(|n| n["status"] == "ran").map(|n| n["id"].as_str().unwrap().to_string()).collect();
        ran.sort();
        let metrics: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("out/metrics.json")).unwrap()).unwrap();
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

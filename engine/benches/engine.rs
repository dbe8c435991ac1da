//! Engine overhead on a 50-node synthetic graph of toy nodes (whose own work is nil): a cold
//! run, a fully cached run, and a run after one param changed.
//! Goal (issue "Engine"): a fully cached 50-node run costs ≤ 50 ms.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use econ_engine::cache::Store;
use econ_engine::exec::RunOptions;
use econ_engine::graph::{Assignment, FsLoader};
use econ_engine::session;
use econ_engine::testing;

fn main() {
    divan::main();
}

/// 10 constants, then 40 adders in a layered DAG; one exported output.
fn graph_text() -> String {
    let mut nodes = Vec::new();
    for i in 0..10 {
        nodes.push(format!("\"c{i}\": (kind: \"toy.const\", params: (value: {i}.0))"));
    }
    for i in 0..40 {
        let a = if i < 10 { format!("c{i}.value") } else { format!("s{}.sum", i - 10) };
        let b = if i < 10 { format!("c{}.value", (i + 1) % 10) } else { format!("s{}.sum", i - 9) };
        nodes.push(format!("\"s{i}\": (kind: \"toy.add\", params: (offset: 1.0), inputs: {{ a: \"{a}\", b: \"{b}\" }})"));
    }
    format!("(nodes: {{ {} }}, outputs: {{ result: \"s39.sum\" }})", nodes.join(",\n"))
}

struct Setup {
    dir: PathBuf,
    graph: PathBuf,
}

fn setup(tag: &str) -> Setup {
    let dir = std::env::temp_dir().join(format!("econ-bench-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let graph = dir.join("fifty.ron");
    std::fs::write(&graph, graph_text()).unwrap();
    Setup { dir, graph }
}

fn run(s: &Setup, cache: &Path, sets: &[Assignment]) {
    let registry = testing::registry().unwrap();
    let store = Store::open(cache).unwrap();
    let opts = RunOptions { jobs: 2, base_dir: s.dir.clone(), ..Default::default() };
    let (_, report) = session::run_graph(&s.graph, sets, &registry, &store, &FsLoader, &opts).unwrap();
    assert!(!report.failed());
}

#[divan::bench(sample_count = 20)]
fn cold_run(bencher: divan::Bencher) {
    let s = setup("cold");
    let n = AtomicU64::new(0);
    bencher.bench_local(|| {
        let cache = s.dir.join(format!("cache-{}", n.fetch_add(1, Ordering::Relaxed)));
        run(&s, &cache, &[]);
    });
}

#[divan::bench(sample_count = 50)]
fn fully_cached_run(bencher: divan::Bencher) {
    let s = setup("cached");
    let cache = s.dir.join("cache");
    run(&s, &cache, &[]);
    bencher.bench_local(|| run(&s, &cache, &[]));
}

#[divan::bench(sample_count = 30)]
fn one_param_changed_run(bencher: divan::Bencher) {
    let s = setup("param");
    let cache = s.dir.join("cache");
    run(&s, &cache, &[]);
    let n = AtomicU64::new(100);
    // A fresh value for the last constant each time: it and its downstream adders rerun.
    bencher.bench_local(|| {
        let set = Assignment { text: format!("c9.value={}.0", n.fetch_add(1, Ordering::Relaxed)) };
        run(&s, &cache, &[set]);
    });
}

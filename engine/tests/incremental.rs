//! Which nodes execute after each edit: cold, warm, one param changed, early cutoff, VERSION
//! bump, forced, `--until`, failures, a corrupt blob, reformatting, and a sweep.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use econ_engine::cache::Store;
use econ_engine::exec::{self, NodeStatus, Quiet, RunOptions, RunReport};
use econ_engine::graph::{Assignment, SourceLoader};
use econ_engine::session;
use econ_engine::testing;
use econ_engine::NodeRegistry;

/// Graph files held in memory.
struct Files(BTreeMap<PathBuf, String>);
impl SourceLoader for Files {
    fn load(&self, path: &Path) -> std::io::Result<String> {
        self.0.get(path).cloned().ok_or_else(|| std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"))
    }
}

const CHAIN: &str = r#"(
    vars: { "a": 1.0 },
    nodes: {
        "a": (kind: "toy.const", params: (value: "$a")),
        "b": (kind: "toy.const", params: (value: 10.0)),
        "sum": (kind: "toy.add", inputs: { a: "a.value", b: "b.value" }),
        "round": (kind: "toy.round", params: (step: 100.0), inputs: { x: "sum.sum" }),
        "scaled": (kind: "toy.scale", params: (factor: 2.0), inputs: { x: "round.y" }),
        "other": (kind: "toy.scale", inputs: { x: "b.value" }),
    },
    outputs: { result: "scaled.y" },
)"#;

struct Bench {
    _dir: tempdir::TempDir,
    store: Store,
    files: Files,
}

mod tempdir {
    //! A minimal self-deleting temporary directory.
    pub struct TempDir(pub std::path::PathBuf);
    impl TempDir {
        pub fn new(tag: &str) -> Self {
            static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
            let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let p = std::env::temp_dir().join(format!("econ-test-{tag}-{}-{n}", std::process::id()));
            let _ = std::fs::remove_dir_all(&p);
            std::fs::create_dir_all(&p).unwrap();
            TempDir(p)
        }
        pub fn path(&self) -> &std::path::Path {
            &self.0
        }
    }
    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

impl Bench {
    fn new(graph: &str) -> Self {
        let dir = tempdir::TempDir::new("incremental");
        let store = Store::open(&dir.path().join("cache")).unwrap();
        let mut files = BTreeMap::new();
        files.insert(PathBuf::from("g.ron"), graph.to_string());
        Bench { _dir: dir, store, files: Files(files) }
    }
    fn run_with(&self, registry: &NodeRegistry, sets: &[&str], opts: RunOptions) -> RunReport {
        let sets: Vec<Assignment> = sets.iter().map(|s| Assignment { text: s.to_string() }).collect();
        let opts = RunOptions { base_dir: self._dir.path().to_path_buf(), ..opts };
        let (_, report) = session::run_graph(Path::new("g.ron"), &sets, registry, &self.store, &self.files, &opts).unwrap();
        report
    }
    fn run(&self, sets: &[&str]) -> Vec<String> {
        let r = self.run_with(&testing::registry().unwrap(), sets, RunOptions { jobs: 2, ..Default::default() });
        assert!(!r.failed(), "{:?}", r.nodes);
        r.ran().into_iter().map(String::from).collect()
    }
}

#[test]
fn cold_run_executes_every_node_and_warm_run_none() {
    let b = Bench::new(CHAIN);
    let mut cold = b.run(&[]);
    cold.sort();
    assert_eq!(cold, ["a", "b", "other", "round", "scaled", "sum"]);
    let reads_before = b.store.blob_reads();
    assert!(b.run(&[]).is_empty());
    assert_eq!(b.store.blob_reads(), reads_before, "a fully cached run reads no blobs");
}

#[test]
fn changing_one_param_reruns_that_node_and_its_dependents_only() {
    let b = Bench::new(CHAIN);
    b.run(&[]);
    assert_eq!(b.run(&["round.step=1.0"]), ["round", "scaled"]);
}

#[test]
fn an_upstream_change_with_identical_output_keeps_downstream_cached() {
    let b = Bench::new(CHAIN);
    b.run(&[]);
    // a: 1 → 2 changes `sum` (11 → 12) but rounding to 100 still gives 0: early cutoff.
    assert_eq!(b.run(&["a=2.0"]), ["a", "sum", "round"]);
}

#[test]
fn a_version_bump_reruns_that_kind_and_dependents_only() {
    let b = Bench::new(CHAIN);
    b.run(&[]);
    let bumped = testing::registry_with_scale_version::<2>().unwrap();
    let r = b.run_with(&bumped, &[], RunOptions::default());
    let mut ran = r.ran();
    ran.sort();
    assert_eq!(ran, ["other", "scaled"]);
}

#[test]
fn forcing_a_node_reruns_it_and_early_cutoff_still_applies() {
    let b = Bench::new(CHAIN);
    b.run(&[]);
    let r = b.run_with(&testing::registry().unwrap(), &[], RunOptions { force: ["sum".to_string()].into(), ..Default::default() });
    assert_eq!(r.ran(), ["sum"]);
}

#[test]
fn until_runs_only_the_ancestors_of_the_target() {
    let b = Bench::new(CHAIN);
    let r = b.run_with(&testing::registry().unwrap(), &[], RunOptions { until: Some("sum".into()), ..Default::default() });
    let mut ran = r.ran();
    ran.sort();
    assert_eq!(ran, ["a", "b", "sum"]);
    assert_eq!(r.node("scaled").unwrap().status, NodeStatus::NotNeeded);
}

#[test]
fn a_failing_node_stops_only_its_dependents() {
    let b = Bench::new(
        r#"(nodes: {
            "a": (kind: "toy.const", params: (value: 1.0)),
            "bad": (kind: "toy.fail", params: (message: "boom"), inputs: { x: "a.value" }),
            "after": (kind: "toy.scale", inputs: { x: "bad.y" }),
            "fine": (kind: "toy.scale", inputs: { x: "a.value" }),
        })"#,
    );
    let r = b.run_with(&testing::registry().unwrap(), &[], RunOptions { jobs: 2, ..Default::default() });
    assert!(r.failed());
    assert_eq!(r.node("bad").unwrap().status, NodeStatus::Failed);
    assert_eq!(r.node("bad").unwrap().error.as_deref(), Some("node `bad` (toy.fail v1) failed: invalid input: boom"));
    assert_eq!(r.node("after").unwrap().status, NodeStatus::Skipped);
    assert_eq!(r.node("fine").unwrap().status, NodeStatus::Ran);
}

#[test]
fn a_corrupted_blob_is_detected_warned_about_and_recomputed() {
    let b = Bench::new(CHAIN);
    let first = b.run_with(&testing::registry().unwrap(), &[], RunOptions::default());
    // Corrupt the blob `sum` produced, then force `round` so it must read it.
    let digest = first.node("sum").unwrap().outputs["sum"];
    let hex = digest.hex();
    let blob = b.store.root().join("blobs").join(&hex[..2]).join(&hex);
    let mut bytes = std::fs::read(&blob).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0xff;
    std::fs::write(&blob, bytes).unwrap();

    struct Warnings(std::sync::Mutex<Vec<String>>);
    impl econ_engine::ProgressSink for Warnings {
        fn progress(&self, _: &str, _: f32, _: &str) {}
        fn warn(&self, node: &str, message: &str) {
            self.0.lock().unwrap().push(format!("{node}: {message}"));
        }
    }
    impl exec::RunObserver for Warnings {}
    let warnings = Warnings(Default::default());
    let registry = testing::registry().unwrap();
    let loaded = session::load_plan(Path::new("g.ron"), &[], &[], &registry, &b.files, Path::new(".")).unwrap();
    let opts = RunOptions { force: ["round".to_string()].into(), ..Default::default() };
    let r = exec::run(&loaded.plan, &b.store, &registry, &opts, &warnings, &AtomicBool::new(false)).unwrap();
    assert!(!r.failed());
    let w = warnings.0.lock().unwrap();
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(w[0].starts_with("sum: cached output `sum` is unusable (content does not match its digest)"), "{}", w[0]);
    // The blob was rewritten intact.
    assert_eq!(econ_engine::cache::Digest::of(&std::fs::read(&blob).unwrap()), digest);
}

#[test]
fn reformatting_and_reordering_a_graph_never_changes_keys() {
    let keys = |text: &str| -> BTreeMap<String, String> {
        let b = Bench::new(text);
        let r = b.run_with(&testing::registry().unwrap(), &[], RunOptions::default());
        r.nodes.iter().map(|n| (n.id.clone(), n.key.unwrap().hex())).collect()
    };
    let reference = keys(CHAIN);
    // Deterministic pseudo-random reformattings: node order, field order, whitespace,
    // comments, defaults written out, numbers spelled differently.
    let nodes = [
        r#""a": (params: (value: "$a"), kind: "toy.const")"#,
        r#""b": ( kind : "toy.const" , params : ( value : 1e1 , delay_ms: 0 ) )"#,
        r#""sum": (inputs: {b: "b.value", "a": "a.value"}, kind: "toy.add", params: (offset: 0.0))"#,
        r#""round": (kind: "toy.round", /* step */ params: (step: 100), inputs: { x: "sum.sum" })"#,
        r#""scaled": (kind: "toy.scale", params: (factor: 2.0,), inputs: { x: "round.y", },)"#,
        r#""other": (kind: "toy.scale", params: (factor: 1.0), inputs: { x: "b.value" })"#,
    ];
    let mut seed = 12345u64;
    for round in 0..20 {
        let mut order: Vec<usize> = (0..nodes.len()).collect();
        for i in (1..order.len()).rev() {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            order.swap(i, (seed >> 33) as usize % (i + 1));
        }
        let sep = if round % 2 == 0 { ",\n        " } else { ", // node\n" };
        let body: Vec<&str> = order.iter().map(|&i| nodes[i]).collect();
        let text = format!("(\n  outputs: {{ result: \"scaled.y\" }},\n  nodes: {{ {} }},\n  vars: {{ \"a\": 1.0 }}\n)\n", body.join(sep));
        assert_eq!(keys(&text), reference, "reformatted graph #{round}:\n{text}");
    }
}

#[test]
fn a_three_value_sweep_computes_the_shared_prefix_once() {
    let dir = tempdir::TempDir::new("sweep");
    std::fs::write(dir.path().join("g.ron"), CHAIN).unwrap();
    let sweep_path = dir.path().join("s.ron");
    std::fs::write(&sweep_path, r#"(graph: "g.ron", axes: [(name: "factor", param: "scaled.factor", values: [1.0, 2.0, 3.0])], collect: ["result"])"#).unwrap();
    let mut sources = econ_engine::source::SourceMap::new();
    let sweep = econ_engine::sweep::load(&sweep_path, &econ_engine::graph::FsLoader, &mut sources).unwrap();
    let store = Store::open(&dir.path().join("cache")).unwrap();
    let registry = testing::registry().unwrap();
    let opts = RunOptions { base_dir: dir.path().to_path_buf(), ..Default::default() };
    let out = dir.path().join("out");
    let rows = session::run_sweep(&sweep, &registry, &store, &econ_engine::graph::FsLoader, &opts, &Quiet, &AtomicBool::new(false), &out).unwrap();
    assert_eq!(rows.iter().map(|r| r.n_ran).collect::<Vec<_>>(), [6, 1, 1]);
    assert_eq!(rows.iter().map(|r| r.values["result.value"]).collect::<Vec<_>>(), [0.0, 0.0, 0.0]);
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert_eq!(csv.lines().next().unwrap(), "variant,factor,status,secs,nodes_ran,result.value");
    assert_eq!(csv.lines().count(), 4);
}

#[test]
fn changing_the_content_of_a_file_param_reruns_the_reader() {
    let dir = tempdir::TempDir::new("file");
    std::fs::write(dir.path().join("data.txt"), "hello").unwrap();
    let graph = r#"(nodes: { "f": (kind: "toy.file", params: (path: "data.txt")), "s": (kind: "toy.scale", inputs: { x: "f.len" }) })"#;
    std::fs::write(dir.path().join("g.ron"), graph).unwrap();
    let store = Store::open(&dir.path().join("cache")).unwrap();
    let registry = testing::registry().unwrap();
    let opts = RunOptions { base_dir: dir.path().to_path_buf(), ..Default::default() };
    let run = || session::run_graph(&dir.path().join("g.ron"), &[], &registry, &store, &econ_engine::graph::FsLoader, &opts).unwrap().1;
    assert_eq!(run().ran(), ["f", "s"]);
    assert!(run().ran().is_empty());
    // Same length, different content: the reader reruns, its `len` output is unchanged.
    std::fs::write(dir.path().join("data.txt"), "world").unwrap();
    assert_eq!(run().ran(), ["f"]);
}

#[test]
fn a_snapshot_loader_serves_the_text_it_first_read_even_after_the_file_changes() {
    use econ_engine::graph::{SnapshotLoader, SourceLoader};
    let dir = tempdir::TempDir::new("snapshot");
    let path = dir.path().join("g.ron");
    std::fs::write(&path, "(nodes: {})").unwrap();
    let loader = SnapshotLoader::default();
    assert_eq!(loader.load(&path).unwrap(), "(nodes: {})");
    // An edit made while a sweep runs (here: half-written) is not seen by later variants.
    std::fs::write(&path, "(nodes: {").unwrap();
    assert_eq!(loader.load(&path).unwrap(), "(nodes: {})");
    // A file it has never read is read from disk, and a missing one is an error.
    let other = dir.path().join("h.ron");
    std::fs::write(&other, "(nodes: { })").unwrap();
    assert_eq!(loader.load(&other).unwrap(), "(nodes: { })");
    assert!(loader.load(&dir.path().join("missing.ron")).is_err());
}

/// An artifact whose decoder rounds to f32 (as serde_json's default float parser was one ulp
/// off): a node reading it from the cache would see another number than one reading it from
/// memory under the same key.
mod lossy {
    use econ_engine::{ArtifactType, DecodeError, Decoder, Encoder, ExportError, Inputs, Node, NodeContext, NodeError, Outputs, PortSpec};

    #[derive(Debug)]
    pub struct Lossy(pub f64);
    impl econ_engine::Artifact for Lossy {
        fn type_name(&self) -> &'static str {
            Self::TYPE_NAME
        }
        fn encode(&self, out: &mut Encoder) {
            out.f64(self.0)
        }
        fn export(&self, _: &std::path::Path, format: &str) -> Result<(), ExportError> {
            Err(ExportError::unsupported::<Self>(format))
        }
        fn as_any(&self) -> &dyn std::any::Any {
            self
        }
    }
    impl ArtifactType for Lossy {
        const TYPE_NAME: &'static str = "lossy";
        const DOC: &'static str = "a number stored as f32 (test)";
        const EXPORT_FORMATS: &'static [&'static str] = &[];
        fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
            Ok(Lossy(d.f64()? as f32 as f64))
        }
    }

    pub struct MakeLossy;
    impl Node for MakeLossy {
        const KIND: &'static str = "test.lossy";
        const VERSION: u32 = 1;
        const DOC: &'static str = "Wraps a number into a lossy artifact.";
        type Params = econ_engine::testing::ScaleParams;
        fn inputs() -> Vec<PortSpec> {
            vec![PortSpec::required::<econ_engine::testing::Number>("x", "a number")]
        }
        fn outputs() -> Vec<PortSpec> {
            vec![PortSpec::required::<Lossy>("y", "the same number, lossy")]
        }
        fn run(&self, _: &NodeContext<'_>, p: &Self::Params, inputs: &Inputs) -> Result<Outputs, NodeError> {
            Ok(Outputs::new().with("y", Lossy(inputs.get::<econ_engine::testing::Number>("x")?.0 * p.factor)))
        }
    }
}

/// The check runs in debug builds, the profile of `cargo test`.
#[cfg(debug_assertions)]
#[test]
fn an_artifact_that_does_not_survive_its_encoding_fails_its_node_in_tests() {
    let b = Bench::new(
        r#"(nodes: {
            "a": (kind: "toy.const", params: (value: 0.1)),
            "l": (kind: "test.lossy", params: (factor: 1.0), inputs: { x: "a.value" }),
        })"#,
    );
    let mut registry = testing::registry().unwrap();
    registry.register_artifact::<lossy::Lossy>().unwrap();
    registry.register(lossy::MakeLossy).unwrap();
    let r = b.run_with(&registry, &[], RunOptions { jobs: 1, ..Default::default() });
    let error = r.node("l").unwrap().error.clone().unwrap_or_default();
    assert!(error.contains("`lossy` changes when encoded and decoded"), "{error}");
    assert_eq!(r.node("a").unwrap().status, NodeStatus::Ran);
}

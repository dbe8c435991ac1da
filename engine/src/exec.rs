//! The scheduler: computes cache keys from content, skips nodes whose key is recorded, runs
//! the others in parallel (bounded by `jobs`), and stops only the dependents of a failure.
//!
//! Keys are computed as nodes complete, because a key depends on the *digests* of the
//! inputs: a rerun upstream node with byte-identical output leaves its dependents' keys
//! unchanged (early cutoff). A fully cached run reads key records only, never blobs.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use crate::artifact::{frame_blob, unframe_blob, Artifact};
use crate::cache::{Digest, KeyRecord, NodeManifest, Store};
use crate::graph::{file_path, Plan};
use crate::node::{Inputs, NodeContext, NodeError, ProgressSink};
use crate::registry::NodeRegistry;

/// How a run behaves.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Nodes running at once (and the rayon threads they share).
    pub jobs: usize,
    /// Node ids to recompute even when cached.
    pub force: BTreeSet<String>,
    /// Run only this node and its ancestors.
    pub until: Option<String>,
    /// Directory relative file params resolve against.
    pub base_dir: PathBuf,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions { jobs: 1, force: BTreeSet::new(), until: None, base_dir: PathBuf::from(".") }
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NodeStatus {
    /// Outputs came from the cache.
    Hit,
    /// The node ran.
    Ran,
    Failed,
    /// Not run because an input failed.
    Skipped,
    /// Not needed (outside `--until`).
    NotNeeded,
}

impl NodeStatus {
    pub fn as_str(&self) -> &'static str {
        match self {
            NodeStatus::Hit => "hit",
            NodeStatus::Ran => "ran",
            NodeStatus::Failed => "failed",
            NodeStatus::Skipped => "skipped",
            NodeStatus::NotNeeded => "not-needed",
        }
    }
}

/// What happened to one node.
#[derive(Debug, Clone)]
pub struct NodeReport {
    pub id: String,
    pub kind: String,
    pub version: u32,
    pub key: Option<Digest>,
    pub status: NodeStatus,
    /// Time inside the node's `run` (0 for hits).
    pub secs: f64,
    pub outputs: BTreeMap<String, Digest>,
    pub error: Option<String>,
}

/// What happened in a run.
#[derive(Debug, Clone)]
pub struct RunReport {
    pub graph: String,
    pub secs: f64,
    /// Wall time during which no node `run` was executing (keys, cache, scheduling, blob
    /// I/O, exports excluded).
    pub engine_overhead_secs: f64,
    pub nodes: Vec<NodeReport>,
}

impl RunReport {
    pub fn failed(&self) -> bool {
        self.nodes.iter().any(|n| matches!(n.status, NodeStatus::Failed | NodeStatus::Skipped))
    }
    pub fn node(&self, id: &str) -> Option<&NodeReport> {
        self.nodes.iter().find(|n| n.id == id)
    }
    /// Ids of nodes that ran, in plan order (what tests snapshot).
    pub fn ran(&self) -> Vec<&str> {
        self.nodes.iter().filter(|n| n.status == NodeStatus::Ran).map(|n| n.id.as_str()).collect()
    }
    /// `run.json` as the CLI writes it.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "graph": self.graph,
            "secs": self.secs,
            "engine_overhead_secs": self.engine_overhead_secs,
            "nodes": self.nodes.iter().map(|n| serde_json::json!({
                "id": n.id,
                "kind": n.kind,
                "version": n.version,
                "key": n.key.map(|k| k.hex()),
                "status": n.status.as_str(),
                "secs": n.secs,
                "outputs": n.outputs.iter().map(|(p, d)| (p.clone(), serde_json::Value::String(d.hex()))).collect::<serde_json::Map<_, _>>(),
                "error": n.error,
            })).collect::<Vec<_>>(),
        })
    }
}

/// Told about node starts and ends, progress and warnings (the CLI draws bars from it).
pub trait RunObserver: ProgressSink {
    fn node_started(&self, _id: &str, _kind: &str) {}
    fn node_finished(&self, _report: &NodeReport) {}
}

/// An observer that ignores everything.
pub struct Quiet;
impl ProgressSink for Quiet {
    fn progress(&self, _: &str, _: f32, _: &str) {}
    fn warn(&self, _: &str, _: &str) {}
}
impl RunObserver for Quiet {}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("`--until {0}`: no such node")]
    UnknownUntil(String),
    #[error("`--force {0}`: no such node")]
    UnknownForce(String),
    #[error("cannot start the thread pool: {0}")]
    Pool(String),
}

type Values = BTreeMap<String, Arc<dyn Artifact>>;

struct Slot {
    /// port → (type, digest); set once the node is done.
    digests: Option<BTreeMap<String, (String, Digest)>>,
    values: Option<Values>,
    status: Option<NodeStatus>,
}

/// Everything a worker needs.
struct Ctx<'a> {
    plan: &'a Plan,
    store: &'a Store,
    registry: &'a NodeRegistry,
    opts: &'a RunOptions,
    observer: &'a dyn RunObserver,
    cancel: &'a AtomicBool,
    pool: &'a rayon::ThreadPool,
    slots: Vec<Mutex<Slot>>,
    reports: Mutex<BTreeMap<usize, NodeReport>>,
    /// (start, end) of every node `run`, to tell node time from engine time.
    node_intervals: Mutex<Vec<(Instant, Instant)>>,
}

/// Hashes the files named by a node's params.
fn file_digests(base_dir: &Path, params: &dyn crate::node::ErasedParams) -> Result<BTreeMap<String, Digest>, String> {
    let mut out = BTreeMap::new();
    for (field, file) in params.input_files() {
        if file.is_empty() {
            continue;
        }
        let path = file_path(base_dir, &file);
        let bytes = std::fs::read(&path).map_err(|e| format!("cannot read {} (param `{field}`): {e}", path.display()))?;
        out.insert(field.to_string(), Digest::of(&bytes));
    }
    Ok(out)
}

/// The cache key: kind, version, canonical params, input digests, file digests, salt.
pub fn compute_key(
    kind: &str,
    version: u32,
    params: &str,
    inputs: &BTreeMap<String, Digest>,
    files: &BTreeMap<String, Digest>,
    salt: &Digest,
) -> Digest {
    let mut h = blake3::Hasher::new();
    // Schema 2 (2026-12-15): JSON artifacts decode exactly since then; schema-1 caches may
    // hold outputs computed from a body decoded one ulp off, so their keys retire.
    h.update(b"econ-node-key/2\0");
    h.update(kind.as_bytes());
    h.update(b"\0");
    h.update(&version.to_le_bytes());
    h.update(params.as_bytes());
    h.update(b"\0inputs\0");
    for (port, d) in inputs {
        h.update(port.as_bytes());
        h.update(b"\0");
        h.update(&d.0);
    }
    h.update(b"\0files\0");
    for (field, d) in files {
        h.update(field.as_bytes());
        h.update(b"\0");
        h.update(&d.0);
    }
    h.update(&salt.0);
    Digest(*h.finalize().as_bytes())
}

/// What the engine needs to know about a node before deciding hit or run.
pub(crate) struct Prepared {
    pub key: Digest,
    pub manifest: NodeManifest,
}

pub(crate) fn prepare(plan: &Plan, i: usize, input_digests: BTreeMap<String, Digest>, base_dir: &Path) -> Result<Prepared, String> {
    let n = &plan.nodes[i];
    let files = file_digests(base_dir, n.params.as_ref())?;
    let params = n.params.canonical();
    let salt = Digest::of(&n.node.key_salt());
    let key = compute_key(n.kind, n.node.version(), &params, &input_digests, &files, &salt);
    let manifest = NodeManifest { kind: n.kind.to_string(), version: n.node.version(), key, params, inputs: input_digests, files, salt };
    Ok(Prepared { key, manifest })
}

/// Runs the plan. The report lists every node in plan order.
pub fn run(
    plan: &Plan,
    store: &Store,
    registry: &NodeRegistry,
    opts: &RunOptions,
    observer: &dyn RunObserver,
    cancel: &AtomicBool,
) -> Result<RunReport, RunError> {
    let started = Instant::now();
    for f in &opts.force {
        if plan.index_of(f).is_none() {
            return Err(RunError::UnknownForce(f.clone()));
        }
    }
    let needed: BTreeSet<usize> = match &opts.until {
        Some(id) => plan.ancestors(plan.index_of(id).ok_or_else(|| RunError::UnknownUntil(id.clone()))?),
        None => (0..plan.nodes.len()).collect(),
    };
    let jobs = opts.jobs.max(1);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build().map_err(|e| RunError::Pool(e.to_string()))?;
    let ctx = Ctx {
        plan,
        store,
        registry,
        opts,
        observer,
        cancel,
        pool: &pool,
        slots: (0..plan.nodes.len()).map(|_| Mutex::new(Slot { digests: None, values: None, status: None })).collect(),
        reports: Mutex::new(BTreeMap::new()),
        node_intervals: Mutex::new(Vec::new()),
    };

    // Dependency counting over the needed sub-graph.
    let mut dependents: Vec<Vec<usize>> = vec![Vec::new(); plan.nodes.len()];
    let mut waiting: Vec<usize> = vec![0; plan.nodes.len()];
    for &i in &needed {
        let srcs: BTreeSet<usize> = plan.nodes[i].inputs.values().map(|(s, _)| *s).collect();
        waiting[i] = srcs.len();
        for s in srcs {
            dependents[s].push(i);
        }
    }
    let waiting = Mutex::new(waiting);
    let (tx, rx) = crossbeam::channel::unbounded::<Option<usize>>();
    let remaining = Mutex::new(needed.len());
    for &i in &needed {
        if waiting.lock().unwrap()[i] == 0 {
            tx.send(Some(i)).unwrap();
        }
    }
    if needed.is_empty() {
        for _ in 0..jobs {
            tx.send(None).unwrap();
        }
    }
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            let rx = rx.clone();
            let tx = tx.clone();
            let (ctx, dependents, waiting, remaining) = (&ctx, &dependents, &waiting, &remaining);
            scope.spawn(move || {
                while let Ok(Some(i)) = rx.recv() {
                    process(ctx, i);
                    let mut w = waiting.lock().unwrap();
                    for &d in &dependents[i] {
                        w[d] -= 1;
                        if w[d] == 0 {
                            tx.send(Some(d)).unwrap();
                        }
                    }
                    drop(w);
                    let mut r = remaining.lock().unwrap();
                    *r -= 1;
                    if *r == 0 {
                        for _ in 0..jobs {
                            tx.send(None).unwrap();
                        }
                    }
                }
            });
        }
    });

    let mut reports = ctx.reports.into_inner().unwrap();
    let nodes = plan
        .nodes
        .iter()
        .enumerate()
        .map(|(i, n)| {
            reports.remove(&i).unwrap_or_else(|| NodeReport {
                id: n.id.clone(),
                kind: n.kind.to_string(),
                version: n.node.version(),
                key: None,
                status: NodeStatus::NotNeeded,
                secs: 0.0,
                outputs: BTreeMap::new(),
                error: None,
            })
        })
        .collect();
    let secs = started.elapsed().as_secs_f64();
    let busy_secs = union_secs(ctx.node_intervals.into_inner().unwrap());
    Ok(RunReport { graph: plan.name.clone(), secs, engine_overhead_secs: (secs - busy_secs).max(0.0), nodes })
}

/// Wall time during which at least one node was running.
fn union_secs(mut intervals: Vec<(Instant, Instant)>) -> f64 {
    intervals.sort();
    let mut total = 0.0;
    let mut current: Option<(Instant, Instant)> = None;
    for (start, end) in intervals {
        match &mut current {
            Some((_, e)) if start <= *e => *e = (*e).max(end),
            _ => {
                if let Some((s, e)) = current {
                    total += (e - s).as_secs_f64();
                }
                current = Some((start, end));
            }
        }
    }
    if let Some((s, e)) = current {
        total += (e - s).as_secs_f64();
    }
    total
}

fn finish(ctx: &Ctx<'_>, i: usize, report: NodeReport) {
    ctx.observer.node_finished(&report);
    ctx.reports.lock().unwrap().insert(i, report);
}

fn process(ctx: &Ctx<'_>, i: usize) {
    let n = &ctx.plan.nodes[i];
    let mut report = NodeReport {
        id: n.id.clone(),
        kind: n.kind.to_string(),
        version: n.node.version(),
        key: None,
        status: NodeStatus::Skipped,
        secs: 0.0,
        outputs: BTreeMap::new(),
        error: None,
    };
    // Input digests; any failed input skips this node.
    let mut input_digests = BTreeMap::new();
    for (port, (src, src_port)) in &n.inputs {
        let slot = ctx.slots[*src].lock().unwrap();
        match slot.digests.as_ref().and_then(|d| d.get(src_port)) {
            Some((_, d)) => {
                input_digests.insert(port.clone(), *d);
            }
            None => {
                drop(slot);
                report.error = Some(format!("input `{port}` from `{}` is unavailable", ctx.plan.nodes[*src].id));
                ctx.slots[i].lock().unwrap().status = Some(NodeStatus::Skipped);
                return finish(ctx, i, report);
            }
        }
    }
    if ctx.cancel.load(Ordering::Relaxed) {
        report.error = Some("cancelled".into());
        return finish(ctx, i, report);
    }
    let prepared = match prepare(ctx.plan, i, input_digests, &ctx.opts.base_dir) {
        Ok(p) => p,
        Err(e) => return fail(ctx, i, report, e),
    };
    report.key = Some(prepared.key);
    let forced = ctx.opts.force.contains(&n.id);
    let record = if forced { None } else { ctx.store.get_record(&prepared.key) };
    let record = match record {
        Some(r) => Some(r),
        None => {
            // Compute under the per-key lock; another process may have done it meanwhile.
            let _lock = match ctx.store.lock_key(&prepared.key) {
                Ok(l) => l,
                Err(e) => return fail(ctx, i, report, e.to_string()),
            };
            let again = if forced { None } else { ctx.store.get_record(&prepared.key) };
            match again {
                Some(r) => Some(r),
                None => {
                    ctx.observer.node_started(&n.id, n.kind);
                    match execute(ctx, i, &prepared) {
                        Ok((values, record)) => {
                            report.status = NodeStatus::Ran;
                            report.secs = record.secs;
                            report.outputs = record.outputs.iter().map(|(p, (_, d))| (p.clone(), *d)).collect();
                            let mut slot = ctx.slots[i].lock().unwrap();
                            slot.digests = Some(record.outputs.clone());
                            slot.values = Some(values);
                            slot.status = Some(NodeStatus::Ran);
                            drop(slot);
                            let _ = write_manifest(ctx, i, &prepared.manifest);
                            return finish(ctx, i, report);
                        }
                        Err(e) => return fail(ctx, i, report, e),
                    }
                }
            }
        }
    };
    let record = record.expect("record");
    report.status = NodeStatus::Hit;
    report.outputs = record.outputs.iter().map(|(p, (_, d))| (p.clone(), *d)).collect();
    let mut slot = ctx.slots[i].lock().unwrap();
    slot.digests = Some(record.outputs);
    slot.status = Some(NodeStatus::Hit);
    drop(slot);
    let _ = write_manifest(ctx, i, &prepared.manifest);
    finish(ctx, i, report)
}

fn write_manifest(ctx: &Ctx<'_>, i: usize, manifest: &NodeManifest) -> Result<(), crate::cache::CacheError> {
    let id = &ctx.plan.nodes[i].id;
    if ctx.store.get_manifest(&ctx.plan.name, id).as_ref() != Some(manifest) {
        ctx.store.put_manifest(&ctx.plan.name, id, manifest)?;
    }
    Ok(())
}

fn fail(ctx: &Ctx<'_>, i: usize, mut report: NodeReport, error: String) {
    let n = &ctx.plan.nodes[i];
    report.status = NodeStatus::Failed;
    report.error = Some(format!("node `{}` ({} v{}) failed: {error}", n.id, n.kind, n.node.version()));
    ctx.slots[i].lock().unwrap().status = Some(NodeStatus::Failed);
    finish(ctx, i, report)
}

/// Loads the value of `src.port`, from memory or from its blob. A corrupt or missing blob
/// is reported and recomputed by rerunning `src`.
fn input_value(ctx: &Ctx<'_>, src: usize, port: &str) -> Result<Arc<dyn Artifact>, String> {
    {
        let slot = ctx.slots[src].lock().unwrap();
        if let Some(v) = slot.values.as_ref().and_then(|v| v.get(port)) {
            return Ok(v.clone());
        }
    }
    let (type_name, digest) = {
        let slot = ctx.slots[src].lock().unwrap();
        slot.digests.as_ref().and_then(|d| d.get(port)).cloned().ok_or_else(|| format!("output `{port}` of `{}` unavailable", ctx.plan.nodes[src].id))?
    };
    match load_blob(ctx.store, ctx.registry, &type_name, &digest) {
        Ok(v) => Ok(v),
        Err(problem) => {
            let src_id = &ctx.plan.nodes[src].id;
            ctx.observer.warn(src_id, &format!("cached output `{port}` is unusable ({problem}); recomputing `{src_id}`"));
            ctx.store.drop_blob(&digest);
            let prepared = {
                let inputs = ctx.plan.nodes[src]
                    .inputs
                    .iter()
                    .map(|(p, (s, sp))| {
                        let slot = ctx.slots[*s].lock().unwrap();
                        (p.clone(), slot.digests.as_ref().and_then(|d| d.get(sp)).map(|x| x.1).unwrap_or(Digest([0; 32])))
                    })
                    .collect();
                prepare(ctx.plan, src, inputs, &ctx.opts.base_dir)?
            };
            let _lock = ctx.store.lock_key(&prepared.key).map_err(|e| e.to_string())?;
            let (values, record) = execute(ctx, src, &prepared)?;
            let mut slot = ctx.slots[src].lock().unwrap();
            slot.digests = Some(record.outputs);
            slot.values = Some(values);
            slot.values.as_ref().unwrap().get(port).cloned().ok_or_else(|| format!("recomputed `{src_id}` lacks `{port}`"))
        }
    }
}

/// Reads and decodes a blob, checking its framing, checksum and type.
pub fn load_blob(store: &Store, registry: &NodeRegistry, type_name: &str, digest: &Digest) -> Result<Arc<dyn Artifact>, String> {
    let bytes = store.read_blob(digest).map_err(|e| e.to_string())?;
    if Digest::of(&bytes) != *digest {
        return Err("content does not match its digest".into());
    }
    let (stored_type, payload) = unframe_blob(&bytes).map_err(|e| e.to_string())?;
    if stored_type != type_name {
        return Err(format!("holds `{stored_type}`, expected `{type_name}`"));
    }
    let info = registry.artifact(type_name).ok_or_else(|| format!("artifact type `{type_name}` is not registered"))?;
    (info.decode)(payload).map_err(|e| e.to_string())
}

/// Runs node `i` on its loaded inputs and stores its outputs and key record.
fn execute(ctx: &Ctx<'_>, i: usize, prepared: &Prepared) -> Result<(Values, KeyRecord), String> {
    let n = &ctx.plan.nodes[i];
    let mut inputs = BTreeMap::new();
    for (port, (src, src_port)) in &n.inputs {
        inputs.insert(port.clone(), input_value(ctx, *src, src_port)?);
    }
    let inputs = Inputs::new(inputs);
    let ctx_node = NodeContext::new(&n.id, ctx.opts.jobs.max(1), &ctx.opts.base_dir, ctx.observer, ctx.cancel);
    let started = Instant::now();
    let result = ctx.pool.install(|| {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| n.node.run(&ctx_node, n.params.as_ref(), &inputs)))
    });
    let ended = Instant::now();
    let secs = (ended - started).as_secs_f64();
    ctx.node_intervals.lock().unwrap().push((started, ended));
    let outputs = match result {
        Ok(Ok(o)) => o,
        Ok(Err(NodeError::Cancelled)) => return Err("cancelled".into()),
        Ok(Err(e)) => return Err(e.to_string()),
        Err(panic) => {
            let msg = panic.downcast_ref::<String>().cloned().or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_default();
            return Err(format!("internal error (panic): {msg}"));
        }
    };
    let values = outputs.into_map();
    let mut record = KeyRecord { kind: n.kind.to_string(), version: n.node.version(), outputs: BTreeMap::new(), secs };
    for spec in n.node.outputs() {
        match values.get(spec.name) {
            None if spec.optional => {}
            None => return Err(format!("internal error: produced no `{}` output", spec.name)),
            Some(v) if v.type_name() != spec.artifact => {
                return Err(format!("internal error: output `{}` is `{}`, declared `{}`", spec.name, v.type_name(), spec.artifact));
            }
            Some(v) => {
                let blob = frame_blob(v.as_ref());
                // A node downstream of this one reads `v` from memory in this run and the
                // decoded blob in a later one, under the same key: the two must be the same
                // value. Debug builds (all tests) check that the encoding round-trips.
                #[cfg(debug_assertions)]
                check_round_trip(ctx.registry, spec.artifact, &blob)?;
                let digest = Digest::of(&blob);
                ctx.store.put_blob(&digest, &blob).map_err(|e| e.to_string())?;
                record.outputs.insert(spec.name.to_string(), (spec.artifact.to_string(), digest));
            }
        }
    }
    ctx.store.put_record(&prepared.key, &record).map_err(|e| e.to_string())?;
    Ok((values, record))
}

/// Decodes a freshly framed blob and frames it again: different bytes mean the artifact type
/// loses information in its encoding, so cached and in-memory inputs would differ.
#[cfg(debug_assertions)]
fn check_round_trip(registry: &NodeRegistry, type_name: &str, blob: &[u8]) -> Result<(), String> {
    let (_, payload) = unframe_blob(blob).map_err(|e| format!("internal error: own blob of `{type_name}` is unreadable: {e}"))?;
    let info = registry.artifact(type_name).ok_or_else(|| format!("artifact type `{type_name}` is not registered"))?;
    let decoded = (info.decode)(payload).map_err(|e| format!("internal error: `{type_name}` does not decode its own encoding: {e}"))?;
    if frame_blob(decoded.as_ref()) != blob {
        return Err(format!("internal error: `{type_name}` changes when encoded and decoded (cached inputs would differ from in-memory ones)"));
    }
    Ok(())
}

/// Writes the plan's outputs into `out_dir` as `<name>.<ext>` (atomic renames). Values come
/// from the cache: these are the only blobs a fully cached run reads.
pub fn export_outputs(plan: &Plan, report: &RunReport, store: &Store, registry: &NodeRegistry, out_dir: &Path) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(out_dir).map_err(|e| format!("cannot create {}: {e}", out_dir.display()))?;
    let mut written = Vec::new();
    for out in &plan.outputs {
        let node = &report.nodes[out.node];
        let Some(digest) = node.outputs.get(&out.port) else { continue };
        let spec = plan.nodes[out.node].node.outputs().into_iter().find(|p| p.name == out.port).expect("validated port");
        let value = load_blob(store, registry, spec.artifact, digest).map_err(|e| format!("output `{}`: {e}", out.name))?;
        let ext = out.format.trim_end_matches(|c: char| c.is_ascii_digit());
        let final_path = out_dir.join(format!("{}.{ext}", out.name));
        let tmp_path = out_dir.join(format!(".{}.{}.partial.{ext}", out.name, std::process::id()));
        value.export(&tmp_path, &out.format).map_err(|e| {
            let _ = std::fs::remove_file(&tmp_path);
            format!("output `{}`: {e}", out.name)
        })?;
        std::fs::rename(&tmp_path, &final_path).map_err(|e| format!("cannot write {}: {e}", final_path.display()))?;
        written.push(final_path);
    }
    Ok(written)
}

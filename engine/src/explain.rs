//! `explain`: says, without running, which nodes will be cache hits and why the others will
//! run, by diffing against the manifest recorded for each node by its last run.

use std::collections::BTreeMap;
use std::path::Path;

use crate::cache::{Digest, NodeManifest, Store};
use crate::exec::prepare;
use crate::graph::Plan;
use crate::source::FileId;
use crate::syntax;

/// The prediction for one node.
#[derive(Debug, Clone, PartialEq)]
pub struct Explanation {
    pub id: String,
    pub kind: String,
    pub will_run: bool,
    /// Why, in words (empty for hits).
    pub reasons: Vec<String>,
}

/// Predicts each node's fate. Downstream of a node that will run, keys are unknown until it
/// has run; those nodes are reported as running unless early cutoff saves them.
pub fn explain(plan: &Plan, store: &Store, base_dir: &Path, force: &[String]) -> Vec<Explanation> {
    let mut digests: Vec<Option<BTreeMap<String, Digest>>> = vec![None; plan.nodes.len()];
    let mut out = Vec::new();
    for (i, n) in plan.nodes.iter().enumerate() {
        let mut reasons = Vec::new();
        let previous = store.get_manifest(&plan.name, &n.id);
        let mut inputs = BTreeMap::new();
        let mut unknown_inputs = Vec::new();
        for (port, (src, src_port)) in &n.inputs {
            match digests[*src].as_ref().and_then(|d| d.get(src_port)) {
                Some(d) => {
                    inputs.insert(port.clone(), *d);
                }
                None => unknown_inputs.push((port.clone(), plan.nodes[*src].id.clone())),
            }
        }
        let forced = force.iter().any(|f| f == &n.id);
        if forced {
            reasons.push("forced with --force".to_string());
        }
        if !unknown_inputs.is_empty() {
            for (port, src) in &unknown_inputs {
                reasons.push(format!("input `{port}` comes from `{src}`, which reruns (this node stays cached if that output is byte-identical)"));
            }
            if let Some(prev) = &previous {
                diff_static(plan, i, prev, base_dir, &mut reasons);
            }
            out.push(Explanation { id: n.id.clone(), kind: n.kind.to_string(), will_run: true, reasons });
            continue;
        }
        let prepared = match prepare(plan, i, inputs, base_dir) {
            Ok(p) => p,
            Err(e) => {
                reasons.push(e);
                out.push(Explanation { id: n.id.clone(), kind: n.kind.to_string(), will_run: true, reasons });
                continue;
            }
        };
        let record = if forced { None } else { store.get_record(&prepared.key) };
        match record {
            Some(r) => {
                digests[i] = Some(r.outputs.iter().map(|(p, (_, d))| (p.clone(), *d)).collect());
                out.push(Explanation { id: n.id.clone(), kind: n.kind.to_string(), will_run: false, reasons });
            }
            None => {
                match &previous {
                    None => reasons.push("no earlier run of this node is recorded for this graph".to_string()),
                    Some(prev) => {
                        let n_before = reasons.len();
                        diff_manifest(prev, &prepared.manifest, &mut reasons);
                        if reasons.len() == n_before && !forced {
                            reasons.push("nothing changed since the last run, but its cache entry is gone (cleared or collected)".to_string());
                        }
                    }
                }
                out.push(Explanation { id: n.id.clone(), kind: n.kind.to_string(), will_run: true, reasons });
            }
        }
    }
    out
}

/// Differences that do not depend on input digests (version, params, files, salt).
fn diff_static(plan: &Plan, i: usize, prev: &NodeManifest, base_dir: &Path, reasons: &mut Vec<String>) {
    let n = &plan.nodes[i];
    if prev.kind != n.kind {
        reasons.push(format!("kind changed: {} → {}", prev.kind, n.kind));
    }
    if prev.version != n.node.version() {
        reasons.push(format!("{} VERSION changed: {} → {}", n.kind, prev.version, n.node.version()));
    }
    diff_params(&prev.params, &n.params.canonical(), reasons);
    if let Ok(p) = prepare(plan, i, BTreeMap::new(), base_dir) {
        diff_files(&prev.files, &p.manifest.files, reasons);
        if prev.salt != p.manifest.salt {
            reasons.push("the node's code salt (e.g. shader source) changed".to_string());
        }
    }
}

fn diff_manifest(prev: &NodeManifest, now: &NodeManifest, reasons: &mut Vec<String>) {
    if prev.kind != now.kind {
        reasons.push(format!("kind changed: {} → {}", prev.kind, now.kind));
    }
    if prev.version != now.version {
        reasons.push(format!("{} VERSION changed: {} → {}", now.kind, prev.version, now.version));
    }
    diff_params(&prev.params, &now.params, reasons);
    diff_files(&prev.files, &now.files, reasons);
    for (port, d) in &now.inputs {
        match prev.inputs.get(port) {
            Some(p) if p == d => {}
            Some(p) => reasons.push(format!("input `{port}` changed: {} → {}", p.short(), d.short())),
            None => reasons.push(format!("input `{port}` is newly connected")),
        }
    }
    for port in prev.inputs.keys() {
        if !now.inputs.contains_key(port) {
            reasons.push(format!("input `{port}` was disconnected"));
        }
    }
    if prev.salt != now.salt {
        reasons.push("the node's code salt (e.g. shader source) changed".to_string());
    }
}

fn diff_files(prev: &BTreeMap<String, Digest>, now: &BTreeMap<String, Digest>, reasons: &mut Vec<String>) {
    for (field, d) in now {
        if prev.get(field) != Some(d) {
            reasons.push(format!("content of the file named by param `{field}` changed"));
        }
    }
}

fn diff_params(prev: &str, now: &str, reasons: &mut Vec<String>) {
    if prev == now {
        return;
    }
    let fields = |text: &str| -> Option<BTreeMap<String, String>> {
        let v = syntax::parse(FileId(0), text).ok()?;
        Some(v.fields()?.iter().map(|f| (f.name.clone(), f.value.to_ron())).collect())
    };
    match (fields(prev), fields(now)) {
        (Some(a), Some(b)) => {
            for (name, value) in &b {
                match a.get(name) {
                    Some(old) if old == value => {}
                    Some(old) => reasons.push(format!("param `{name}` changed: {old} → {value}")),
                    None => reasons.push(format!("param `{name}` is new: {value}")),
                }
            }
        }
        _ => reasons.push("params changed".to_string()),
    }
}

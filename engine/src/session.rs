//! The entry points the CLI, sweeps and tests use: load + validate a graph into a plan, run
//! it, export its outputs, run sweeps.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use crate::cache::Store;
use crate::exec::{self, RunObserver, RunOptions, RunReport};
use crate::graph::{self, Assignment, KindSwap, Plan, RawGraph, SourceLoader};
use crate::registry::NodeRegistry;
use crate::source::{render_all, Diagnostic, SourceMap};
use crate::sweep::{ResultRow, Sweep, Variant};

/// A graph that failed validation: all diagnostics and the sources they point into.
#[derive(Debug)]
pub struct Invalid {
    pub diagnostics: Vec<Diagnostic>,
    pub sources: SourceMap,
}

impl Invalid {
    pub fn render(&self) -> String {
        render_all(&self.diagnostics, &self.sources)
    }
}

/// A validated graph with what it was made from.
pub struct Loaded {
    pub plan: Plan,
    pub raw: RawGraph,
    pub sources: SourceMap,
}

/// Loads, overrides, validates, and checks files named by params; no node runs.
pub fn load_plan(
    path: &Path,
    assignments: &[Assignment],
    swaps: &[KindSwap],
    registry: &NodeRegistry,
    loader: &dyn SourceLoader,
    base_dir: &Path,
) -> Result<Loaded, Invalid> {
    let mut sources = SourceMap::new();
    let raw = match graph::load(path, assignments, swaps, loader, &mut sources) {
        Ok(r) => r,
        Err(diagnostics) => return Err(Invalid { diagnostics, sources }),
    };
    let plan = match graph::validate(&raw, registry) {
        Ok(p) => p,
        Err(diagnostics) => return Err(Invalid { diagnostics, sources }),
    };
    let missing = graph::check_files(&raw, &plan, base_dir);
    if !missing.is_empty() {
        return Err(Invalid { diagnostics: missing, sources });
    }
    Ok(Loaded { plan, raw, sources })
}

/// Runs one sweep variant and collects its scalars.
#[allow(clippy::too_many_arguments)]
pub fn run_variant(
    sweep: &Sweep,
    variant: &Variant,
    registry: &NodeRegistry,
    store: &Store,
    loader: &dyn SourceLoader,
    opts: &RunOptions,
    observer: &dyn RunObserver,
    cancel: &AtomicBool,
    variant_dir: Option<&Path>,
) -> ResultRow {
    let mut row = ResultRow { variant: variant.clone(), status: "failed".into(), secs: 0.0, n_ran: 0, values: Default::default(), error: None };
    let loaded = match load_plan(&variant.graph, &variant.assignments, &variant.swaps, registry, loader, &opts.base_dir) {
        Ok(l) => l,
        Err(invalid) => {
            row.status = "invalid".into();
            row.error = Some(invalid.render());
            return row;
        }
    };
    let report = match exec::run(&loaded.plan, store, registry, opts, observer, cancel) {
        Ok(r) => r,
        Err(e) => {
            row.error = Some(e.to_string());
            return row;
        }
    };
    row.secs = report.secs;
    row.n_ran = report.ran().len();
    if let Some(dir) = variant_dir {
        let _ = std::fs::create_dir_all(dir);
        let _ = std::fs::write(dir.join("run.json"), serde_json::to_string_pretty(&report.to_json()).unwrap());
    }
    if report.failed() {
        row.error = report.nodes.iter().find_map(|n| n.error.clone());
        return row;
    }
    row.status = "ok".into();
    for name in &sweep.collect {
        let Some(out) = loaded.plan.outputs.iter().find(|o| &o.name == name) else {
            row.status = "failed".into();
            row.error = Some(format!("the graph has no output `{name}` to collect"));
            return row;
        };
        let digest = report.nodes[out.node].outputs.get(&out.port).copied();
        let spec = loaded.plan.nodes[out.node].node.outputs().into_iter().find(|p| p.name == out.port);
        if let (Some(digest), Some(spec)) = (digest, spec) {
            match exec::load_blob(store, registry, spec.artifact, &digest) {
                Ok(v) => {
                    for (k, x) in v.scalars() {
                        row.values.insert(format!("{name}.{k}"), x);
                    }
                }
                Err(e) => row.error = Some(format!("collecting `{name}`: {e}")),
            }
        }
    }
    row
}

/// Runs every variant of a sweep in order on the shared cache; failures become rows.
pub fn run_sweep(
    sweep: &Sweep,
    registry: &NodeRegistry,
    store: &Store,
    loader: &dyn SourceLoader,
    opts: &RunOptions,
    observer: &dyn RunObserver,
    cancel: &AtomicBool,
    out_dir: &Path,
) -> std::io::Result<Vec<ResultRow>> {
    let mut rows = Vec::new();
    for v in sweep.variants() {
        let dir: PathBuf = out_dir.join("variants").join(v.index.to_string());
        rows.push(run_variant(sweep, &v, registry, store, loader, opts, observer, cancel, Some(&dir)));
    }
    crate::sweep::write_results(sweep, &rows, out_dir)?;
    Ok(rows)
}

/// Convenience for tests and benches: load and run a graph, returning the report.
pub fn run_graph(
    path: &Path,
    assignments: &[Assignment],
    registry: &NodeRegistry,
    store: &Store,
    loader: &dyn SourceLoader,
    opts: &RunOptions,
) -> Result<(Loaded, RunReport), String> {
    let loaded = load_plan(path, assignments, &[], registry, loader, &opts.base_dir).map_err(|i| i.render())?;
    let report = exec::run(&loaded.plan, store, registry, opts, &exec::Quiet, &AtomicBool::new(false)).map_err(|e| e.to_string())?;
    Ok((loaded, report))
}

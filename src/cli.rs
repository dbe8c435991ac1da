//! Command-line parsing and the subcommands.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use econ_engine::cache::Store;
use econ_engine::exec::{self, RunOptions};
use econ_engine::graph::{Assignment, FsLoader, SnapshotLoader};
use econ_engine::session::{self, Loaded};
use econ_engine::{explain, sweep, NodeRegistry};

use crate::builtin;
use crate::progress::{summary_table, Progress};

#[derive(Parser)]
#[command(name = "econ", version, about = "ECON clothed-human reconstruction as a dataflow graph of cached nodes")]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Use the engine's toy nodes instead of the built-in ones (for the engine's tests).
    #[arg(long, hide = true, global = true)]
    toy_nodes: bool,
}

#[derive(Args, Clone)]
struct GraphArgs {
    /// Graph file (RON).
    graph: PathBuf,
    /// Override a param or a graph variable: `node.param=<RON value>` or `var=<value>`.
    #[arg(long = "set", value_name = "ASSIGNMENT")]
    set: Vec<String>,
}

#[derive(Args, Clone)]
struct CacheArg {
    /// Cache directory (default: $ECON_CACHE, else .econ/cache).
    #[arg(long)]
    cache: Option<PathBuf>,
}

#[derive(Subcommand)]
enum Command {
    /// Run a graph: compute what is not cached, export its outputs.
    Run {
        #[command(flatten)]
        graph: GraphArgs,
        #[command(flatten)]
        cache: CacheArg,
        /// Output directory (default: out/<graph name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Recompute this node even if cached (repeatable).
        #[arg(long)]
        force: Vec<String>,
        /// Run only this node and what it depends on.
        #[arg(long)]
        until: Option<String>,
        /// Nodes run at once and threads they share (default: number of cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// No progress output.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Validate a graph without running anything.
    Check {
        #[command(flatten)]
        graph: GraphArgs,
    },
    /// Say, without running, which nodes would run and why.
    Explain {
        #[command(flatten)]
        graph: GraphArgs,
        #[command(flatten)]
        cache: CacheArg,
        #[arg(long)]
        force: Vec<String>,
    },
    /// List node kinds with their ports and params (or show one kind).
    Nodes {
        kind: Option<String>,
        /// Print the Markdown catalogue (docs/nodes.md).
        #[arg(long)]
        markdown: bool,
    },
    /// Graph tools.
    Graph {
        #[command(subcommand)]
        command: GraphCommand,
    },
    /// Cache maintenance.
    Cache {
        #[command(subcommand)]
        command: CacheCommand,
        #[command(flatten)]
        cache: CacheArg,
    },
    /// Run a sweep of graph variants on the shared cache and tabulate their metrics.
    Sweep {
        /// Sweep file (RON).
        sweep: PathBuf,
        /// Output directory (default: out/sweeps/<sweep name>).
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        cache: CacheArg,
        #[arg(long)]
        jobs: Option<usize>,
        /// Print the variants without running them (with `--executor slurm`: print the job
        /// scripts without submitting them).
        #[arg(long)]
        dry_run: bool,
        #[arg(long, short)]
        quiet: bool,
        /// Where variants run: here, one after the other, or as a Slurm job array (docs/slurm.md).
        #[arg(long, value_enum, default_value_t = Executor::Local)]
        executor: Executor,
        /// Slurm partition of the array and collect jobs.
        #[arg(long)]
        partition: Option<String>,
        /// At most this many array tasks run at once (`--array=0-N%LIMIT`).
        #[arg(long)]
        array_limit: Option<usize>,
        /// Extra sbatch option for both jobs, e.g. `--sbatch-arg=--time=2:00:00` (repeatable).
        #[arg(long = "sbatch-arg", value_name = "OPTION", allow_hyphen_values = true)]
        sbatch_arg: Vec<String>,
        /// Variants one array task runs one after the other.
        #[arg(long, default_value_t = 1)]
        variants_per_task: usize,
        /// With `--executor slurm`: wait for the collect job and print the results.
        #[arg(long)]
        wait: bool,
        /// Resubmit to Slurm only the variants of sweep output DIR that have no row yet.
        #[arg(long, value_name = "DIR", conflicts_with = "status")]
        resume: Option<PathBuf>,
        /// Show the state of each variant of sweep output DIR (pending, running, done, failed).
        #[arg(long, value_name = "DIR")]
        status: Option<PathBuf>,
    },
    /// One Slurm array task of a sweep: runs the given variants and writes their rows.
    #[command(hide = true)]
    SweepTask {
        sweep: PathBuf,
        /// Comma-separated variant indices.
        #[arg(long, value_delimiter = ',', required = true)]
        variants: Vec<usize>,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        cache: CacheArg,
        #[arg(long)]
        jobs: Option<usize>,
    },
    /// The collect job of a Slurm sweep: writes results.csv/md from the rows.
    #[command(hide = true)]
    SweepCollect {
        sweep: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
}

/// Where the variants of a sweep run.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Executor {
    Local,
    Slurm,
}

#[derive(Subcommand)]
enum GraphCommand {
    /// Print the graph as Graphviz DOT.
    Dot {
        #[command(flatten)]
        graph: GraphArgs,
    },
}

#[derive(Subcommand)]
enum CacheCommand {
    /// Counts and sizes.
    Stats,
    /// Remove entries unused for longer than --max-age-days, then oldest first until the
    /// blobs fit in --max-size-mb; unreferenced blobs go too.
    Gc {
        #[arg(long)]
        max_age_days: Option<f64>,
        #[arg(long)]
        max_size_mb: Option<f64>,
    },
    /// Remove everything.
    Clear,
}

/// Exit codes: 0 ok, 1 a node failed, 2 invalid input (nothing was run).
pub fn main() -> i32 {
    let cli = Cli::parse();
    match dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            1
        }
    }
}

fn cache_dir(arg: &CacheArg) -> PathBuf {
    arg.cache
        .clone()
        .or_else(|| std::env::var_os("ECON_CACHE").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from(".econ/cache"))
}

fn default_jobs() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

fn assignments(args: &GraphArgs) -> Vec<Assignment> {
    args.set.iter().map(|s| Assignment { text: s.clone() }).collect()
}

/// Loads and validates; on failure prints every diagnostic and returns None (exit 2).
fn load(registry: &NodeRegistry, args: &GraphArgs) -> Result<Option<Loaded>> {
    let base = std::env::current_dir().context("cannot read the current directory")?;
    match session::load_plan(&args.graph, &assignments(args), &[], registry, &FsLoader, &base) {
        Ok(l) => Ok(Some(l)),
        Err(invalid) => {
            eprint!("{}", invalid.render());
            Ok(None)
        }
    }
}

/// Loads a sweep file; on failure prints the diagnostics and returns None (exit 2).
fn load_sweep(path: &Path) -> Option<sweep::Sweep> {
    let mut sources = econ_engine::source::SourceMap::new();
    match sweep::load(path, &FsLoader, &mut sources) {
        Ok(s) => Some(s),
        Err(d) => {
            eprint!("{}", econ_engine::source::render_all(&d, &sources));
            None
        }
    }
}

fn dispatch(cli: Cli) -> Result<i32> {
    let registry = if cli.toy_nodes { econ_engine::testing::registry() } else { builtin::registry() };
    let mut registry = registry.context("registering the built-in nodes")?;
    // The user's own SMPL-X file (licensed, never in graph files): fills the SMPL-X model
    // file param of every node that takes one, wherever a graph leaves it out.
    if !cli.toy_nodes
        && let Some(path) = std::env::var_os("ECON_SMPLX")
    {
        for (kind, param) in [
            ("body.smplx", "model_file"),
            ("body.from_params", "model_file"),
            ("body.fit", "smplx_model_file"),
            ("landmarks.from_body", "smplx_model_file"),
        ] {
            registry.set_param_default(kind, param, &path.to_string_lossy()).with_context(|| format!("ECON_SMPLX for {kind}"))?;
        }
    }
    // ONNX Runtime: `ORT_DYLIB_PATH` wins over the nodes' `onnxruntime` param (first load wins).
    if let Some(path) = std::env::var_os("ORT_DYLIB_PATH")
        && let Err(e) = econ_learned::init_onnxruntime(Path::new(&path))
    {
        eprintln!("warning: ORT_DYLIB_PATH: {e}");
    }
    match cli.command {
        Command::Run { graph, cache, out, force, until, jobs, quiet } => {
            let Some(loaded) = load(&registry, &graph)? else { return Ok(2) };
            let store = Store::open(&cache_dir(&cache))?;
            let opts = RunOptions {
                jobs: jobs.unwrap_or_else(default_jobs),
                force: force.into_iter().collect::<BTreeSet<_>>(),
                until,
                base_dir: std::env::current_dir()?,
            };
            let progress = Progress::new(quiet);
            let cancel = AtomicBool::new(false);
            let report = exec::run(&loaded.plan, &store, &registry, &opts, &progress, &cancel)?;
            let out_dir = out.unwrap_or_else(|| Path::new("out").join(&loaded.plan.name));
            let written = if report.failed() { Ok(Vec::new()) } else { exec::export_outputs(&loaded.plan, &report, &store, &registry, &out_dir) };
            std::fs::create_dir_all(&out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
            let json = serde_json::to_string_pretty(&report.to_json())?;
            let tmp = out_dir.join(".run.json.partial");
            std::fs::write(&tmp, json + "\n")?;
            std::fs::rename(&tmp, out_dir.join("run.json"))?;
            if !quiet {
                eprint!("{}", summary_table(&report));
            }
            for n in &report.nodes {
                if let Some(e) = &n.error
                    && n.status == exec::NodeStatus::Failed
                {
                    eprintln!("error: {e}");
                }
            }
            match written {
                Ok(paths) => {
                    for p in paths {
                        println!("{}", p.display());
                    }
                }
                Err(e) => bail!("exporting outputs: {e}"),
            }
            Ok(if report.failed() { 1 } else { 0 })
        }
        Command::Check { graph } => {
            let Some(loaded) = load(&registry, &graph)? else { return Ok(2) };
            println!("{}: {} nodes, {} outputs, ok", graph.graph.display(), loaded.plan.nodes.len(), loaded.plan.outputs.len());
            Ok(0)
        }
        Command::Explain { graph, cache, force } => {
            let Some(loaded) = load(&registry, &graph)? else { return Ok(2) };
            let store = Store::open(&cache_dir(&cache))?;
            let base = std::env::current_dir()?;
            for e in explain::explain(&loaded.plan, &store, &base, &force) {
                if e.will_run {
                    println!("run  {} ({})", e.id, e.kind);
                    for r in &e.reasons {
                        println!("       - {r}");
                    }
                } else {
                    println!("hit  {} ({})", e.id, e.kind);
                }
            }
            Ok(0)
        }
        Command::Nodes { kind, markdown } => {
            if markdown {
                print!("{}", builtin::catalogue_markdown(&registry));
                return Ok(0);
            }
            match kind {
                Some(k) => match registry.node(&k) {
                    Some(n) => print!("{}", builtin::describe(n.as_ref())),
                    None => {
                        let hint = econ_engine::source::nearest(&k, registry.kinds()).map(|n| format!(" (did you mean `{n}`?)")).unwrap_or_default();
                        eprintln!("error: unknown node kind `{k}`{hint}");
                        return Ok(2);
                    }
                },
                None => {
                    for n in registry.nodes() {
                        print!("{}", builtin::describe(n.as_ref()));
                        println!();
                    }
                }
            }
            Ok(0)
        }
        Command::Graph { command: GraphCommand::Dot { graph } } => {
            let Some(loaded) = load(&registry, &graph)? else { return Ok(2) };
            print!("{}", loaded.plan.to_dot());
            Ok(0)
        }
        Command::Cache { command, cache } => {
            let store = Store::open(&cache_dir(&cache))?;
            match command {
                CacheCommand::Stats => {
                    let s = store.stats();
                    println!("cache: {}", store.root().display());
                    println!("blobs: {} ({:.1} MB)", s.n_blobs, s.blob_bytes as f64 / 1e6);
                    println!("keys: {}", s.n_keys);
                    println!("run manifests: {}", s.n_manifests);
                }
                CacheCommand::Gc { max_age_days, max_size_mb } => {
                    let r = store.gc(
                        max_age_days.map(|d| Duration::from_secs_f64(d * 86400.0)),
                        max_size_mb.map(|m| (m * 1e6) as u64),
                    );
                    println!("removed {} keys and {} blobs ({:.1} MB)", r.removed_keys, r.removed_blobs, r.freed_bytes as f64 / 1e6);
                }
                CacheCommand::Clear => {
                    store.clear()?;
                    println!("cleared {}", store.root().display());
                }
            }
            Ok(0)
        }
        Command::SweepTask { sweep: path, variants, out, cache, jobs } => {
            let Some(sw) = load_sweep(&path) else { return Ok(2) };
            let store = Store::open(&cache_dir(&cache))?;
            crate::slurm::run_task(&sw, &variants, &registry, &store, jobs.unwrap_or_else(default_jobs), &out)
        }
        Command::SweepCollect { sweep: path, out } => {
            let Some(sw) = load_sweep(&path) else { return Ok(2) };
            crate::slurm::collect(&sw, &out)
        }
        Command::Sweep { sweep: path, out, cache, jobs, dry_run, quiet, executor, partition, array_limit, sbatch_arg, variants_per_task, wait, resume, status } => {
            let Some(sw) = load_sweep(&path) else { return Ok(2) };
            if let Some(dir) = &status {
                return crate::slurm::print_status(&sw, dir);
            }
            if executor == Executor::Slurm || resume.is_some() {
                let opts = crate::slurm::SlurmOptions { partition, array_limit, sbatch_args: sbatch_arg, variants_per_task, jobs, toy_nodes: cli.toy_nodes, dry_run, wait };
                if let Some(dir) = &resume {
                    let paths = crate::slurm::SweepPaths::new(&path, dir, &cache_dir(&cache))?;
                    return crate::slurm::resume(&sw, &opts, &paths);
                }
                let out_dir = out.unwrap_or_else(|| Path::new("out/sweeps").join(&sw.name));
                let paths = crate::slurm::SweepPaths::new(&path, &out_dir, &cache_dir(&cache))?;
                let all: Vec<usize> = sw.variants().iter().map(|v| v.index).collect();
                return crate::slurm::submit(&sw, &all, &opts, &paths);
            }
            let variants = sw.variants();
            if dry_run {
                for v in &variants {
                    let labels: Vec<String> = v.labels.iter().map(|(a, l)| format!("{a}={l}")).collect();
                    println!("{:>3}  {}  graph={} set=[{}]", v.index, labels.join(" "), v.graph.display(), v.assignments.iter().map(|a| a.text.as_str()).collect::<Vec<_>>().join(", "));
                }
                return Ok(0);
            }
            let store = Store::open(&cache_dir(&cache))?;
            let out_dir = out.unwrap_or_else(|| Path::new("out/sweeps").join(&sw.name));
            let opts = RunOptions { jobs: jobs.unwrap_or_else(default_jobs), base_dir: std::env::current_dir()?, ..RunOptions::default() };
            let progress = Progress::new(quiet);
            let cancel = AtomicBool::new(false);
            if !quiet {
                eprintln!("sweep {}: {} variants", sw.name, variants.len());
            }
            // Variants read the graph files through one snapshot: editing them mid-sweep changes nothing.
            let rows = session::run_sweep(&sw, &registry, &store, &SnapshotLoader::default(), &opts, &progress, &cancel, &out_dir)?;
            let n_failed = rows.iter().filter(|r| r.status != "ok").count();
            print!("{}", std::fs::read_to_string(out_dir.join("results.md"))?);
            eprintln!("{} variants, {} failed; results in {}", rows.len(), n_failed, out_dir.display());
            Ok(if n_failed > 0 { 1 } else { 0 })
        }
    }
}

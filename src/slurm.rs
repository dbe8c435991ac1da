//! The Slurm executor of `econ sweep`: writes and submits a job array (one task per chunk of
//! variants) plus a dependent collect job, runs one array task (`econ sweep-task`), collects
//! the rows into the results table (`econ sweep-collect`), resumes what is missing and reports
//! per-variant state from the rows and from Slurm (`sacct`, else `squeue --states=all`).
//!
//! Layout under the sweep's output directory DIR (which, like the cache, must be on a
//! filesystem every node sees):
//! - `variants/<i>/run.json`: the run record of variant `i` (written by `session::run_variant`).
//! - `variants/<i>/row.json`: its [`RowRecord`], written atomically when the variant ends.
//! - `slurm/submissions.json`: [`SubmissionLog`], every array/collect job submitted for DIR.
//! - `slurm/array-<n>.sbatch`, `slurm/collect-<n>.sbatch`: the scripts of submission `n`.
//! - `slurm/logs/`: task and collect logs; `slurm/collect-<jobid>.done` marks a finished collect.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use econ_engine::cache::Store;
use econ_engine::exec::{Quiet, RunOptions};
use econ_engine::graph::FsLoader;
use econ_engine::session;
use econ_engine::sweep::{self, ResultRow, Sweep};
use econ_engine::NodeRegistry;
use serde::{Deserialize, Serialize};

/// One variant's result as a task writes it to `variants/<i>/row.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RowRecord {
    pub variant: usize,
    /// (axis name, value label), to detect a sweep file edited after submission.
    pub labels: Vec<(String, String)>,
    pub status: String,
    pub secs: f64,
    pub nodes_ran: usize,
    pub values: BTreeMap<String, f64>,
    pub error: Option<String>,
    /// `SLURM_JOB_ID` of the task that wrote the row (absent when run outside Slurm).
    pub slurm_job: Option<String>,
}

impl RowRecord {
    pub fn from_row(row: &ResultRow, slurm_job: Option<String>) -> Self {
        RowRecord {
            variant: row.variant.index,
            labels: row.variant.labels.clone(),
            status: row.status.clone(),
            secs: row.secs,
            nodes_ran: row.n_ran,
            values: row.values.clone(),
            error: row.error.clone(),
            slurm_job,
        }
    }

    /// The results-table row, checked against the sweep's variant of the same index.
    pub fn into_row(self, sweep: &Sweep) -> Result<ResultRow> {
        let Some(variant) = sweep.variants().into_iter().nth(self.variant) else {
            bail!("row of variant {} but the sweep has fewer variants (was the sweep file edited after submission?)", self.variant);
        };
        if variant.labels != self.labels {
            bail!("row of variant {} has labels {:?} but the sweep file now says {:?} (was it edited after submission?)", self.variant, self.labels, variant.labels);
        }
        Ok(ResultRow { variant, status: self.status, secs: self.secs, n_ran: self.nodes_ran, values: self.values, error: self.error })
    }

    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
    }

    /// Writes the row atomically (temporary file in the same directory, then rename).
    pub fn write(&self, path: &Path) -> Result<()> {
        let dir = path.parent().context("row path has no directory")?;
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let tmp = dir.join(format!(".row.json.{}.partial", std::process::id()));
        std::fs::write(&tmp, serde_json::to_string_pretty(self)? + "\n").with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
    }
}

/// One `sbatch` of an array job and its collect job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Submission {
    pub array_job_id: String,
    pub collect_job_id: String,
    /// Array task id → the variants it runs.
    pub tasks: Vec<Vec<usize>>,
    pub submitted_unix_secs: u64,
}

/// Every submission made for one sweep output directory, oldest first.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SubmissionLog {
    /// Absolute path of the sweep file.
    pub sweep: PathBuf,
    pub submissions: Vec<Submission>,
}

impl SubmissionLog {
    fn path(out_dir: &Path) -> PathBuf {
        out_dir.join("slurm").join("submissions.json")
    }
    pub fn read(out_dir: &Path) -> Result<Option<Self>> {
        let path = Self::path(out_dir);
        if !path.is_file() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        Ok(Some(serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?))
    }
    fn write(&self, out_dir: &Path) -> Result<()> {
        let path = Self::path(out_dir);
        let tmp = path.with_extension("json.partial");
        std::fs::write(&tmp, serde_json::to_string_pretty(self)? + "\n")?;
        std::fs::rename(&tmp, &path).with_context(|| format!("writing {}", path.display()))
    }
    /// The Slurm job id (`<array>_<task>`) that last ran `variant`.
    pub fn job_of(&self, variant: usize) -> Option<(String, String)> {
        self.submissions.iter().rev().find_map(|s| {
            let task = s.tasks.iter().position(|t| t.contains(&variant))?;
            Some((s.array_job_id.clone(), format!("{}_{task}", s.array_job_id)))
        })
    }
}

/// How to submit.
#[derive(Debug, Clone, Default)]
pub struct SlurmOptions {
    pub partition: Option<String>,
    /// At most this many array tasks run at once (`--array=…%N`).
    pub array_limit: Option<usize>,
    /// Extra `sbatch` options, one per `#SBATCH` line (`--time=2:00:00`, `--account=x`, …).
    pub sbatch_args: Vec<String>,
    /// Variants run one after the other by one array task.
    pub variants_per_task: usize,
    /// Node threads per task; default `$SLURM_CPUS_PER_TASK`, else 1.
    pub jobs: Option<usize>,
    pub toy_nodes: bool,
    pub dry_run: bool,
    /// Block until the collect job has written the results, then print them.
    pub wait: bool,
}

/// Absolute paths the scripts use: every node must see the same ones.
#[derive(Debug, Clone)]
pub struct SweepPaths {
    pub sweep: PathBuf,
    pub out_dir: PathBuf,
    pub cache_dir: PathBuf,
    pub work_dir: PathBuf,
    pub exe: PathBuf,
}

impl SweepPaths {
    pub fn new(sweep: &Path, out_dir: &Path, cache_dir: &Path) -> Result<Self> {
        let work_dir = std::env::current_dir().context("cannot read the current directory")?;
        let abs = |p: &Path| if p.is_absolute() { p.to_path_buf() } else { work_dir.join(p) };
        let exe = std::env::current_exe().context("cannot find the econ executable")?;
        Ok(SweepPaths { sweep: abs(sweep), out_dir: abs(out_dir), cache_dir: abs(cache_dir), exe, work_dir })
    }
}

/// Quotes for bash (single quotes).
fn sh_quote(s: &str) -> String {
    if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "/._-=:,+@%".contains(c)) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

fn sh_path(p: &Path) -> String {
    sh_quote(&p.display().to_string())
}

fn common_sbatch_lines(sweep: &Sweep, opts: &SlurmOptions, paths: &SweepPaths) -> String {
    let mut s = format!("#SBATCH --chdir={}\n", sh_path(&paths.work_dir));
    if let Some(p) = &opts.partition {
        s += &format!("#SBATCH --partition={}\n", sh_quote(p));
    }
    for a in &opts.sbatch_args {
        s += &format!("#SBATCH {a}\n");
    }
    let _ = sweep;
    s
}

/// The array job script running `tasks` (task id → variants).
pub fn array_script(sweep: &Sweep, tasks: &[Vec<usize>], opts: &SlurmOptions, paths: &SweepPaths) -> String {
    let mut s = String::from("#!/bin/bash\n");
    s += &format!("#SBATCH --job-name={}\n", sh_quote(&format!("econ-{}", sweep.name)));
    let limit = opts.array_limit.map(|n| format!("%{n}")).unwrap_or_default();
    s += &format!("#SBATCH --array=0-{}{limit}\n", tasks.len().saturating_sub(1));
    s += &format!("#SBATCH --output={}\n", sh_path(&paths.out_dir.join("slurm/logs/task-%A_%a.out")));
    s += &common_sbatch_lines(sweep, opts, paths);
    s += &format!("# econ sweep {}: {} variants in {} tasks\n", sweep.name, tasks.iter().map(Vec::len).sum::<usize>(), tasks.len());
    s += "set -eu\ncase \"$SLURM_ARRAY_TASK_ID\" in\n";
    for (t, vs) in tasks.iter().enumerate() {
        s += &format!("  {t}) variants={} ;;\n", vs.iter().map(usize::to_string).collect::<Vec<_>>().join(","));
    }
    s += "  *) echo \"econ: unknown array task $SLURM_ARRAY_TASK_ID\" >&2; exit 2 ;;\nesac\n";
    let toy = if opts.toy_nodes { " --toy-nodes" } else { "" };
    let jobs = opts.jobs.map_or("\"${SLURM_CPUS_PER_TASK:-1}\"".to_string(), |j| j.to_string());
    s += &format!(
        "exec {}{toy} sweep-task {} --variants \"$variants\" --out {} --cache {} --jobs {jobs}\n",
        sh_path(&paths.exe),
        sh_path(&paths.sweep),
        sh_path(&paths.out_dir),
        sh_path(&paths.cache_dir)
    );
    s
}

/// The collect job script (submitted with `--dependency=afterany:<array job>`).
pub fn collect_script(sweep: &Sweep, opts: &SlurmOptions, paths: &SweepPaths) -> String {
    let mut s = String::from("#!/bin/bash\n");
    s += &format!("#SBATCH --job-name={}\n", sh_quote(&format!("econ-{}-collect", sweep.name)));
    s += "#SBATCH --ntasks=1\n#SBATCH --cpus-per-task=1\n";
    s += &format!("#SBATCH --output={}\n", sh_path(&paths.out_dir.join("slurm/logs/collect-%j.out")));
    s += &common_sbatch_lines(sweep, opts, paths);
    s += "# submitted with --dependency=afterany:<array job id>: runs when every task has ended\n";
    let toy = if opts.toy_nodes { " --toy-nodes" } else { "" };
    s += &format!("{}{toy} sweep-collect {} --out {}\n", sh_path(&paths.exe), sh_path(&paths.sweep), sh_path(&paths.out_dir));
    s += "code=$?\n";
    s += &format!("echo \"$code\" > {}/collect-\"$SLURM_JOB_ID\".done\n", sh_path(&paths.out_dir.join("slurm")));
    s += "exit \"$code\"\n";
    s
}

/// Where a path lives, from `/proc/mounts`: (mount point, filesystem type, mount options).
fn mount_of(path: &Path) -> Option<(PathBuf, String, String)> {
    let mounts = std::fs::read_to_string("/proc/mounts").ok()?;
    let mut best: Option<(PathBuf, String, String)> = None;
    for line in mounts.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() < 4 {
            continue;
        }
        let point = PathBuf::from(f[1].replace("\\040", " "));
        if path.starts_with(&point) && best.as_ref().is_none_or(|(b, _, _)| point.as_os_str().len() >= b.as_os_str().len()) {
            best = Some((point, f[2].to_string(), f[3].to_string()));
        }
    }
    best
}

/// Filesystems every node of a cluster typically mounts, on which flock and rename hold
/// across machines (see docs/slurm.md).
const SHARED_FILESYSTEMS: &[&str] = &["nfs", "nfs4", "lustre", "gpfs", "beegfs", "cephfs", "ceph", "fuse.glusterfs", "glusterfs", "wekafs", "panfs", "fuse.juicefs", "cifs", "smb3"];
/// Filesystems that live in one machine's memory.
const MEMORY_FILESYSTEMS: &[&str] = &["tmpfs", "ramfs", "devtmpfs"];

/// Number of nodes Slurm knows, if `sinfo` answers.
fn n_cluster_nodes() -> Option<usize> {
    let out = Command::new("sinfo").args(["-h", "-N", "-o", "%N"]).output().ok()?;
    if !out.status.success() {
        return None;
    }
    let mut names: Vec<String> = String::from_utf8_lossy(&out.stdout).lines().map(|l| l.trim().to_string()).filter(|l| !l.is_empty()).collect();
    names.sort();
    names.dedup();
    Some(names.len())
}

/// Whether `dir` can hold a cache (or outputs) shared by all tasks: `Err` when it cannot,
/// `Ok(warnings)` otherwise.
pub fn check_shared_dir(dir: &Path, what: &str, n_nodes: Option<usize>) -> Result<Vec<String>, String> {
    let canonical = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
    let Some((point, fstype, options)) = mount_of(&canonical) else {
        return Ok(vec![format!("cannot tell which filesystem holds the {what} {} (no /proc/mounts); make sure every node sees it", canonical.display())]);
    };
    let at = format!("the {what} {} is on {fstype} (mounted at {})", canonical.display(), point.display());
    if MEMORY_FILESYSTEMS.contains(&fstype.as_str()) {
        return Err(format!("{at}, which lives in one machine's memory: tasks on other nodes (or after a reboot) cannot see it; put it on a shared filesystem (NFS, Lustre, GPFS, BeeGFS, CephFS)"));
    }
    if fstype.starts_with("nfs") {
        let opts: Vec<&str> = options.split(',').collect();
        if opts.contains(&"nolock") || opts.iter().any(|o| *o == "local_lock=all" || *o == "local_lock=flock") {
            return Err(format!("{at} with `{options}`: its file locks are local to each machine, so tasks on different nodes could compute the same key at once; remount without nolock/local_lock, or use NFSv4"));
        }
        if fstype == "nfs" && !opts.iter().any(|o| o.starts_with("vers=4") || o.starts_with("nfsvers=4")) {
            return Ok(vec![format!("{at} (NFSv3): per-key locks need lockd/statd running on every node")]);
        }
        return Ok(vec![]);
    }
    if SHARED_FILESYSTEMS.contains(&fstype.as_str()) {
        return Ok(vec![]);
    }
    match n_nodes {
        Some(1) => Ok(vec![]),
        Some(n) => Err(format!("{at}, a machine-local filesystem, but the cluster has {n} nodes: tasks elsewhere would not see it; put it on a shared filesystem (NFS, Lustre, GPFS, BeeGFS, CephFS)")),
        None => Ok(vec![format!("{at}, which looks machine-local; make sure every node sees it")]),
    }
}

fn chunks(variants: &[usize], per_task: usize) -> Vec<Vec<usize>> {
    variants.chunks(per_task.max(1)).map(<[usize]>::to_vec).collect()
}

fn sbatch(args: &[String], script: &Path) -> Result<String> {
    let out = Command::new("sbatch")
        .arg("--parsable")
        .args(args)
        .arg(script)
        .output()
        .context("cannot run `sbatch` (is Slurm installed and on PATH?)")?;
    if !out.status.success() {
        bail!("sbatch {} failed: {}", script.display(), String::from_utf8_lossy(&out.stderr).trim());
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let id = text.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        bail!("sbatch printed `{}` instead of a job id", text.trim());
    }
    Ok(id)
}

/// Writes the scripts for `variants` and submits them (or prints them with `dry_run`).
pub fn submit(sweep: &Sweep, variants: &[usize], opts: &SlurmOptions, paths: &SweepPaths) -> Result<i32> {
    if variants.is_empty() {
        eprintln!("nothing to submit: every variant of {} has a row", sweep.name);
        return Ok(0);
    }
    if !opts.dry_run {
        std::fs::create_dir_all(paths.out_dir.join("slurm/logs")).with_context(|| format!("creating {}", paths.out_dir.display()))?;
        std::fs::create_dir_all(&paths.cache_dir).with_context(|| format!("creating {}", paths.cache_dir.display()))?;
    }
    let n_nodes = n_cluster_nodes();
    for (dir, what) in [(&paths.cache_dir, "cache"), (&paths.out_dir, "output directory"), (&paths.exe, "econ executable")] {
        match check_shared_dir(dir, what, n_nodes) {
            Ok(warnings) => warnings.iter().for_each(|w| eprintln!("warning: {w}")),
            Err(e) if opts.dry_run => eprintln!("error (dry run, not submitting anyway): {e}"),
            Err(e) => bail!("{e}"),
        }
    }
    let tasks = chunks(variants, opts.variants_per_task);
    let array = array_script(sweep, &tasks, opts, paths);
    let collect = collect_script(sweep, opts, paths);
    if opts.dry_run {
        println!("# ---- array job: sbatch --parsable array.sbatch");
        print!("{array}");
        println!("# ---- collect job: sbatch --parsable --dependency=afterany:<array job id> collect.sbatch");
        print!("{collect}");
        return Ok(0);
    }
    let mut log = SubmissionLog::read(&paths.out_dir)?.unwrap_or_default();
    log.sweep = paths.sweep.clone();
    let n = log.submissions.len();
    let slurm_dir = paths.out_dir.join("slurm");
    let array_path = slurm_dir.join(format!("array-{n}.sbatch"));
    let collect_path = slurm_dir.join(format!("collect-{n}.sbatch"));
    std::fs::write(&array_path, &array)?;
    std::fs::write(&collect_path, &collect)?;
    let array_job_id = sbatch(&[], &array_path)?;
    let collect_job_id = sbatch(&[format!("--dependency=afterany:{array_job_id}")], &collect_path)?;
    let submitted_unix_secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    log.submissions.push(Submission { array_job_id: array_job_id.clone(), collect_job_id: collect_job_id.clone(), tasks: tasks.clone(), submitted_unix_secs });
    log.write(&paths.out_dir)?;
    eprintln!(
        "sweep {}: {} variants in {} array tasks, job {array_job_id}; collect job {collect_job_id} writes {}",
        sweep.name,
        variants.len(),
        tasks.len(),
        paths.out_dir.join("results.csv").display()
    );
    if !opts.wait {
        println!("{array_job_id}");
        return Ok(0);
    }
    wait_for_collect(&collect_job_id, &paths.out_dir)?;
    let results = std::fs::read_to_string(paths.out_dir.join("results.md")).context("the collect job wrote no results.md")?;
    print!("{results}");
    let rows = collect_rows(sweep, &paths.out_dir)?;
    let n_failed = rows.iter().filter(|r| r.status != "ok").count();
    eprintln!("{} variants, {} failed; results in {}", rows.len(), n_failed, paths.out_dir.display());
    Ok(if n_failed > 0 { 1 } else { 0 })
}

/// Blocks until the collect job wrote its marker, or Slurm says it ended without one.
fn wait_for_collect(collect_job_id: &str, out_dir: &Path) -> Result<()> {
    let marker = out_dir.join("slurm").join(format!("collect-{collect_job_id}.done"));
    let mut delay = Duration::from_millis(200);
    let mut gone_since: Option<Instant> = None;
    loop {
        if marker.is_file() {
            return Ok(());
        }
        let states = job_states(collect_job_id);
        match states.get(collect_job_id).map(|s| classify(s)) {
            Some(SlurmState::Pending | SlurmState::Running) => gone_since = None,
            Some(SlurmState::Ended(state)) if state != "COMPLETED" => bail!("collect job {collect_job_id} ended {state}; see {}", out_dir.join("slurm/logs").display()),
            // Completed (marker may still be in flight on a shared filesystem) or unknown.
            _ => {
                let since = *gone_since.get_or_insert_with(Instant::now);
                if since.elapsed() > Duration::from_secs(60) {
                    bail!("collect job {collect_job_id} is no longer known to Slurm and wrote no {}", marker.display());
                }
            }
        }
        std::thread::sleep(delay);
        delay = (delay * 2).min(Duration::from_secs(2));
    }
}

/// What Slurm says about a job or array task.
#[derive(Debug, Clone, PartialEq)]
pub enum SlurmState {
    Pending,
    Running,
    /// A terminal state: COMPLETED, FAILED, TIMEOUT, CANCELLED, OUT_OF_MEMORY, NODE_FAIL, …
    Ended(String),
}

pub fn classify(state: &str) -> SlurmState {
    // sacct prints e.g. "CANCELLED by 0".
    let s = state.split_whitespace().next().unwrap_or("").trim_end_matches('+');
    match s {
        "PENDING" | "CONFIGURING" | "REQUEUED" | "REQUEUE_HOLD" | "REQUEUE_FED" | "RESIZING" | "SUSPENDED" | "STOPPED" => SlurmState::Pending,
        "RUNNING" | "COMPLETING" | "SIGNALING" | "STAGE_OUT" => SlurmState::Running,
        other => SlurmState::Ended(other.to_string()),
    }
}

/// Expands Slurm job ids as printed by sacct/squeue: `12_3` → [`12_3`], `12_[0-2,5%2]` →
/// `12_0`, `12_1`, `12_2`, `12_5`; a plain id stays as it is.
pub fn expand_job_ids(id: &str) -> Vec<String> {
    let Some((base, rest)) = id.split_once("_[") else { return vec![id.to_string()] };
    let inner = rest.trim_end_matches(']');
    let inner = inner.split('%').next().unwrap_or("");
    let mut out = Vec::new();
    for part in inner.split(',') {
        match part.split_once('-') {
            Some((a, b)) => {
                if let (Ok(a), Ok(b)) = (a.parse::<usize>(), b.parse::<usize>()) {
                    out.extend((a..=b).map(|t| format!("{base}_{t}")));
                }
            }
            None => {
                if part.parse::<usize>().is_ok() {
                    out.push(format!("{base}_{part}"));
                }
            }
        }
    }
    out
}

/// Parses `JobID|State` lines into job id → state (array ranges expanded).
pub fn parse_job_states(text: &str) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    for line in text.lines() {
        let Some((id, state)) = line.trim().split_once('|') else { continue };
        if id.contains('.') {
            continue; // job steps (`12_3.batch`)
        }
        for id in expand_job_ids(id.trim()) {
            out.insert(id, state.trim().to_string());
        }
    }
    out
}

/// States of a job (and of its array tasks): from `sacct` when accounting works, else from
/// `squeue --states=all` (which keeps finished jobs for `MinJobAge`). Empty when neither answers.
pub fn job_states(job_id: &str) -> BTreeMap<String, String> {
    let sacct = Command::new("sacct").args(["-n", "-P", "-X", "-o", "JobID,State", "-j", job_id]).output();
    let mut states = BTreeMap::new();
    if let Ok(out) = sacct
        && out.status.success()
    {
        states = parse_job_states(&String::from_utf8_lossy(&out.stdout));
    }
    if states.is_empty()
        && let Ok(out) = Command::new("squeue").args(["-h", "-r", "--states=all", "-o", "%i|%T", "-j", job_id]).output()
        && out.status.success()
    {
        states = parse_job_states(&String::from_utf8_lossy(&out.stdout));
    }
    states
}

/// `econ sweep-task`: runs `variants` one after the other and writes each row.
pub fn run_task(sweep: &Sweep, variants: &[usize], registry: &NodeRegistry, store: &Store, jobs: usize, out_dir: &Path) -> Result<i32> {
    let all = sweep.variants();
    let opts = RunOptions { jobs, base_dir: std::env::current_dir()?, ..RunOptions::default() };
    let slurm_job = match (std::env::var("SLURM_ARRAY_JOB_ID"), std::env::var("SLURM_ARRAY_TASK_ID")) {
        (Ok(a), Ok(t)) => Some(format!("{a}_{t}")),
        _ => std::env::var("SLURM_JOB_ID").ok(),
    };
    let cancel = AtomicBool::new(false);
    let mut n_failed = 0;
    for &i in variants {
        let Some(v) = all.get(i) else { bail!("the sweep has {} variants, there is no variant {i}", all.len()) };
        let dir = out_dir.join("variants").join(i.to_string());
        let row = session::run_variant(sweep, v, registry, store, &FsLoader, &opts, &Quiet, &cancel, Some(&dir));
        eprintln!("variant {i}: {}{}", row.status, row.error.as_deref().map(|e| format!(": {}", e.lines().next().unwrap_or(""))).unwrap_or_default());
        if row.status != "ok" {
            n_failed += 1;
        }
        RowRecord::from_row(&row, slurm_job.clone()).write(&dir.join("row.json"))?;
    }
    Ok(if n_failed > 0 { 1 } else { 0 })
}

/// The rows of every variant: the written ones, and for a variant without one a row whose
/// status is what Slurm says its task ended as (`timeout`, `failed`, `cancelled`, …), else
/// `missing`.
pub fn collect_rows(sweep: &Sweep, out_dir: &Path) -> Result<Vec<ResultRow>> {
    let log = SubmissionLog::read(out_dir)?.unwrap_or_default();
    let mut states: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
    let mut rows = Vec::new();
    for v in sweep.variants() {
        let path = out_dir.join("variants").join(v.index.to_string()).join("row.json");
        if path.is_file() {
            rows.push(RowRecord::read(&path)?.into_row(sweep)?);
            continue;
        }
        let (status, error) = match log.job_of(v.index) {
            Some((array, task)) => {
                let s = states.entry(array.clone()).or_insert_with(|| job_states(&array));
                match s.get(&task).map(|s| classify(s)) {
                    Some(SlurmState::Ended(state)) => (state.to_lowercase(), format!("Slurm task {task} ended {state} without writing a row; log: {}", out_dir.join(format!("slurm/logs/task-{task}.out")).display())),
                    Some(SlurmState::Pending) => ("pending".to_string(), format!("Slurm task {task} has not started")),
                    Some(SlurmState::Running) => ("running".to_string(), format!("Slurm task {task} is still running")),
                    None => ("missing".to_string(), format!("Slurm task {task} wrote no row (Slurm no longer knows it); log: {}", out_dir.join(format!("slurm/logs/task-{task}.out")).display())),
                }
            }
            None => ("missing".to_string(), "never submitted".to_string()),
        };
        rows.push(ResultRow { variant: v, status, secs: 0.0, n_ran: 0, values: BTreeMap::new(), error: Some(error) });
    }
    Ok(rows)
}

/// `econ sweep-collect`: writes `results.csv`/`results.md` from the rows.
pub fn collect(sweep: &Sweep, out_dir: &Path) -> Result<i32> {
    let rows = collect_rows(sweep, out_dir)?;
    sweep::write_results(sweep, &rows, out_dir).with_context(|| format!("writing results into {}", out_dir.display()))?;
    let n_failed = rows.iter().filter(|r| r.status != "ok").count();
    eprintln!("{} variants, {} not ok; results in {}", rows.len(), n_failed, out_dir.display());
    Ok(0)
}

/// `econ sweep --resume DIR`: resubmits the variants without a row whose task is not still
/// pending or running.
pub fn resume(sweep: &Sweep, opts: &SlurmOptions, paths: &SweepPaths) -> Result<i32> {
    let rows = collect_rows(sweep, &paths.out_dir)?;
    let todo: Vec<usize> = rows
        .iter()
        .filter(|r| !row_written(&paths.out_dir, r.variant.index) && r.status != "pending" && r.status != "running")
        .map(|r| r.variant.index)
        .collect();
    let in_flight = rows.iter().filter(|r| r.status == "pending" || r.status == "running").count();
    if in_flight > 0 {
        eprintln!("{in_flight} variants are still pending or running; not resubmitting them");
    }
    submit(sweep, &todo, opts, paths)
}

fn row_written(out_dir: &Path, variant: usize) -> bool {
    out_dir.join("variants").join(variant.to_string()).join("row.json").is_file()
}

/// Per-variant state for `econ sweep --status DIR`.
#[derive(Debug, Clone, PartialEq)]
pub struct VariantState {
    pub variant: usize,
    pub labels: Vec<(String, String)>,
    /// `pending`, `running`, `done` or `failed`.
    pub state: String,
    /// Row status or Slurm state, and the job.
    pub detail: String,
}

pub fn variant_states(sweep: &Sweep, out_dir: &Path) -> Result<Vec<VariantState>> {
    let log = SubmissionLog::read(out_dir)?.unwrap_or_default();
    Ok(collect_rows(sweep, out_dir)?
        .into_iter()
        .map(|r| {
            let job = log.job_of(r.variant.index).map(|(_, t)| t).unwrap_or_else(|| "-".into());
            let written = row_written(out_dir, r.variant.index);
            let state = match r.status.as_str() {
                "ok" if written => "done",
                "pending" if !written => "pending",
                "running" if !written => "running",
                "missing" if !written && job == "-" => "pending",
                _ => "failed",
            };
            let detail = match (&r.error, written) {
                (Some(e), _) => format!("{}: {}", r.status, e.lines().next().unwrap_or("")),
                (None, _) => r.status.clone(),
            };
            VariantState { variant: r.variant.index, labels: r.variant.labels, state: state.to_string(), detail: format!("job {job}; {detail}") }
        })
        .collect())
}

/// Prints the `--status` table; exit 0 when every variant is done.
pub fn print_status(sweep: &Sweep, out_dir: &Path) -> Result<i32> {
    let states = variant_states(sweep, out_dir)?;
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for s in &states {
        let labels: Vec<String> = s.labels.iter().map(|(a, l)| format!("{a}={l}")).collect();
        println!("{:>4}  {:<8} {}  ({})", s.variant, s.state, labels.join(" "), s.detail);
        *counts.entry(s.state.as_str()).or_default() += 1;
    }
    let summary: Vec<String> = counts.iter().map(|(k, n)| format!("{n} {k}")).collect();
    println!("{}: {}", sweep.name, summary.join(", "));
    Ok(if states.iter().all(|s| s.state == "done") { 0 } else { 1 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_ranges_in_job_ids_expand_to_one_id_per_task() {
        assert_eq!(expand_job_ids("12_[0-2,5%2]"), ["12_0", "12_1", "12_2", "12_5"]);
        assert_eq!(expand_job_ids("12_3"), ["12_3"]);
        let states = parse_job_states("12_[1-2]|PENDING\n12_0|RUNNING\n12_0.batch|RUNNING\n13|CANCELLED by 0\n");
        assert_eq!(states.get("12_2").map(String::as_str), Some("PENDING"));
        assert_eq!(states.len(), 4);
        assert_eq!(classify(&states["13"]), SlurmState::Ended("CANCELLED".into()));
        assert_eq!(classify("TIMEOUT"), SlurmState::Ended("TIMEOUT".into()));
    }

    #[test]
    fn a_cache_in_memory_is_refused_and_a_local_disk_is_fine_on_one_node() {
        if let Some((_, fstype, _)) = mount_of(Path::new("/dev/shm"))
            && fstype == "tmpfs"
        {
            assert!(check_shared_dir(Path::new("/dev/shm"), "cache", Some(1)).unwrap_err().contains("one machine's memory"));
        }
        if let Some((_, fstype, _)) = mount_of(Path::new("/"))
            && ["ext4", "xfs", "btrfs"].contains(&fstype.as_str())
        {
            assert_eq!(check_shared_dir(Path::new("/"), "cache", Some(1)), Ok(vec![]));
            assert!(check_shared_dir(Path::new("/"), "cache", Some(3)).unwrap_err().contains("3 nodes"));
        }
    }

    #[test]
    fn quoting_keeps_plain_paths_and_escapes_quotes() {
        assert_eq!(sh_quote("/a/b-c.ron"), "/a/b-c.ron");
        assert_eq!(sh_quote("it's here"), r"'it'\''s here'");
    }
}

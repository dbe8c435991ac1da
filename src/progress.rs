//! Progress display: indicatif bars on a terminal, plain lines otherwise, and the summary
//! table printed at the end of a run.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::Duration;

use econ_engine::exec::{NodeReport, NodeStatus, RunObserver, RunReport};
use econ_engine::ProgressSink;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

/// Reports node progress on stderr.
pub struct Progress {
    bars: Option<(MultiProgress, Mutex<BTreeMap<String, ProgressBar>>)>,
    quiet: bool,
}

impl Progress {
    pub fn new(quiet: bool) -> Self {
        let bars = (!quiet && std::io::stderr().is_terminal()).then(|| (MultiProgress::new(), Mutex::new(BTreeMap::new())));
        Progress { bars, quiet }
    }
}

impl ProgressSink for Progress {
    fn progress(&self, node_id: &str, fraction: f32, message: &str) {
        if let Some((_, bars)) = &self.bars
            && let Some(bar) = bars.lock().unwrap().get(node_id)
        {
            bar.set_position((fraction.clamp(0.0, 1.0) * 1000.0) as u64);
            bar.set_message(message.to_string());
        }
    }
    fn warn(&self, node_id: &str, message: &str) {
        match &self.bars {
            Some((multi, _)) => {
                let _ = multi.println(format!("warning: [{node_id}] {message}"));
            }
            None => eprintln!("warning: [{node_id}] {message}"),
        }
    }
}

impl RunObserver for Progress {
    fn node_started(&self, id: &str, kind: &str) {
        if self.quiet {
            return;
        }
        match &self.bars {
            Some((multi, bars)) => {
                let bar = multi.add(ProgressBar::new(1000));
                bar.set_style(
                    ProgressStyle::with_template("{prefix:>24} {bar:30} {elapsed:>4} {msg}").unwrap_or_else(|_| ProgressStyle::default_bar()),
                );
                bar.set_prefix(format!("{id} ({kind})"));
                bar.enable_steady_tick(Duration::from_millis(200));
                bars.lock().unwrap().insert(id.to_string(), bar);
            }
            None => eprintln!("[{id}] running ({kind})"),
        }
    }
    fn node_finished(&self, r: &NodeReport) {
        if self.quiet {
            return;
        }
        let line = match r.status {
            NodeStatus::Ran => format!("[{}] ran in {:.2} s", r.id, r.secs),
            NodeStatus::Hit => return,
            NodeStatus::Failed => format!("[{}] FAILED: {}", r.id, r.error.as_deref().unwrap_or("")),
            NodeStatus::Skipped => format!("[{}] skipped: {}", r.id, r.error.as_deref().unwrap_or("an input failed")),
            NodeStatus::NotNeeded => return,
        };
        match &self.bars {
            Some((multi, bars)) => {
                if let Some(bar) = bars.lock().unwrap().remove(&r.id) {
                    bar.finish_and_clear();
                    multi.remove(&bar);
                }
                let _ = multi.println(line);
            }
            None => eprintln!("{line}"),
        }
    }
}

/// The table printed after a run: node, kind, status, seconds.
pub fn summary_table(report: &RunReport) -> String {
    let w_id = report.nodes.iter().map(|n| n.id.len()).max().unwrap_or(4).max(4);
    let w_kind = report.nodes.iter().map(|n| n.kind.len()).max().unwrap_or(4).max(4);
    let mut s = format!("{:w_id$}  {:w_kind$}  {:10}  {:>8}\n", "node", "kind", "status", "secs");
    for n in &report.nodes {
        s += &format!("{:w_id$}  {:w_kind$}  {:10}  {:>8.3}\n", n.id, n.kind, n.status.as_str(), n.secs);
    }
    s += &format!("total {:.3} s, engine overhead {:.3} s\n", report.secs, report.engine_overhead_secs);
    s
}

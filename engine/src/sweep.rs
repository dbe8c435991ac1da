//! Sweeps: a base graph and axes of variations, expanded into a grid of variants that run on
//! one shared cache (so a common prefix is computed once), with a results table.
//!
//! ```text
//! (
//!     graph: "../econ_ex.ron",                      // relative to the sweep file
//!     axes: [
//!         (name: "k", param: "dbini.k", values: [2, 4]),   // each value is a `--set`
//!         (name: "method", values: [
//!             (label: "dbini"),
//!             (label: "bini", graph: "../econ_ex_bini.ron"),  // another graph file
//!             (label: "bini2", kinds: { "dbini": "bini" }, set: ["dbini.k=2"]),
//!         ]),
//!     ],
//!     collect: ["metrics"],                          // graph outputs whose scalars become columns
//! )
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::graph::{Assignment, KindSwap, SourceLoader};
use crate::source::{nearest, Diagnostic, SourceMap};
use crate::syntax::{self, Value, ValueKind};

/// One point of an axis.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisValue {
    pub label: String,
    pub graph: Option<PathBuf>,
    pub set: Vec<String>,
    pub kinds: Vec<(String, String)>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    pub name: String,
    pub values: Vec<AxisValue>,
}

/// A parsed sweep file.
#[derive(Debug, Clone)]
pub struct Sweep {
    pub name: String,
    pub graph: PathBuf,
    pub axes: Vec<Axis>,
    pub collect: Vec<String>,
}

/// One cell of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    pub index: usize,
    /// (axis name, value label)
    pub labels: Vec<(String, String)>,
    pub graph: PathBuf,
    pub assignments: Vec<Assignment>,
    pub swaps: Vec<KindSwap>,
}

impl PartialEq for Assignment {
    fn eq(&self, o: &Self) -> bool {
        self.text == o.text
    }
}
impl PartialEq for KindSwap {
    fn eq(&self, o: &Self) -> bool {
        self.node == o.node && self.kind == o.kind
    }
}

impl Sweep {
    /// The cartesian product of the axes, first axis slowest.
    pub fn variants(&self) -> Vec<Variant> {
        let mut out = vec![Variant { index: 0, labels: vec![], graph: self.graph.clone(), assignments: vec![], swaps: vec![] }];
        for axis in &self.axes {
            let mut next = Vec::new();
            for v in &out {
                for value in &axis.values {
                    let mut w = v.clone();
                    w.labels.push((axis.name.clone(), value.label.clone()));
                    if let Some(g) = &value.graph {
                        w.graph = g.clone();
                    }
                    w.assignments.extend(value.set.iter().map(|s| Assignment { text: s.clone() }));
                    w.swaps.extend(value.kinds.iter().map(|(node, kind)| KindSwap { node: node.clone(), kind: kind.clone() }));
                    next.push(w);
                }
            }
            out = next;
        }
        for (i, v) in out.iter_mut().enumerate() {
            v.index = i;
        }
        out
    }
}

/// Parses a sweep file; paths inside resolve against its directory.
pub fn load(path: &Path, loader: &dyn SourceLoader, sources: &mut SourceMap) -> Result<Sweep, Vec<Diagnostic>> {
    let text = loader.load(path).map_err(|e| vec![Diagnostic::new(format!("cannot read sweep file {}: {e}", path.display()), None)])?;
    let file = sources.add(path.display().to_string(), text.clone());
    let root = syntax::parse(file, &text).map_err(|d| vec![d])?;
    let dir = path.parent().unwrap_or(Path::new(""));
    let mut diags = Vec::new();
    let Some(fields) = root.fields() else {
        return Err(vec![Diagnostic::at(root.span, "a sweep file is a struct `( graph: \"..\", axes: [..], collect: [..] )`")]);
    };
    let mut graph = None;
    let mut axes = Vec::new();
    let mut collect = Vec::new();
    for f in fields {
        match f.name.as_str() {
            "graph" => match f.value.as_str() {
                Some(g) => graph = Some(dir.join(g)),
                None => diags.push(Diagnostic::at(f.value.span, "`graph` is a path string")),
            },
            "axes" => match &f.value.kind {
                ValueKind::List(items) => {
                    for item in items {
                        if let Some(a) = parse_axis(item, dir, &mut diags) {
                            axes.push(a);
                        }
                    }
                }
                _ => diags.push(Diagnostic::at(f.value.span, "`axes` is a list")),
            },
            "collect" => match &f.value.kind {
                ValueKind::List(items) => {
                    for item in items {
                        match item.as_str() {
                            Some(s) => collect.push(s.to_string()),
                            None => diags.push(Diagnostic::at(item.span, "`collect` lists output names")),
                        }
                    }
                }
                _ => diags.push(Diagnostic::at(f.value.span, "`collect` is a list of output names")),
            },
            other => {
                let mut d = Diagnostic::at(f.name_span, format!("unknown sweep field `{other}`"));
                if let Some(n) = nearest(other, ["graph", "axes", "collect"]) {
                    d = d.with_help(format!("did you mean `{n}`?"));
                }
                diags.push(d);
            }
        }
    }
    let Some(graph) = graph else {
        diags.push(Diagnostic::at(root.span, "the sweep has no `graph`"));
        return Err(diags);
    };
    if !diags.is_empty() {
        return Err(diags);
    }
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "sweep".into());
    Ok(Sweep { name, graph, axes, collect })
}

fn parse_axis(v: &Value, dir: &Path, diags: &mut Vec<Diagnostic>) -> Option<Axis> {
    let Some(fields) = v.fields() else {
        diags.push(Diagnostic::at(v.span, "an axis is `(name: \"..\", values: [..])` or `(name: \"..\", param: \"node.param\", values: [..])`"));
        return None;
    };
    let get = |n: &str| fields.iter().find(|f| f.name == n);
    for f in fields {
        if !["name", "param", "values"].contains(&f.name.as_str()) {
            diags.push(Diagnostic::at(f.name_span, format!("unknown axis field `{}`", f.name)).with_help("axis fields: name, param, values"));
        }
    }
    let name = get("name").and_then(|f| f.value.as_str()).map(str::to_string);
    let Some(name) = name else {
        diags.push(Diagnostic::at(v.span, "the axis has no `name: \"..\"`"));
        return None;
    };
    let param = get("param").and_then(|f| f.value.as_str());
    let Some(ValueKind::List(items)) = get("values").map(|f| &f.value.kind) else {
        diags.push(Diagnostic::at(v.span, format!("axis `{name}` has no `values: [..]`")));
        return None;
    };
    let mut values = Vec::new();
    for item in items {
        if let Some(param) = param {
            let text = item.to_ron();
            let label = item.as_str().map(str::to_string).unwrap_or_else(|| text.clone());
            values.push(AxisValue { label, graph: None, set: vec![format!("{param}={text}")], kinds: vec![] });
            continue;
        }
        let Some(vf) = item.fields() else {
            diags.push(Diagnostic::at(item.span, "an axis value is `(label: \"..\", set: [..], kinds: {..}, graph: \"..\")`").with_help("or give the axis a `param` and plain values"));
            continue;
        };
        let mut value = AxisValue { label: String::new(), graph: None, set: vec![], kinds: vec![] };
        for f in vf {
            match (f.name.as_str(), &f.value.kind) {
                ("label", ValueKind::Str { value: s, .. }) => value.label = s.clone(),
                ("graph", ValueKind::Str { value: s, .. }) => value.graph = Some(dir.join(s)),
                ("set", ValueKind::List(sets)) => value.set.extend(sets.iter().filter_map(|s| s.as_str().map(str::to_string))),
                ("kinds", ValueKind::Map(entries)) => {
                    for (k, kv) in entries {
                        if let (Some(k), Some(kv)) = (k.as_key(), kv.as_str()) {
                            value.kinds.push((k.to_string(), kv.to_string()));
                        }
                    }
                }
                _ => diags.push(Diagnostic::at(f.name_span, format!("unexpected axis value field `{}`", f.name)).with_help("fields: label (string), set (list of \"node.param=value\"), kinds ({node: kind}), graph (path)")),
            }
        }
        if value.label.is_empty() {
            diags.push(Diagnostic::at(item.span, "the axis value has no `label`"));
        }
        values.push(value);
    }
    Some(Axis { name, values })
}

/// One row of the results table.
#[derive(Debug, Clone)]
pub struct ResultRow {
    pub variant: Variant,
    pub status: String,
    pub secs: f64,
    pub n_ran: usize,
    pub values: BTreeMap<String, f64>,
    pub error: Option<String>,
}

/// Writes `results.csv` and `results.md`.
pub fn write_results(sweep: &Sweep, rows: &[ResultRow], dir: &Path) -> std::io::Result<()> {
    let mut columns: Vec<String> = Vec::new();
    for r in rows {
        for k in r.values.keys() {
            if !columns.contains(k) {
                columns.push(k.clone());
            }
        }
    }
    let axis_names: Vec<&str> = sweep.axes.iter().map(|a| a.name.as_str()).collect();
    let mut header: Vec<String> = vec!["variant".into()];
    header.extend(axis_names.iter().map(|s| s.to_string()));
    header.extend(["status".to_string(), "secs".to_string(), "nodes_ran".to_string()]);
    header.extend(columns.iter().cloned());
    let cells = |r: &ResultRow| -> Vec<String> {
        let mut c = vec![r.variant.index.to_string()];
        c.extend(r.variant.labels.iter().map(|(_, l)| l.clone()));
        c.push(r.status.clone());
        c.push(format!("{:.3}", r.secs));
        c.push(r.n_ran.to_string());
        for col in &columns {
            c.push(r.values.get(col).map_or(String::new(), |v| format!("{v:.6}")));
        }
        c
    };
    let csv_escape = |s: &str| if s.contains([',', '"', '\n']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_string() };
    let mut csv = header.iter().map(|h| csv_escape(h)).collect::<Vec<_>>().join(",") + "\n";
    let mut md = format!("# Sweep `{}`\n\n| {} |\n|{}|\n", sweep.name, header.join(" | "), header.iter().map(|_| "---").collect::<Vec<_>>().join("|"));
    for r in rows {
        let c = cells(r);
        csv += &(c.iter().map(|s| csv_escape(s)).collect::<Vec<_>>().join(",") + "\n");
        md += &format!("| {} |\n", c.join(" | "));
    }
    let failures: Vec<&ResultRow> = rows.iter().filter(|r| r.error.is_some()).collect();
    if !failures.is_empty() {
        md += "\n## Failures\n\n";
        for r in failures {
            md += &format!("- variant {}: {}\n", r.variant.index, r.error.as_deref().unwrap_or("").lines().next().unwrap_or(""));
        }
    }
    std::fs::create_dir_all(dir)?;
    std::fs::write(dir.join("results.csv"), csv)?;
    std::fs::write(dir.join("results.md"), md)
}

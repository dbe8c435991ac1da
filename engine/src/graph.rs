//! Graph files: loading with `extends`, variables and `--set` overrides, then validation
//! against the registry into a [`Plan`]. All errors are collected, each with its span.
//!
//! Parsing and validation do no I/O of their own: files come through a [`SourceLoader`], and
//! checking that files named by params exist is a separate step ([`check_files`]).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::node::{resolve_path, ErasedNode, ErasedParams, FilePath};
use crate::registry::NodeRegistry;
use crate::source::{nearest, Diagnostic, SourceMap, Span};
use crate::syntax::{self, Field, Value, ValueKind};

/// Reads graph files (the CLI passes the file system; tests pass an in-memory map).
pub trait SourceLoader {
    fn load(&self, path: &Path) -> std::io::Result<String>;
}

/// Reads from the file system.
pub struct FsLoader;
impl SourceLoader for FsLoader {
    fn load(&self, path: &Path) -> std::io::Result<String> {
        std::fs::read_to_string(path)
    }
}

/// Reads each file from the file system once and serves that text ever after: every variant
/// of a sweep sees the graph files as the first one read them, even if they are edited while
/// the sweep runs (a half-finished edit would otherwise break the remaining variants).
#[derive(Default)]
pub struct SnapshotLoader {
    files: std::sync::Mutex<BTreeMap<PathBuf, String>>,
}
impl SourceLoader for SnapshotLoader {
    fn load(&self, path: &Path) -> std::io::Result<String> {
        let mut files = self.files.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        if let Some(text) = files.get(path) {
            return Ok(text.clone());
        }
        let text = std::fs::read_to_string(path)?;
        files.insert(path.to_path_buf(), text.clone());
        Ok(text)
    }
}

#[derive(Debug, Clone)]
struct RawInput {
    source: Option<String>,
    span: Span,
}

#[derive(Debug, Clone)]
struct RawNode {
    id_span: Span,
    kind: Option<(String, Span)>,
    params: Vec<Field>,
    inputs: BTreeMap<String, RawInput>,
}

#[derive(Debug, Clone)]
struct RawOutput {
    from: String,
    from_span: Span,
    format: Option<(String, Span)>,
}

/// A graph after `extends`, overrides and variables, before typing.
#[derive(Debug, Clone)]
pub struct RawGraph {
    pub name: String,
    vars: BTreeMap<String, Value>,
    nodes: BTreeMap<String, RawNode>,
    outputs: BTreeMap<String, RawOutput>,
}

/// One command-line style override: `node.param=<RON>` or `var=<RON>`.
#[derive(Debug, Clone)]
pub struct Assignment {
    pub text: String,
}

/// A node-kind replacement that keeps the node's wiring (params reset to the new kind's).
#[derive(Debug, Clone)]
pub struct KindSwap {
    pub node: String,
    pub kind: String,
}

/// Loads `path` and everything it extends, then applies assignments and kind swaps.
pub fn load(
    path: &Path,
    assignments: &[Assignment],
    swaps: &[KindSwap],
    loader: &dyn SourceLoader,
    sources: &mut SourceMap,
) -> Result<RawGraph, Vec<Diagnostic>> {
    let mut diags = Vec::new();
    let mut chain = Vec::new();
    let graph = load_file(path, loader, sources, &mut diags, &mut chain, None);
    let Some(mut graph) = graph else { return Err(diags) };
    graph.name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "graph".into());
    for swap in swaps {
        match graph.nodes.get_mut(&swap.node) {
            Some(node) => {
                let span = node.kind.as_ref().map_or(node.id_span, |k| k.1);
                node.kind = Some((swap.kind.clone(), span));
                node.params.clear();
            }
            None => diags.push(Diagnostic::new(format!("kind swap names unknown node `{}`", swap.node), None)),
        }
    }
    for (i, a) in assignments.iter().enumerate() {
        apply_assignment(&mut graph, a, i, sources, &mut diags);
    }
    if diags.is_empty() { Ok(graph) } else { Err(diags) }
}

fn apply_assignment(graph: &mut RawGraph, a: &Assignment, index: usize, sources: &mut SourceMap, diags: &mut Vec<Diagnostic>) {
    let file = sources.add(format!("--set #{}", index + 1), a.text.clone());
    let whole = Span { file, start: 0, end: a.text.len() as u32 };
    let Some(eq) = a.text.find('=') else {
        diags.push(Diagnostic::at(whole, "`--set` expects `node.param=value` or `var=value`").with_help("e.g. --set dbini.k=2"));
        return;
    };
    let lhs = a.text[..eq].trim();
    let rhs_start = eq + 1;
    let lhs_span = Span { file, start: 0, end: eq as u32 };
    let value = match syntax::parse(file, &a.text[rhs_start..]) {
        // A bare word that RON reads as an identifier is meant as a string
        // (`--set family=outfits`); `None`, `inf` and `NaN` keep their RON meaning.
        Ok(Value { kind: ValueKind::Ident(word), span }) if !matches!(word.as_str(), "None" | "inf" | "NaN") => {
            let mut v = Value { kind: ValueKind::Str { raw: format!("{word:?}"), value: word }, span };
            shift_spans(&mut v, rhs_start as u32);
            v
        }
        Ok(mut v) => {
            shift_spans(&mut v, rhs_start as u32);
            v
        }
        Err(e) => {
            let rhs = a.text[rhs_start..].trim();
            if !rhs.is_empty() && rhs.chars().all(|c| c.is_alphanumeric() || "_-./".contains(c)) && rhs.parse::<f64>().is_err() {
                // A bare word: take it as a string (`--set subject.family=poses`).
                let span = Span { file, start: rhs_start as u32, end: a.text.len() as u32 };
                Value { kind: ValueKind::Str { value: rhs.to_string(), raw: format!("{rhs:?}") }, span }
            } else {
                let mut e = e;
                if let Some(s) = &mut e.span {
                    s.start += rhs_start as u32;
                    s.end += rhs_start as u32;
                }
                diags.push(e);
                return;
            }
        }
    };
    match lhs.split_once('.') {
        Some((node_id, param)) => {
            let Some(node) = graph.nodes.get_mut(node_id) else {
                let mut d = Diagnostic::at(lhs_span, format!("`--set` names unknown node `{node_id}`"));
                if let Some(n) = nearest(node_id, graph.nodes.keys().map(String::as_str)) {
                    d = d.with_help(format!("did you mean `{n}`?"));
                }
                diags.push(d);
                return;
            };
            let name_span = Span { file, start: (node_id.len() + 1) as u32, end: eq as u32 };
            set_field(&mut node.params, Field { name: param.to_string(), name_span, value });
        }
        None => {
            if !graph.vars.contains_key(lhs) {
                let mut d = Diagnostic::at(lhs_span, format!("`--set {lhs}=…` names no graph variable and no `node.param`"));
                if let Some(n) = nearest(lhs, graph.vars.keys().map(String::as_str)) {
                    d = d.with_help(format!("did you mean `{n}`?"));
                } else {
                    d = d.with_help("write `node_id.param=value` to set a parameter");
                }
                diags.push(d);
                return;
            }
            graph.vars.insert(lhs.to_string(), value);
        }
    }
}

fn shift_spans(v: &mut Value, by: u32) {
    v.span.start += by;
    v.span.end += by;
    match &mut v.kind {
        ValueKind::Some(inner) => shift_spans(inner, by),
        ValueKind::Struct { fields, .. } => {
            for f in fields {
                f.name_span.start += by;
                f.name_span.end += by;
                shift_spans(&mut f.value, by);
            }
        }
        ValueKind::Tuple { items, .. } | ValueKind::List(items) => items.iter_mut().for_each(|i| shift_spans(i, by)),
        ValueKind::Map(entries) => {
            for (k, v) in entries {
                shift_spans(k, by);
                shift_spans(v, by);
            }
        }
        _ => {}
    }
}

fn set_field(fields: &mut Vec<Field>, field: Field) {
    match fields.iter_mut().find(|f| f.name == field.name) {
        Some(existing) => *existing = field,
        None => fields.push(field),
    }
}

const TOP_FIELDS: [&str; 5] = ["extends", "vars", "nodes", "outputs", "remove"];
const NODE_FIELDS: [&str; 3] = ["kind", "params", "inputs"];

fn unknown_field(f: &Field, known: &[&str], what: &str) -> Diagnostic {
    let mut d = Diagnostic::at(f.name_span, format!("unknown {what} field `{}`", f.name));
    d = match nearest(&f.name, known.iter().copied()) {
        Some(n) => d.with_help(format!("did you mean `{n}`?")),
        None => d.with_help(format!("expected one of: {}", known.join(", "))),
    };
    d
}

fn expect_str<'v>(v: &'v Value, what: &str, diags: &mut Vec<Diagnostic>) -> Option<&'v str> {
    match v.as_str() {
        Some(s) => Some(s),
        None => {
            diags.push(Diagnostic::at(v.span, format!("{what} must be a string, found {}", v.describe())));
            None
        }
    }
}

fn load_file(
    path: &Path,
    loader: &dyn SourceLoader,
    sources: &mut SourceMap,
    diags: &mut Vec<Diagnostic>,
    chain: &mut Vec<PathBuf>,
    from: Option<Span>,
) -> Option<RawGraph> {
    let display = path.display().to_string();
    if chain.iter().any(|p| p == path) {
        diags.push(Diagnostic::new(format!("`extends` loops back to {display}"), from));
        return None;
    }
    let text = match loader.load(path) {
        Ok(t) => t,
        Err(e) => {
            let d = Diagnostic::new(format!("cannot read graph file {display}: {e}"), from);
            diags.push(d);
            return None;
        }
    };
    let file = sources.add(display, text.clone());
    let root = match syntax::parse(file, &text) {
        Ok(v) => v,
        Err(d) => {
            diags.push(d);
            return None;
        }
    };
    let Some(fields) = root.fields() else {
        diags.push(Diagnostic::at(root.span, "a graph file is a struct `( nodes: {..}, outputs: {..} )`"));
        return None;
    };
    for f in fields {
        if !TOP_FIELDS.contains(&f.name.as_str()) {
            diags.push(unknown_field(f, &TOP_FIELDS, "graph"));
        }
    }
    let get = |name: &str| fields.iter().find(|f| f.name == name);

    chain.push(path.to_path_buf());
    let mut graph = match get("extends") {
        Some(f) => {
            let parent = expect_str(&f.value, "`extends`", diags).and_then(|p| {
                let parent_path = path.parent().unwrap_or(Path::new("")).join(p);
                load_file(&parent_path, loader, sources, diags, chain, Some(f.value.span))
            });
            parent?
        }
        None => RawGraph { name: String::new(), vars: BTreeMap::new(), nodes: BTreeMap::new(), outputs: BTreeMap::new() },
    };
    chain.pop();

    if let Some(f) = get("vars") {
        match &f.value.kind {
            ValueKind::Map(entries) => {
                for (k, v) in entries {
                    match k.as_key() {
                        Some(name) => {
                            graph.vars.insert(name.to_string(), v.clone());
                        }
                        None => diags.push(Diagnostic::at(k.span, "variable names are strings")),
                    }
                }
            }
            _ => diags.push(Diagnostic::at(f.value.span, format!("`vars` must be a map `{{..}}`, found {}", f.value.describe()))),
        }
    }
    if let Some(f) = get("remove") {
        match &f.value.kind {
            ValueKind::List(items) => {
                for item in items {
                    if let Some(id) = expect_str(item, "a removed node id", diags) {
                        if graph.nodes.remove(id).is_none() {
                            diags.push(Diagnostic::at(item.span, format!("cannot remove `{id}`: the extended graph has no such node")));
                        }
                        graph.outputs.retain(|_, o| o.from.split('.').next() != Some(id));
                    }
                }
            }
            _ => diags.push(Diagnostic::at(f.value.span, "`remove` must be a list of node ids")),
        }
    }
    if let Some(f) = get("nodes") {
        match &f.value.kind {
            ValueKind::Map(entries) => {
                for (k, v) in entries {
                    let Some(id) = k.as_key() else {
                        diags.push(Diagnostic::at(k.span, "node ids are strings"));
                        continue;
                    };
                    if id.is_empty() || id.contains('.') {
                        diags.push(Diagnostic::at(k.span, format!("node id `{id}` must be non-empty and contain no `.`")));
                        continue;
                    }
                    merge_node(&mut graph, id, k.span, v, diags);
                }
            }
            _ => diags.push(Diagnostic::at(f.value.span, format!("`nodes` must be a map `{{..}}`, found {}", f.value.describe()))),
        }
    }
    if let Some(f) = get("outputs") {
        match &f.value.kind {
            ValueKind::Map(entries) => {
                for (k, v) in entries {
                    let Some(name) = k.as_key() else {
                        diags.push(Diagnostic::at(k.span, "output names are strings"));
                        continue;
                    };
                    if let Some(out) = parse_output(v, diags) {
                        graph.outputs.insert(name.to_string(), out);
                    }
                }
            }
            _ => diags.push(Diagnostic::at(f.value.span, "`outputs` must be a map `{ name: \"node.port\" }`")),
        }
    }
    Some(graph)
}

fn parse_output(v: &Value, diags: &mut Vec<Diagnostic>) -> Option<RawOutput> {
    if let Some(s) = v.as_str() {
        return Some(RawOutput { from: s.to_string(), from_span: v.span, format: None });
    }
    let Some(fields) = v.fields() else {
        diags.push(Diagnostic::at(v.span, "an output is \"node.port\" or (from: \"node.port\", format: \"ply\")"));
        return None;
    };
    let mut from = None;
    let mut format = None;
    for f in fields {
        match f.name.as_str() {
            "from" => from = expect_str(&f.value, "`from`", diags).map(|s| (s.to_string(), f.value.span)),
            "format" => format = expect_str(&f.value, "`format`", diags).map(|s| (s.to_string(), f.value.span)),
            _ => diags.push(unknown_field(f, &["from", "format"], "output")),
        }
    }
    let Some((from, from_span)) = from else {
        diags.push(Diagnostic::at(v.span, "output lacks `from: \"node.port\"`"));
        return None;
    };
    Some(RawOutput { from, from_span, format })
}

fn merge_node(graph: &mut RawGraph, id: &str, id_span: Span, v: &Value, diags: &mut Vec<Diagnostic>) {
    let Some(fields) = v.fields() else {
        diags.push(Diagnostic::at(v.span, format!("node `{id}` must be a struct `(kind: \"..\", params: (..), inputs: {{..}})`")));
        return;
    };
    let existing = graph.nodes.remove(id);
    let is_new = existing.is_none();
    let mut node = existing.unwrap_or(RawNode { id_span, kind: None, params: Vec::new(), inputs: BTreeMap::new() });
    for f in fields {
        match f.name.as_str() {
            "kind" => {
                if let Some(kind) = expect_str(&f.value, "`kind`", diags) {
                    let changed = node.kind.as_ref().is_some_and(|(k, _)| k != kind);
                    if changed {
                        // Replacing the kind keeps the wiring; params belong to the old kind.
                        node.params.clear();
                    }
                    node.kind = Some((kind.to_string(), f.value.span));
                }
            }
            "params" => match &f.value.kind {
                ValueKind::Struct { fields: params, name: None } => {
                    let mut seen = BTreeSet::new();
                    for p in params {
                        if !seen.insert(p.name.as_str()) {
                            diags.push(Diagnostic::at(p.name_span, format!("param `{}` of node `{id}` is given twice", p.name)).with_help("keep one of them"));
                            continue;
                        }
                        set_field(&mut node.params, p.clone());
                    }
                }
                _ => diags.push(Diagnostic::at(f.value.span, format!("`params` must be a struct `(name: value, ..)`, found {}", f.value.describe()))),
            },
            "inputs" => match &f.value.kind {
                ValueKind::Map(entries) => {
                    for (k, src) in entries {
                        let Some(port) = k.as_key() else {
                            diags.push(Diagnostic::at(k.span, "input ports are names"));
                            continue;
                        };
                        let source = match &src.kind {
                            ValueKind::Str { value, .. } => Some(value.clone()),
                            ValueKind::Ident(n) if n == "None" => None,
                            _ => {
                                diags.push(Diagnostic::at(src.span, "an input is wired as \"node_id.port\" (or None to disconnect)"));
                                continue;
                            }
                        };
                        node.inputs.insert(port.to_string(), RawInput { source, span: src.span });
                    }
                }
                _ => diags.push(Diagnostic::at(f.value.span, "`inputs` must be a map `{ port: \"node_id.port\" }`")),
            },
            _ => diags.push(unknown_field(f, &NODE_FIELDS, "node")),
        }
    }
    if is_new && node.kind.is_none() {
        diags.push(Diagnostic::at(id_span, format!("node `{id}` has no `kind`")).with_help("add `kind: \"...\"`; `econ nodes` lists the kinds"));
    }
    graph.nodes.insert(id.to_string(), node);
}

/// A typed, validated node ready to run.
pub struct PlanNode {
    pub id: String,
    pub kind: &'static str,
    pub node: Arc<dyn ErasedNode>,
    pub params: Arc<dyn ErasedParams>,
    /// port → (index of the source node in `Plan::nodes`, source port).
    pub inputs: BTreeMap<String, (usize, String)>,
}

/// An exported output.
#[derive(Debug, Clone)]
pub struct PlanOutput {
    pub name: String,
    pub node: usize,
    pub port: String,
    pub format: String,
}

/// A validated graph, nodes in a topological order.
pub struct Plan {
    pub name: String,
    pub nodes: Vec<PlanNode>,
    pub outputs: Vec<PlanOutput>,
}

impl Plan {
    pub fn index_of(&self, id: &str) -> Option<usize> {
        self.nodes.iter().position(|n| n.id == id)
    }
    /// Indices of `target` and everything upstream of it.
    pub fn ancestors(&self, target: usize) -> BTreeSet<usize> {
        let mut seen = BTreeSet::new();
        let mut stack = vec![target];
        while let Some(i) = stack.pop() {
            if seen.insert(i) {
                stack.extend(self.nodes[i].inputs.values().map(|(src, _)| *src));
            }
        }
        seen
    }
    /// Graphviz DOT of the plan.
    pub fn to_dot(&self) -> String {
        let mut s = format!("digraph \"{}\" {{\n  rankdir=LR;\n  node [shape=box, fontname=\"monospace\"];\n", self.name);
        for n in &self.nodes {
            s += &format!("  \"{}\" [label=\"{}\\n({})\"];\n", n.id, n.id, n.kind);
        }
        for n in &self.nodes {
            for (port, (src, src_port)) in &n.inputs {
                s += &format!("  \"{}\" -> \"{}\" [label=\"{}→{}\"];\n", self.nodes[*src].id, n.id, src_port, port);
            }
        }
        for o in &self.outputs {
            s += &format!("  \"out:{}\" [shape=note, label=\"{}.{}\"];\n  \"{}\" -> \"out:{}\" [label=\"{}\"];\n", o.name, o.name, o.format, self.nodes[o.node].id, o.name, o.port);
        }
        s + "}\n"
    }
}

fn substitute_vars(v: &Value, vars: &BTreeMap<String, Value>, diags: &mut Vec<Diagnostic>) -> Value {
    match &v.kind {
        ValueKind::Str { value, .. } if value.starts_with('$') && value.len() > 1 && !value.starts_with("$$") => {
            let name = &value[1..];
            match vars.get(name) {
                Some(var) => var.clone(),
                None => {
                    let mut d = Diagnostic::at(v.span, format!("unknown graph variable `{name}`"));
                    d = match nearest(name, vars.keys().map(String::as_str)) {
                        Some(n) => d.with_help(format!("did you mean `${n}`?")),
                        None => d.with_help("declare it in `vars: { .. }`"),
                    };
                    diags.push(d);
                    v.clone()
                }
            }
        }
        ValueKind::Some(inner) => Value { kind: ValueKind::Some(Box::new(substitute_vars(inner, vars, diags))), span: v.span },
        ValueKind::List(items) => Value { kind: ValueKind::List(items.iter().map(|i| substitute_vars(i, vars, diags)).collect()), span: v.span },
        ValueKind::Tuple { name, items } => Value {
            kind: ValueKind::Tuple { name: name.clone(), items: items.iter().map(|i| substitute_vars(i, vars, diags)).collect() },
            span: v.span,
        },
        ValueKind::Struct { name, fields } => Value {
            kind: ValueKind::Struct {
                name: name.clone(),
                fields: fields.iter().map(|f| Field { value: substitute_vars(&f.value, vars, diags), ..f.clone() }).collect(),
            },
            span: v.span,
        },
        _ => v.clone(),
    }
}

/// Types the raw graph against the registry: kinds, params, ports, artifact types, cycles,
/// outputs. Every problem is collected.
pub fn validate(raw: &RawGraph, registry: &NodeRegistry) -> Result<Plan, Vec<Diagnostic>> {
    let mut diags = Vec::new();
    let ids: Vec<&String> = raw.nodes.keys().collect();
    struct Typed {
        node: Arc<dyn ErasedNode>,
        params: Option<Arc<dyn ErasedParams>>,
    }
    let mut typed: BTreeMap<&str, Typed> = BTreeMap::new();
    for (id, rn) in &raw.nodes {
        let Some((kind, kind_span)) = &rn.kind else { continue };
        let Some(node) = registry.node(kind) else {
            let mut d = Diagnostic::at(*kind_span, format!("unknown node kind `{kind}`"));
            d = match nearest(kind, registry.kinds()) {
                Some(n) => d.with_help(format!("did you mean `{n}`?")),
                None => d.with_help("`econ nodes` lists the available kinds"),
            };
            diags.push(d);
            continue;
        };
        let n_before = diags.len();
        let fields = node.param_fields();
        let names: Vec<&str> = fields.iter().map(|f| f.name).collect();
        let mut resolved = Vec::new();
        let mut seen = BTreeSet::new();
        for f in &rn.params {
            if !seen.insert(f.name.as_str()) {
                diags.push(Diagnostic::at(f.name_span, format!("param `{}` is given twice", f.name)));
                continue;
            }
            let n_known = diags.len();
            let value = substitute_vars(&f.value, &raw.vars, &mut diags);
            if diags.len() > n_known {
                continue;
            }
            match node.check_param_field(&f.name, &value.to_ron()) {
                None => {
                    let mut d = Diagnostic::at(f.name_span, format!("node `{id}` ({kind}) has no param `{}`", f.name));
                    d = match nearest(&f.name, names.iter().copied()) {
                        Some(n) => d.with_help(format!("did you mean `{n}`?")),
                        None if names.is_empty() => d.with_help(format!("`{kind}` takes no params")),
                        None => d.with_help(format!("`{kind}` params: {}", names.join(", "))),
                    };
                    diags.push(d);
                }
                Some(Err(msg)) => {
                    let ty = fields.iter().find(|p| p.name == f.name).map_or("?", |p| p.type_name);
                    diags.push(
                        Diagnostic::at(value.span, format!("invalid value for param `{}` of node `{id}` ({kind}): {msg}", f.name))
                            .with_help(format!("`{}` is of type `{ty}`", f.name)),
                    );
                }
                Some(Ok(())) => resolved.push(Field { value, ..f.clone() }),
            }
        }
        for (name, value) in registry.param_defaults(kind) {
            if !seen.contains(name) {
                let value = Value { kind: ValueKind::Str { value: value.to_string(), raw: format!("{value:?}") }, span: rn.id_span };
                resolved.push(Field { name: name.to_string(), name_span: rn.id_span, value });
            }
        }
        let mut params = None;
        if diags.len() == n_before {
            let text = Value { kind: ValueKind::Struct { name: None, fields: resolved.clone() }, span: rn.id_span }.to_ron();
            match node.parse_params(&text) {
                Ok(p) => {
                    for problem in p.validate() {
                        let head = problem.field.split(['.', '[']).next().unwrap_or("");
                        let span = resolved.iter().find(|f| f.name == head).map_or(rn.id_span, |f| f.value.span);
                        diags.push(Diagnostic::at(span, format!("invalid param `{}` of node `{id}` ({kind}): {}", problem.field, problem.message)));
                    }
                    params = Some(Arc::from(p));
                }
                Err(msg) => diags.push(Diagnostic::at(rn.id_span, format!("invalid params of node `{id}` ({kind}): {msg}"))),
            }
        }
        typed.insert(id, Typed { node: node.clone(), params });
    }

    // Wiring.
    let mut edges: BTreeMap<&str, BTreeMap<String, (String, String)>> = BTreeMap::new();
    for (id, rn) in &raw.nodes {
        let Some(t) = typed.get(id.as_str()) else { continue };
        let kind = t.node.kind();
        let ports = t.node.inputs();
        let port_names: Vec<&str> = ports.iter().map(|p| p.name).collect();
        let mut wired = BTreeMap::new();
        for (port, input) in &rn.inputs {
            let Some(spec) = ports.iter().find(|p| p.name == port) else {
                let mut d = Diagnostic::at(input.span, format!("node `{id}` ({kind}) has no input port `{port}`"));
                d = match nearest(port, port_names.iter().copied()) {
                    Some(n) => d.with_help(format!("did you mean `{n}`?")),
                    None => d.with_help(format!("`{kind}` inputs: {}", if port_names.is_empty() { "none".into() } else { port_names.join(", ") })),
                };
                diags.push(d);
                continue;
            };
            let Some(source) = &input.source else { continue };
            let Some((src_id, src_port)) = source.split_once('.') else {
                diags.push(Diagnostic::at(input.span, format!("input `{port}` must be wired as \"node_id.port\", found \"{source}\"")));
                continue;
            };
            let Some(src) = typed.get(src_id) else {
                if !raw.nodes.contains_key(src_id) {
                    let mut d = Diagnostic::at(input.span, format!("input `{port}` of node `{id}` comes from unknown node `{src_id}`"));
                    if let Some(n) = nearest(src_id, ids.iter().map(|s| s.as_str())) {
                        d = d.with_help(format!("did you mean `{n}`?"));
                    }
                    diags.push(d);
                }
                continue;
            };
            let outs = src.node.outputs();
            let Some(out) = outs.iter().find(|o| o.name == src_port) else {
                let names: Vec<&str> = outs.iter().map(|o| o.name).collect();
                let mut d = Diagnostic::at(input.span, format!("node `{src_id}` ({}) has no output port `{src_port}`", src.node.kind()));
                d = match nearest(src_port, names.iter().copied()) {
                    Some(n) => d.with_help(format!("did you mean `{src_id}.{n}`?")),
                    None => d.with_help(format!("`{}` outputs: {}", src.node.kind(), names.join(", "))),
                };
                diags.push(d);
                continue;
            };
            if out.artifact != spec.artifact {
                diags.push(
                    Diagnostic::at(input.span, format!("type mismatch: `{src_id}.{src_port}` is `{}` but input `{port}` of `{id}` ({kind}) expects `{}`", out.artifact, spec.artifact))
                        .with_help(format!("connect an output of type `{}`", spec.artifact)),
                );
                continue;
            }
            wired.insert(port.clone(), (src_id.to_string(), src_port.to_string()));
        }
        for spec in &ports {
            if !spec.optional && !rn.inputs.get(spec.name).is_some_and(|i| i.source.is_some()) {
                diags.push(
                    Diagnostic::at(rn.id_span, format!("node `{id}` ({kind}) is missing required input `{}` ({})", spec.name, spec.artifact))
                        .with_help(format!("add `inputs: {{ {}: \"node_id.port\" }}`", spec.name)),
                );
            }
        }
        edges.insert(id, wired);
    }

    // Cycles and order.
    let mut graph = petgraph::graph::DiGraph::<&str, ()>::new();
    let mut index = BTreeMap::new();
    for id in raw.nodes.keys() {
        index.insert(id.as_str(), graph.add_node(id.as_str()));
    }
    for (id, wired) in &edges {
        for (src, _) in wired.values() {
            graph.add_edge(index[src.as_str()], index[id], ());
        }
    }
    for scc in petgraph::algo::tarjan_scc(&graph) {
        let is_cycle = scc.len() > 1 || graph.contains_edge(scc[0], scc[0]);
        if is_cycle {
            let mut names: Vec<&str> = scc.iter().map(|n| graph[*n]).collect();
            names.sort();
            let first = names[0];
            diags.push(
                Diagnostic::at(raw.nodes[first].id_span, format!("the graph has a cycle through {}", names.iter().map(|n| format!("`{n}`")).collect::<Vec<_>>().join(", ")))
                    .with_help("a node cannot depend on its own outputs; remove one of these inputs"),
            );
        }
    }

    // Outputs.
    let mut outputs = Vec::new();
    for (name, out) in &raw.outputs {
        let Some((src_id, port)) = out.from.split_once('.') else {
            diags.push(Diagnostic::at(out.from_span, format!("output `{name}` must name \"node_id.port\"")));
            continue;
        };
        let Some(src) = typed.get(src_id) else {
            if !raw.nodes.contains_key(src_id) {
                let mut d = Diagnostic::at(out.from_span, format!("output `{name}` comes from unknown node `{src_id}`"));
                if let Some(n) = nearest(src_id, ids.iter().map(|s| s.as_str())) {
                    d = d.with_help(format!("did you mean `{n}`?"));
                }
                diags.push(d);
            }
            continue;
        };
        let Some(spec) = src.node.outputs().into_iter().find(|o| o.name == port) else {
            let names: Vec<&str> = src.node.outputs().iter().map(|o| o.name).collect();
            diags.push(Diagnostic::at(out.from_span, format!("node `{src_id}` ({}) has no output port `{port}`", src.node.kind())).with_help(format!("outputs: {}", names.join(", "))));
            continue;
        };
        let formats = registry.artifact(spec.artifact).map_or(&[][..], |a| a.export_formats);
        let format = match &out.format {
            Some((f, span)) => {
                if !formats.contains(&f.as_str()) {
                    diags.push(Diagnostic::at(*span, format!("`{}` cannot be exported as `{f}`", spec.artifact)).with_help(format!("formats: {}", formats.join(", "))));
                    continue;
                }
                f.clone()
            }
            None => match formats.first() {
                Some(f) => f.to_string(),
                None => {
                    diags.push(Diagnostic::at(out.from_span, format!("`{}` artifacts cannot be exported to a file", spec.artifact)));
                    continue;
                }
            },
        };
        outputs.push((name.clone(), src_id.to_string(), port.to_string(), format));
    }

    if !diags.is_empty() {
        return Err(diags);
    }
    // Kahn's algorithm taking the smallest ready id first: a stable, readable order.
    let mut n_waiting: BTreeMap<&str, usize> = edges.iter().map(|(id, w)| (*id, w.values().map(|(s, _)| s.as_str()).collect::<BTreeSet<_>>().len())).collect();
    let mut ready: BTreeSet<&str> = n_waiting.iter().filter(|(_, n)| **n == 0).map(|(id, _)| *id).collect();
    let mut order: Vec<&str> = Vec::with_capacity(n_waiting.len());
    while let Some(id) = ready.pop_first() {
        order.push(id);
        for (other, wired) in &edges {
            if wired.values().any(|(s, _)| s == id) {
                let n = n_waiting.get_mut(other).expect("node");
                *n -= 1;
                if *n == 0 {
                    ready.insert(other);
                }
            }
        }
    }
    if order.len() != n_waiting.len() {
        return Err(vec![Diagnostic::new("the graph has a cycle", None)]);
    }
    let position: BTreeMap<&str, usize> = order.iter().enumerate().map(|(i, id)| (*id, i)).collect();
    let mut nodes = Vec::with_capacity(order.len());
    for id in &order {
        let t = typed.remove(id).expect("typed");
        let inputs = edges[id].iter().map(|(port, (src, sp))| (port.clone(), (position[src.as_str()], sp.clone()))).collect();
        nodes.push(PlanNode { id: id.to_string(), kind: t.node.kind(), node: t.node, params: t.params.expect("params"), inputs });
    }
    let outputs = outputs
        .into_iter()
        .map(|(name, src, port, format)| PlanOutput { name, node: position[src.as_str()], port, format })
        .collect();
    Ok(Plan { name: raw.name.clone(), nodes, outputs })
}

/// Checks that every file named by a param exists (relative paths against `base_dir`).
pub fn check_files(raw: &RawGraph, plan: &Plan, base_dir: &Path) -> Vec<Diagnostic> {
    let mut diags = Vec::new();
    for n in &plan.nodes {
        for (field, file) in n.params.input_files() {
            let path = resolve_path(base_dir, &file);
            if !path.is_file() {
                let span = raw.nodes.get(&n.id).and_then(|rn| rn.params.iter().find(|f| f.name == field).map(|f| f.value.span));
                let span = span.or_else(|| raw.nodes.get(&n.id).map(|rn| rn.id_span));
                diags.push(
                    Diagnostic::new(format!("node `{}` ({}): file `{}` named by param `{field}` does not exist", n.id, n.kind, file.0), span)
                        .with_help(if Path::new(&file.0).is_absolute() {
                            "check the path".to_string()
                        } else {
                            "relative paths resolve against the directory `econ` runs in".to_string()
                        }),
                );
            }
        }
    }
    diags
}

/// Resolves a file param against the run's base directory (for the engine's digests).
pub(crate) fn file_path(base_dir: &Path, file: &FilePath) -> PathBuf {
    resolve_path(base_dir, file)
}

//! Explicit registration of node kinds and artifact types. Duplicates are errors; listings
//! are sorted.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use crate::artifact::{Artifact, ArtifactType, DecodeError, Decoder};
use crate::node::{Erased, ErasedNode, Inputs, Node, NodeContext, NodeError, NoProgress, Outputs};

type DecodeFn = fn(&[u8]) -> Result<Arc<dyn Artifact>, DecodeError>;

/// What the engine knows about one artifact type.
#[derive(Clone)]
pub struct ArtifactInfo {
    pub type_name: &'static str,
    pub doc: &'static str,
    pub export_formats: &'static [&'static str],
    pub decode: DecodeFn,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RegistryError {
    #[error("node kind `{0}` is registered twice")]
    DuplicateKind(&'static str),
    #[error("default for `{kind}.{param}`: {message}")]
    BadParamDefault { kind: String, param: String, message: String },
    #[error("artifact type `{0}` is registered twice")]
    DuplicateArtifact(&'static str),
    #[error("node `{kind}` port `{port}` uses artifact type `{artifact}`, which is not registered")]
    UnknownArtifact { kind: &'static str, port: &'static str, artifact: &'static str },
}

/// All node kinds and artifact types a run can use.
#[derive(Default, Clone)]
pub struct NodeRegistry {
    nodes: BTreeMap<&'static str, Arc<dyn ErasedNode>>,
    artifacts: BTreeMap<&'static str, ArtifactInfo>,
    /// String values that stand in for params a graph leaves out, per (kind, param): how a
    /// front end supplies machine-local settings (e.g. a licensed model's path from an
    /// environment variable) without writing them into graph files. The value then enters
    /// the params, and so the cache key, like any written param.
    param_defaults: BTreeMap<(&'static str, String), String>,
}

fn decode_as<T: ArtifactType>(payload: &[u8]) -> Result<Arc<dyn Artifact>, DecodeError> {
    let mut dec = Decoder::new(payload);
    let value = T::decode(&mut dec)?;
    if !dec.is_finished() {
        return Err(DecodeError::Invalid(format!("trailing bytes after `{}`", T::TYPE_NAME)));
    }
    Ok(Arc::new(value))
}

impl NodeRegistry {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn register<N: Node>(&mut self, node: N) -> Result<(), RegistryError>
    where
        N::Params: std::fmt::Debug,
    {
        if self.nodes.contains_key(N::KIND) {
            return Err(RegistryError::DuplicateKind(N::KIND));
        }
        self.nodes.insert(N::KIND, Arc::new(Erased(node)));
        Ok(())
    }

    pub fn register_artifact<T: ArtifactType>(&mut self) -> Result<(), RegistryError> {
        if self.artifacts.contains_key(T::TYPE_NAME) {
            return Err(RegistryError::DuplicateArtifact(T::TYPE_NAME));
        }
        self.artifacts.insert(
            T::TYPE_NAME,
            ArtifactInfo {
                type_name: T::TYPE_NAME,
                doc: T::DOC,
                export_formats: T::EXPORT_FORMATS,
                decode: decode_as::<T>,
            },
        );
        Ok(())
    }

    /// Registers an artifact type unless it is already there (several node crates share
    /// the common types).
    pub fn ensure_artifact<T: ArtifactType>(&mut self) {
        let _ = self.register_artifact::<T>();
    }

    /// Checks that every port names a registered artifact type.
    pub fn check(&self) -> Result<(), RegistryError> {
        for node in self.nodes.values() {
            for port in node.inputs().into_iter().chain(node.outputs()) {
                if !self.artifacts.contains_key(port.artifact) {
                    return Err(RegistryError::UnknownArtifact {
                        kind: node.kind(),
                        port: port.name,
                        artifact: port.artifact,
                    });
                }
            }
        }
        Ok(())
    }

    /// Makes `value` (a string) the value of `kind`'s `param` wherever a graph leaves it out.
    pub fn set_param_default(&mut self, kind: &str, param: &str, value: &str) -> Result<(), RegistryError> {
        let bad = |message: String| RegistryError::BadParamDefault { kind: kind.to_string(), param: param.to_string(), message };
        let Some(node) = self.nodes.get(kind) else { return Err(bad("no such node kind".into())) };
        let kind = node.kind();
        match node.check_param_field(param, &format!("{value:?}")) {
            None => Err(bad("no such param".into())),
            Some(Err(message)) => Err(bad(message)),
            Some(Ok(())) => {
                self.param_defaults.insert((kind, param.to_string()), value.to_string());
                Ok(())
            }
        }
    }

    /// The stand-in values of `kind`'s params, sorted by param name.
    pub fn param_defaults(&self, kind: &str) -> impl Iterator<Item = (&str, &str)> + '_ {
        let kind = kind.to_string();
        self.param_defaults.iter().filter(move |((k, _), _)| *k == kind).map(|((_, p), v)| (p.as_str(), v.as_str()))
    }

    pub fn node(&self, kind: &str) -> Option<&Arc<dyn ErasedNode>> {
        self.nodes.get(kind)
    }

    /// Runs one node of `kind` outside a graph and without the cache (tests, tools): params
    /// from RON text, validated first; files resolve against the current directory.
    pub fn run_node(&self, kind: &str, params_ron: &str, inputs: &Inputs, threads: usize) -> Result<Outputs, NodeError> {
        let node = self.node(kind).ok_or_else(|| NodeError::invalid(format!("unknown node kind `{kind}`")))?;
        let params = node.parse_params(params_ron).map_err(|e| NodeError::invalid(format!("params of {kind}: {e}")))?;
        let problems = params.validate();
        if !problems.is_empty() {
            let listed: Vec<String> = problems.iter().map(|p| format!("{}: {}", p.field, p.message)).collect();
            return Err(NodeError::invalid(format!("params of {kind}: {}", listed.join("; "))));
        }
        let cancel = AtomicBool::new(false);
        let ctx = NodeContext::new(kind, threads.max(1), Path::new("."), &NoProgress, &cancel);
        node.run(&ctx, params.as_ref(), inputs)
    }
    pub fn artifact(&self, type_name: &str) -> Option<&ArtifactInfo> {
        self.artifacts.get(type_name)
    }
    /// Node kinds, sorted.
    pub fn kinds(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.nodes.keys().copied()
    }
    pub fn nodes(&self) -> impl Iterator<Item = &Arc<dyn ErasedNode>> + '_ {
        self.nodes.values()
    }
    /// Artifact types, sorted.
    pub fn artifacts(&self) -> impl Iterator<Item = &ArtifactInfo> + '_ {
        self.artifacts.values()
    }
}

#[cfg(test)]
mod run_node_tests {
    use crate::testing::{registry, Number};
    use crate::Inputs;

    #[test]
    fn runs_a_kind_and_reports_unknown_kinds_and_invalid_params() {
        let reg = registry().unwrap();
        let out = reg.run_node("toy.const", "(value: 2.5)", &Inputs::default(), 1).unwrap();
        assert_eq!(out.get::<Number>("value").map(|n| n.0), Some(2.5));
        let unknown = reg.run_node("toy.nothing", "()", &Inputs::default(), 1).unwrap_err().to_string();
        assert!(unknown.contains("unknown node kind `toy.nothing`"), "{unknown}");
        let invalid = reg.run_node("toy.round", "(step: -1.0)", &Inputs::default(), 1).unwrap_err().to_string();
        assert!(invalid.contains("step: must be positive"), "{invalid}");
        let unparsable = reg.run_node("toy.const", "(colour: 3)", &Inputs::default(), 1).unwrap_err().to_string();
        assert!(unparsable.contains("params of toy.const"), "{unparsable}");
    }
}

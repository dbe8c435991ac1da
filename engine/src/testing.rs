//! Toy nodes over numbers and texts, for the engine's own tests, benchmarks and the
//! malformed-graph corpus. They exercise every engine feature without any domain code.

use std::path::Path;

use crate::artifact::{Artifact, ArtifactType, DecodeError, Decoder, Encoder, ExportError};
use crate::node::{FilePath, Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec};
use crate::registry::{NodeRegistry, RegistryError};

/// A number.
#[derive(Debug, Clone, PartialEq)]
pub struct Number(pub f64);

impl Artifact for Number {
    fn type_name(&self) -> &'static str {
        Self::TYPE_NAME
    }
    fn encode(&self, out: &mut Encoder) {
        out.f64(self.0)
    }
    fn export(&self, path: &Path, format: &str) -> Result<(), ExportError> {
        match format {
            "txt" => std::fs::write(path, format!("{}\n", self.0)).map_err(|e| ExportError::io(path, e)),
            "json" => std::fs::write(path, format!("{{\"value\": {}}}\n", self.0)).map_err(|e| ExportError::io(path, e)),
            _ => Err(ExportError::unsupported::<Self>(format)),
        }
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
    fn scalars(&self) -> Vec<(String, f64)> {
        vec![("value".into(), self.0)]
    }
}
impl ArtifactType for Number {
    const TYPE_NAME: &'static str = "number";
    const DOC: &'static str = "a real number (toy)";
    const EXPORT_FORMATS: &'static [&'static str] = &["txt", "json"];
    fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
        Ok(Number(d.f64()?))
    }
}

/// A string.
#[derive(Debug, Clone, PartialEq)]
pub struct Text(pub String);

impl Artifact for Text {
    fn type_name(&self) -> &'static str {
        Self::TYPE_NAME
    }
    fn encode(&self, out: &mut Encoder) {
        out.str(&self.0)
    }
    fn export(&self, path: &Path, format: &str) -> Result<(), ExportError> {
        match format {
            "txt" => std::fs::write(path, &self.0).map_err(|e| ExportError::io(path, e)),
            _ => Err(ExportError::unsupported::<Self>(format)),
        }
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}
impl ArtifactType for Text {
    const TYPE_NAME: &'static str = "text";
    const DOC: &'static str = "a string (toy)";
    const EXPORT_FORMATS: &'static [&'static str] = &["txt"];
    fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
        Ok(Text(d.str()?))
    }
}

fn sleep_ms(ms: u64, ctx: &NodeContext<'_>) -> Result<(), NodeError> {
    let end = std::time::Instant::now() + std::time::Duration::from_millis(ms);
    while std::time::Instant::now() < end {
        ctx.check_cancelled()?;
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    Ok(())
}

crate::params! {
    /// Params of `toy.const`.
    pub struct ConstParams {
        /// The value produced.
        value: f64 = 0.0,
        /// Time to pretend to work, in milliseconds.
        delay_ms: u64 = 0,
    }
}
impl Params for ConstParams {
    fn validate(&self) -> Vec<ParamProblem> {
        if self.value.is_finite() { vec![] } else { vec![ParamProblem::new("value", "must be finite")] }
    }
}

/// Produces a constant.
pub struct Const;
impl Node for Const {
    const KIND: &'static str = "toy.const";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Produces a constant number.";
    type Params = ConstParams;
    fn inputs() -> Vec<PortSpec> {
        vec![]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Number>("value", "the constant")]
    }
    fn run(&self, ctx: &NodeContext<'_>, p: &ConstParams, _: &Inputs) -> Result<Outputs, NodeError> {
        sleep_ms(p.delay_ms, ctx)?;
        Ok(Outputs::new().with("value", Number(p.value)))
    }
}

crate::params! {
    /// Params of `toy.add`.
    pub struct AddParams {
        /// Added to the sum.
        offset: f64 = 0.0,
        /// Time to pretend to work, in milliseconds.
        delay_ms: u64 = 0,
    }
}
impl Params for AddParams {}

/// Adds two or three numbers.
pub struct Add;
impl Node for Add {
    const KIND: &'static str = "toy.add";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Adds its inputs and an offset.";
    type Params = AddParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Number>("a", "first term"),
            PortSpec::required::<Number>("b", "second term"),
            PortSpec::optional::<Number>("c", "optional third term"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Number>("sum", "a + b (+ c) + offset")]
    }
    fn run(&self, ctx: &NodeContext<'_>, p: &AddParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        sleep_ms(p.delay_ms, ctx)?;
        let c = inputs.get_optional::<Number>("c")?.map_or(0.0, |n| n.0);
        Ok(Outputs::new().with("sum", Number(inputs.get::<Number>("a")?.0 + inputs.get::<Number>("b")?.0 + c + p.offset)))
    }
}

crate::params! {
    /// Params of `toy.round`.
    pub struct RoundParams {
        /// Rounding step.
        step: f64 = 1.0,
    }
}
impl Params for RoundParams {
    fn validate(&self) -> Vec<ParamProblem> {
        if self.step > 0.0 { vec![] } else { vec![ParamProblem::new("step", "must be positive")] }
    }
}

/// Rounds a number (an upstream change may leave its output unchanged: early cutoff).
pub struct Round;
impl Node for Round {
    const KIND: &'static str = "toy.round";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Rounds to a multiple of `step`.";
    type Params = RoundParams;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Number>("x", "the input")]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Number>("y", "the rounded value")]
    }
    fn run(&self, _: &NodeContext<'_>, p: &RoundParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        Ok(Outputs::new().with("y", Number((inputs.get::<Number>("x")?.0 / p.step).round() * p.step)))
    }
}

crate::params! {
    /// Params of `toy.file`.
    pub struct FileParams {
        /// File whose byte count is produced.
        path: FilePath = FilePath::default(),
    }
}
impl Params for FileParams {
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        vec![("path", &self.path)]
    }
}

/// Reads a file.
pub struct FileLen;
impl Node for FileLen {
    const KIND: &'static str = "toy.file";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Produces the byte count and the text of a file.";
    type Params = FileParams;
    fn inputs() -> Vec<PortSpec> {
        vec![]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Number>("len", "byte count"), PortSpec::required::<Text>("text", "contents")]
    }
    fn run(&self, ctx: &NodeContext<'_>, p: &FileParams, _: &Inputs) -> Result<Outputs, NodeError> {
        let path = ctx.resolve(&p.path);
        let bytes = std::fs::read(&path).map_err(|e| NodeError::file(&path, e))?;
        Ok(Outputs::new().with("len", Number(bytes.len() as f64)).with("text", Text(String::from_utf8_lossy(&bytes).into_owned())))
    }
}

crate::params! {
    /// Params of `toy.fail`.
    pub struct FailParams {
        /// The error message.
        message: String = "asked to fail".to_string(),
    }
}
impl Params for FailParams {}

/// Always fails.
pub struct Fail;
impl Node for Fail {
    const KIND: &'static str = "toy.fail";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Fails with its message.";
    type Params = FailParams;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::optional::<Number>("x", "ignored")]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Number>("y", "never produced")]
    }
    fn run(&self, _: &NodeContext<'_>, p: &FailParams, _: &Inputs) -> Result<Outputs, NodeError> {
        Err(NodeError::invalid(p.message.clone()))
    }
}

/// The toy registry. `scale_version` lets tests simulate a VERSION bump of `toy.scale`.
pub fn registry() -> Result<NodeRegistry, RegistryError> {
    registry_with_scale_version::<1>()
}

crate::params! {
    /// Params of `toy.scale`.
    pub struct ScaleParams {
        /// Multiplier.
        factor: f64 = 1.0,
    }
}
impl Params for ScaleParams {}

/// Multiplies a number; its VERSION is a const parameter so tests can bump it.
pub struct Scale<const V: u32>;
impl<const V: u32> Node for Scale<V> {
    const KIND: &'static str = "toy.scale";
    const VERSION: u32 = V;
    const DOC: &'static str = "Multiplies by `factor`.";
    type Params = ScaleParams;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Number>("x", "the input")]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Number>("y", "x · factor")]
    }
    fn run(&self, _: &NodeContext<'_>, p: &ScaleParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        Ok(Outputs::new().with("y", Number(inputs.get::<Number>("x")?.0 * p.factor)))
    }
}

/// The toy registry with `toy.scale` at VERSION `V`.
pub fn registry_with_scale_version<const V: u32>() -> Result<NodeRegistry, RegistryError> {
    let mut r = NodeRegistry::new();
    r.register_artifact::<Number>()?;
    r.register_artifact::<Text>()?;
    r.register(Const)?;
    r.register(Add)?;
    r.register(Round)?;
    r.register(FileLen)?;
    r.register(Fail)?;
    r.register(Scale::<V>)?;
    r.check()?;
    Ok(r)
}

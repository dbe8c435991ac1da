//! The typed node interface seen from a node crate: params macro, registration, erased runs.

use std::sync::atomic::AtomicBool;

use econ_engine::{
    ArtifactType, DecodeError, Decoder, Encoder, ExportError, FilePath, Inputs, Node, NodeContext, NodeError,
    NodeRegistry, NoProgress, Outputs, ParamProblem, Params, ParamsMeta, PortSpec, RegistryError,
};

#[derive(Debug, Clone, PartialEq)]
struct Number(f64);

impl econ_engine::Artifact for Number {
    fn type_name(&self) -> &'static str {
        Self::TYPE_NAME
    }
    fn encode(&self, out: &mut Encoder) {
        out.f64(self.0)
    }
    fn export(&self, _: &std::path::Path, format: &str) -> Result<(), ExportError> {
        Err(ExportError::unsupported::<Self>(format))
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}
impl ArtifactType for Number {
    const TYPE_NAME: &'static str = "number";
    const DOC: &'static str = "a number";
    const EXPORT_FORMATS: &'static [&'static str] = &[];
    fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
        Ok(Number(d.f64()?))
    }
}

econ_engine::params! {
    /// Params of `scale`.
    pub struct ScaleParams {
        /// Factor applied to the input.
        factor: f64 = 2.0,
        /// An optional file.
        table: FilePath = FilePath::default(),
    }
}
impl Params for ScaleParams {
    fn validate(&self) -> Vec<ParamProblem> {
        if self.factor.is_finite() { vec![] } else { vec![ParamProblem::new("factor", "must be finite")] }
    }
}

struct Scale;
impl Node for Scale {
    const KIND: &'static str = "scale";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Multiplies a number.";
    type Params = ScaleParams;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Number>("x", "the input")]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Number>("y", "the output")]
    }
    fn run(&self, _: &NodeContext<'_>, params: &ScaleParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        Ok(Outputs::new().with("y", Number(inputs.get::<Number>("x")?.0 * params.factor)))
    }
}

#[test]
fn params_macro_documents_fields_with_defaults() {
    let fields = ScaleParams::fields();
    assert_eq!(fields[0].name, "factor");
    assert_eq!(fields[0].type_name, "f64");
    assert_eq!(fields[0].default_ron, "2.0");
    assert_eq!(fields[0].doc, "Factor applied to the input.");
    assert_eq!(ScaleParams::check_field("factor", "3"), Some(Ok(())));
    assert!(matches!(ScaleParams::check_field("factor", "\"x\""), Some(Err(_))));
    assert_eq!(ScaleParams::check_field("nope", "1"), None);
}

#[test]
fn unknown_param_fields_are_rejected_and_missing_ones_default() {
    assert!(ron::from_str::<ScaleParams>("(factr: 1.0)").is_err());
    assert_eq!(ron::from_str::<ScaleParams>("()").unwrap(), ScaleParams::default());
}

#[test]
fn registering_a_kind_twice_is_an_error() {
    let mut reg = NodeRegistry::new();
    reg.register_artifact::<Number>().unwrap();
    reg.register(Scale).unwrap();
    assert_eq!(reg.register(Scale), Err(RegistryError::DuplicateKind("scale")));
    assert!(reg.check().is_ok());
}

#[test]
fn erased_node_runs_with_parsed_params() {
    let mut reg = NodeRegistry::new();
    reg.register_artifact::<Number>().unwrap();
    reg.register(Scale).unwrap();
    let node = reg.node("scale").unwrap();
    let params = node.parse_params("(factor: 3.0)").unwrap();
    assert_eq!(params.canonical(), "(factor:3.0,table:\"\")");
    let mut inputs = Inputs::default();
    inputs.insert("x", Number(2.0));
    let cancel = AtomicBool::new(false);
    let ctx = NodeContext::new("s", 1, std::path::Path::new("."), &NoProgress, &cancel);
    let out = node.run(&ctx, params.as_ref(), &inputs).unwrap();
    assert_eq!(out.get::<Number>("y"), Some(&Number(6.0)));
}

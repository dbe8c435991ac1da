//! The `synth.subject`, `body.perturb` and `normal.oracle` nodes: params, ports and wiring to
//! the generators.

use std::collections::BTreeMap;

use econ_body::Body;
use econ_engine::{Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec};
use econ_types::{DepthMap, Image, Mask, Mesh, NormalMap};

use crate::oracle::{oracle_normals, OracleOptions};
use crate::outfit::OutfitKind;
use crate::perturb::{perturb_body, PerturbOptions};
use crate::pose::library_pose;
use crate::subject::{generate_subject, Family, SubjectSpec};
use crate::SynthError;

fn node_error(e: SynthError) -> NodeError {
    match e {
        SynthError::Cancelled => NodeError::Cancelled,
        SynthError::Model(m) => NodeError::failed(m),
        other => NodeError::invalid(other.to_string()),
    }
}

econ_engine::params! {
    /// Params of `synth.subject`.
    pub struct SubjectParams {
        /// Subject id: every choice not given below is drawn from it.
        seed: u64 = 0,
        /// `poses` (tight clothing, varied poses, like CAPE) or `outfits` (skirts, dresses, coats,
        /// like the RenderPeople subset).
        family: String = "poses".to_string(),
        /// Garment override: `tight`, `shorts`, `skirt`, `dress`, `jacket`, `coat`; empty = from the seed.
        garment: String = String::new(),
        /// Library pose used exactly: `standing`, `walking`, `arms_crossed`, `sitting` (`kneeling`),
        /// `dance`; empty = a library pose with seeded joint jitter and yaw.
        pose: String = String::new(),
        /// Anny phenotype values in [0, 1] by name (gender, age, muscle, weight, height,
        /// proportions); missing ones are drawn from the seed.
        phenotype: BTreeMap<String, f64> = BTreeMap::new(),
        /// Hair: `auto` (from the seed), `yes` or `no`.
        hair: String = "auto".to_string(),
        /// Square render resolution in pixels (the crop covers world [-1, 1]²).
        resolution: u32 = 512,
        /// Marching-cubes grid spacing of the clothed surface, millimetres of body size.
        voxel_mm: f64 = 6.0,
    }
}

impl Params for SubjectParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = Vec::new();
        if Family::parse(&self.family).is_none() {
            problems.push(ParamProblem::new("family", format!("`{}` is not `poses` or `outfits`", self.family)));
        }
        if !self.garment.is_empty() && OutfitKind::parse(&self.garment).is_none() {
            problems.push(ParamProblem::new(
                "garment",
                format!("`{}` is not one of {}", self.garment, OutfitKind::NAMES.join(", ")),
            ));
        }
        if !self.pose.is_empty() && library_pose(&self.pose).is_none() {
            problems.push(ParamProblem::new(
                "pose",
                format!("`{}` is not one of standing, walking, arms_crossed, sitting, kneeling, dance", self.pose),
            ));
        }
        for (name, value) in &self.phenotype {
            if !econ_body::AnnyPhenotype::NAMES.contains(&name.as_str()) {
                problems.push(ParamProblem::new(
                    format!("phenotype.{name}"),
                    format!("unknown (known: {})", econ_body::AnnyPhenotype::NAMES.join(", ")),
                ));
            } else if !(value.is_finite() && (0.0..=1.0).contains(value)) {
                problems.push(ParamProblem::new(format!("phenotype.{name}"), "must be in [0, 1]"));
            }
        }
        if !["auto", "yes", "no"].contains(&self.hair.as_str()) {
            problems.push(ParamProblem::new("hair", "must be `auto`, `yes` or `no`"));
        }
        if !(16..=econ_render::MAX_RESOLUTION).contains(&self.resolution) {
            problems.push(ParamProblem::new("resolution", format!("must be in 16..={}", econ_render::MAX_RESOLUTION)));
        }
        if !(self.voxel_mm.is_finite() && (2.0..=50.0).contains(&self.voxel_mm)) {
            problems.push(ParamProblem::new("voxel_mm", "must be in [2, 50]"));
        }
        problems
    }
}

impl SubjectParams {
    /// The generator's spec, or the first problem.
    pub fn spec(&self) -> Result<SubjectSpec, NodeError> {
        if let Some(p) = self.validate().into_iter().next() {
            return Err(NodeError::invalid(format!("{}: {}", p.field, p.message)));
        }
        let family = Family::parse(&self.family).ok_or_else(|| NodeError::invalid("family"))?;
        let mut spec = SubjectSpec::new(self.seed, family);
        spec.outfit = OutfitKind::parse(&self.garment);
        spec.pose = (!self.pose.is_empty()).then(|| self.pose.clone());
        spec.phenotype = self.phenotype.clone();
        spec.hair = match self.hair.as_str() {
            "yes" => Some(true),
            "no" => Some(false),
            _ => None,
        };
        spec.resolution = self.resolution;
        spec.voxel_m = self.voxel_mm / 1000.0;
        Ok(spec)
    }
}

/// `synth.subject`.
pub struct SynthSubjectNode;

impl Node for SynthSubjectNode {
    const KIND: &'static str = "synth.subject";
    const VERSION: u32 = 1;
    const DOC: &'static str = "A synthetic clothed subject with ground truth: an Anny body (seeded phenotype and pose) in \
        procedural garments; one watertight labelled clothed mesh framed as ECON's crop, the GT body, RGB/mask/normal/depth \
        renders front and back (back mirrored onto the front grid).";
    type Params = SubjectParams;
    fn inputs() -> Vec<PortSpec> {
        Vec::new()
    }
    fn outputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Mesh>("mesh", "GT clothed surface, world frame, watertight, labels skin/shirt/…, vertex colours"),
            PortSpec::required::<Body>("body", "GT Anny body, world frame (scale = crop scale)"),
            PortSpec::required::<Mesh>("body_mesh", "GT body mesh with region labels, world frame"),
            PortSpec::required::<Image>("rgb_front", "shaded RGB render, front camera"),
            PortSpec::required::<Image>("rgb_back", "shaded RGB render, back camera mirrored onto the front grid"),
            PortSpec::required::<Mask>("mask", "front silhouette"),
            PortSpec::required::<NormalMap>("normal_front", "GT world-frame normals, front"),
            PortSpec::required::<NormalMap>("normal_back", "GT world-frame normals, back (mirrored)"),
            PortSpec::required::<DepthMap>("depth_front", "GT world Z of the nearest surface, front (WorldZ)"),
            PortSpec::required::<DepthMap>("depth_back", "GT world Z of the farthest surface seen from the back (WorldZ)"),
        ]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &SubjectParams, _inputs: &Inputs) -> Result<Outputs, NodeError> {
        let spec = params.spec()?;
        ctx.progress(0.05, "generating subject");
        let cancel = || ctx.check_cancelled().is_err();
        let subject = generate_subject(&spec, &cancel).map_err(node_error)?;
        ctx.progress(1.0, "subject done");
        Ok(Outputs::new()
            .with("mesh", subject.mesh)
            .with("body", subject.body)
            .with("body_mesh", subject.body_mesh)
            .with("rgb_front", subject.rgb_front)
            .with("rgb_back", subject.rgb_back)
            .with("mask", subject.front.mask)
            .with("normal_front", subject.front.normal)
            .with("normal_back", subject.back.normal)
            .with("depth_front", subject.front.depth)
            .with("depth_back", subject.back.depth))
    }
}

econ_engine::params! {
    /// Params of `body.perturb`.
    pub struct PerturbParams {
        /// Seed of the simulated estimator error.
        seed: u64 = 0,
        /// Mean rotation error per major joint, degrees (each uniform in [0.5, 1.5]× this).
        joint_noise_deg: f64 = 5.0,
        /// Half-width of the uniform noise on each phenotype value (in [0, 1] units).
        shape_noise: f64 = 0.03,
        /// Translation error in the image plane, metres (a random direction in world x, y).
        translation_m: f64 = 0.015,
        /// Depth translation error, metres (uniform in ±this). 0: an orthographic estimate's
        /// depth is a gauge no stage can observe (ECON's estimators give s, tx, ty only).
        depth_translation_m: f64 = 0.0,
        /// Half-width of the uniform relative scale error.
        scale_noise: f64 = 0.01,
    }
}

impl Params for PerturbParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = Vec::new();
        for (name, value, max) in [
            ("joint_noise_deg", self.joint_noise_deg, 90.0),
            ("shape_noise", self.shape_noise, 1.0),
            ("translation_m", self.translation_m, 1.0),
            ("depth_translation_m", self.depth_translation_m, 1.0),
            ("scale_noise", self.scale_noise, 0.49),
        ] {
            if !(value.is_finite() && (0.0..=max).contains(&value)) {
                problems.push(ParamProblem::new(name, format!("must be in [0, {max}]")));
            }
        }
        problems
    }
}

/// `body.perturb`.
pub struct BodyPerturbNode;

impl Node for BodyPerturbNode {
    const KIND: &'static str = "body.perturb";
    // 2: the translation lies in the image plane; depth has its own param (default 0).
    const VERSION: u32 = 2;
    const DOC: &'static str = "Simulates a body estimator's error on a GT Anny body: seeded per-joint rotation noise, \
        phenotype noise, an image-plane translation (and an optional depth shift) and a scale offset. Outputs the estimated body and its mesh.";
    type Params = PerturbParams;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Body>("body", "the GT body (Anny)")]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Body>("body", "the estimated (perturbed) body, same frame"),
            PortSpec::required::<Mesh>("mesh", "its posed mesh with region labels"),
        ]
    }
    fn run(&self, _ctx: &NodeContext<'_>, params: &PerturbParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let gt = inputs.get::<Body>("body")?;
        let options = PerturbOptions {
            seed: params.seed,
            joint_noise_deg: params.joint_noise_deg,
            shape_noise: params.shape_noise,
            translation_m: params.translation_m,
            depth_translation_m: params.depth_translation_m,
            scale_noise: params.scale_noise,
        };
        let (body, mesh) = perturb_body(gt, &options).map_err(node_error)?;
        Ok(Outputs::new().with("body", body).with("mesh", mesh))
    }
}

econ_engine::params! {
    /// Params of `normal.oracle`.
    pub struct OracleParams {
        /// Seed of the noise.
        seed: u64 = 0,
        /// Per-pixel angular noise, degrees (0 = exact GT).
        noise_deg: f64 = 0.0,
        /// Masked box-blur radius, pixels (0 = none).
        blur_radius_px: u32 = 0,
    }
}

impl Params for OracleParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = Vec::new();
        if !(self.noise_deg.is_finite() && (0.0..=90.0).contains(&self.noise_deg)) {
            problems.push(ParamProblem::new("noise_deg", "must be in [0, 90]"));
        }
        if self.blur_radius_px > 64 {
            problems.push(ParamProblem::new("blur_radius_px", "must be ≤ 64"));
        }
        problems
    }
}

/// `normal.oracle`.
pub struct NormalOracleNode;

impl Node for NormalOracleNode {
    const KIND: &'static str = "normal.oracle";
    const VERSION: u32 = 1;
    const DOC: &'static str = "GT front/back normal maps passed on as the normal predictor's output, optionally blurred \
        (masked box blur) and with seeded per-pixel angular noise to mimic a predicted normal map.";
    type Params = OracleParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<NormalMap>("normal_front", "GT front normals"),
            PortSpec::required::<NormalMap>("normal_back", "GT back normals (mirrored)"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<NormalMap>("normal_front", "front normals as predicted"),
            PortSpec::required::<NormalMap>("normal_back", "back normals as predicted"),
        ]
    }
    fn run(&self, _ctx: &NodeContext<'_>, params: &OracleParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        if let Some(p) = params.validate().into_iter().next() {
            return Err(NodeError::invalid(format!("{}: {}", p.field, p.message)));
        }
        let options = OracleOptions { seed: params.seed, noise_deg: params.noise_deg, blur_radius_px: params.blur_radius_px };
        let front = oracle_normals(inputs.get::<NormalMap>("normal_front")?, &options, 0);
        let back = oracle_normals(inputs.get::<NormalMap>("normal_back")?, &options, 1);
        Ok(Outputs::new().with("normal_front", front).with("normal_back", back))
    }
}

//! The `body` artifact (which model, its params and posed joints — enough to re-evaluate) and the
//! `keypoints` artifact (named 3D points, optional 2D pixels, confidence), both exported as JSON.

use std::path::Path;

use econ_engine::{ArtifactType, DecodeError, Decoder, Encoder, ExportError};
use serde::{Deserialize, Serialize};

use crate::body::{BodyFrame, BodyParams};

/// One evaluated body: the model, the parameters and the frame the outputs are in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Body {
    /// `anny-0.6.2-default-v1`, or `smplx:<blake3 of the model file>`.
    pub model_id: String,
    pub params: BodyParams,
    /// SMPL-X only: hand PCA coefficients and hand-mean flag, as given.
    #[serde(default)]
    pub left_hand_pca: Vec<f64>,
    #[serde(default)]
    pub right_hand_pca: Vec<f64>,
    #[serde(default)]
    pub flat_hand_mean: bool,
    pub frame: BodyFrame,
    pub joint_names: Vec<String>,
    pub joint_parents: Vec<i32>,
    /// Posed joint positions in `frame`, metres.
    pub joints_m: Vec<[f64; 3]>,
}

/// A named keypoint in the producer's frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Keypoint {
    pub name: String,
    pub position_m: [f64; 3],
    /// Pixel (column, row) in an image, when the producer projected it.
    #[serde(default)]
    pub pixel: Option<[f64; 2]>,
    /// 1 for model keypoints; detectors give their score.
    pub confidence: f32,
}

/// A set of keypoints with the frame they are in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Keypoints {
    /// `model` or `world` (see [`BodyFrame`]), or a producer-defined frame name.
    pub frame: String,
    pub keypoints: Vec<Keypoint>,
}

impl Keypoints {
    pub fn get(&self, name: &str) -> Option<&Keypoint> {
        self.keypoints.iter().find(|k| k.name == name)
    }
}

fn encode_json<T: Serialize>(value: &T, out: &mut Encoder) {
    // Serialising plain structs of numbers and strings cannot fail; f64 non-finite values
    // become null, which decode rejects.
    out.str(&serde_json::to_string(value).unwrap_or_default());
}

fn decode_json<T: for<'de> Deserialize<'de>>(d: &mut Decoder<'_>) -> Result<T, DecodeError> {
    let text = d.str()?;
    serde_json::from_str(&text).map_err(|e| DecodeError::Invalid(e.to_string()))
}

fn export_json<T: Serialize + ArtifactType>(value: &T, path: &Path, format: &str) -> Result<(), ExportError> {
    if format != "json" {
        return Err(ExportError::unsupported::<T>(format));
    }
    let text = serde_json::to_string_pretty(value).map_err(|e| ExportError::Other(e.to_string()))?;
    std::fs::write(path, text + "\n").map_err(|e| ExportError::io(path, e))
}

macro_rules! json_artifact {
    ($t:ty, $name:literal, $doc:literal) => {
        impl econ_engine::Artifact for $t {
            fn type_name(&self) -> &'static str {
                $name
            }
            fn encode(&self, out: &mut Encoder) {
                encode_json(self, out)
            }
            fn export(&self, path: &Path, format: &str) -> Result<(), ExportError> {
                export_json(self, path, format)
            }
            fn as_any(&self) -> &dyn std::any::Any {
                self
            }
        }
        impl ArtifactType for $t {
            const TYPE_NAME: &'static str = $name;
            const DOC: &'static str = $doc;
            const EXPORT_FORMATS: &'static [&'static str] = &["json"];
            fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
                decode_json(d)
            }
        }
    };
}

json_artifact!(
    Body,
    "body",
    "a parametric body: model id, shape/pose params, output frame and posed joints (metres)"
);
json_artifact!(
    Keypoints,
    "keypoints",
    "named 3D keypoints (metres, frame named inside) with optional 2D pixels and confidence"
);

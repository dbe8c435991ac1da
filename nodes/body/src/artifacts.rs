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

#[cfg(test)]
mod tests {
    use super::*;
    use econ_engine::Artifact;

    /// Decoding must give back the very numbers that were encoded: a node downstream of a
    /// cached body reads the decoded value, one downstream of a fresh body the in-memory one,
    /// under the same cache key. (serde_json's default float parser is off by one ulp on some
    /// 17-digit inputs; the fit amplified that into a different fitted body in sweeps.)
    #[test]
    fn bodies_decode_to_the_same_bits() {
        // A deterministic spread of awkward doubles: full 17-digit mantissas over many scales.
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let unit = (state >> 11) as f64 / (1u64 << 53) as f64;
            (unit - 0.5) * 10f64.powi((state % 9) as i32 - 4)
        };
        let mut params = BodyParams::default();
        for i in 0..200 {
            params.shape.insert(format!("s{i}"), next());
            params.pose_rotvecs_rad.insert(format!("j{i}"), [next(), next(), next()]);
        }
        params.root_translation_m = [next(), next(), next()];
        params.scale = 1.0 + next();
        let body = Body {
            model_id: "test".into(),
            params,
            left_hand_pca: (0..50).map(|_| next()).collect(),
            right_hand_pca: vec![],
            flat_hand_mean: false,
            frame: BodyFrame::World,
            joint_names: (0..300).map(|i| format!("j{i}")).collect(),
            joint_parents: (0..300).map(|i| i - 1).collect(),
            joints_m: (0..300).map(|_| [next(), next(), next()]).collect(),
        };
        let mut enc = Encoder::new();
        body.encode(&mut enc);
        let decoded = Body::decode(&mut Decoder::new(&enc.bytes)).unwrap();
        for (a, b) in body.joints_m.iter().flatten().zip(decoded.joints_m.iter().flatten()) {
            assert_eq!(a.to_bits(), b.to_bits(), "{a:e} decoded as {b:e}");
        }
        assert_eq!(decoded, body);
    }
}

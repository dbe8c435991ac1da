//! The `landmarks` artifact: named 2D points in the crop image with a confidence each (COCO's
//! 17 body keypoints by default), read from a detector's JSON or made from a ground-truth body.

use std::path::Path;

use econ_engine::{Artifact, ArtifactType, DecodeError, Decoder, Encoder, ExportError};
use serde::{Deserialize, Serialize};

use crate::FitError;

/// COCO's 17 body keypoints, in COCO's order (the order of a flat `keypoints` list).
pub const COCO17: [&str; 17] = [
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
];

/// One 2D landmark.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Landmark {
    /// Keypoint name; body models provide keypoints under the COCO names.
    pub name: String,
    /// (x = column, y = row) in crop pixels, (0, 0) = the image's top-left corner, pixel
    /// (row i, col j) centred at (j + 0.5, i + 0.5).
    pub pixel: [f64; 2],
    /// Detector score in [0, 1]; 0 switches the landmark off.
    pub confidence: f64,
}

/// Landmarks of one person in a square crop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Landmarks {
    /// Side of the crop the pixels refer to.
    pub image_px: u32,
    pub landmarks: Vec<Landmark>,
}

impl Landmarks {
    /// Checks finiteness, confidences in [0, 1] and a positive image size.
    pub fn check(&self) -> Result<(), FitError> {
        if self.image_px == 0 {
            return Err(FitError::Landmarks("image_px must be at least 1".into()));
        }
        for l in &self.landmarks {
            if !(l.pixel.iter().all(|v| v.is_finite()) && l.confidence.is_finite() && (0.0..=1.0).contains(&l.confidence)) {
                return Err(FitError::Landmarks(format!(
                    "landmark `{}` has pixel {:?} and confidence {}: pixels must be finite, confidences in [0, 1]",
                    l.name, l.pixel, l.confidence
                )));
            }
        }
        Ok(())
    }

    /// The same landmarks on a crop of `image_px` pixels (pixels scale with the side).
    pub fn rescaled(&self, image_px: u32) -> Landmarks {
        let k = image_px as f64 / self.image_px as f64;
        Landmarks {
            image_px,
            landmarks: self
                .landmarks
                .iter()
                .map(|l| Landmark { pixel: [l.pixel[0] * k, l.pixel[1] * k], ..l.clone() })
                .collect(),
        }
    }
}

/// The JSON forms `load.landmarks` reads.
#[derive(Deserialize)]
#[serde(untagged)]
enum LandmarkFile {
    /// `{"image_px": 512, "landmarks": [{"name", "pixel": [x, y], "confidence"}, …]}`.
    Named(Landmarks),
    /// `{"image_px": 512, "keypoints": [x1, y1, c1, …]}` in COCO's order (51 numbers), or a list
    /// of such people with a `score` (the highest is taken), as COCO result files hold.
    Coco(CocoPerson),
    People(Vec<CocoPerson>),
}

#[derive(Deserialize)]
struct CocoPerson {
    image_px: Option<u32>,
    keypoints: Vec<f64>,
    #[serde(default)]
    score: Option<f64>,
}

fn coco_person(person: &CocoPerson, image_px: Option<u32>) -> Result<Landmarks, FitError> {
    let image_px = person.image_px.or(image_px).ok_or_else(|| {
        FitError::Landmarks("the file gives no `image_px` (the crop side its pixels refer to); add it or set the node's `image_px` param".into())
    })?;
    if person.keypoints.len() != 3 * COCO17.len() {
        return Err(FitError::Landmarks(format!(
            "`keypoints` has {} numbers; COCO's 17 keypoints need 51 (x, y, confidence each)",
            person.keypoints.len()
        )));
    }
    let landmarks = COCO17
        .iter()
        .zip(person.keypoints.chunks_exact(3))
        .map(|(name, v)| Landmark { name: name.to_string(), pixel: [v[0], v[1]], confidence: v[2].clamp(0.0, 1.0) })
        .collect();
    Ok(Landmarks { image_px, landmarks })
}

/// Parses a landmark JSON (see [`LandmarkFile`] for the accepted forms). `image_px` is used when
/// the file does not say which crop size its pixels refer to.
pub fn parse_landmarks_json(text: &str, image_px: Option<u32>) -> Result<Landmarks, FitError> {
    let file: LandmarkFile = serde_json::from_str(text).map_err(|e| {
        FitError::Landmarks(format!(
            "not a landmark file ({e}); expected {{\"image_px\", \"landmarks\": [{{\"name\", \"pixel\", \"confidence\"}}]}} \
             or COCO's {{\"keypoints\": [x, y, c, …]}}"
        ))
    })?;
    let landmarks = match file {
        LandmarkFile::Named(l) => l,
        LandmarkFile::Coco(person) => coco_person(&person, image_px)?,
        LandmarkFile::People(people) => {
            let best = people
                .iter()
                .max_by(|a, b| a.score.unwrap_or(0.0).total_cmp(&b.score.unwrap_or(0.0)))
                .ok_or_else(|| FitError::Landmarks("the file lists no person".into()))?;
            coco_person(best, image_px)?
        }
    };
    landmarks.check()?;
    Ok(landmarks)
}

impl Artifact for Landmarks {
    fn type_name(&self) -> &'static str {
        "landmarks"
    }
    fn encode(&self, out: &mut Encoder) {
        out.u32(self.image_px);
        out.u64(self.landmarks.len() as u64);
        for l in &self.landmarks {
            out.str(&l.name);
            out.f64(l.pixel[0]);
            out.f64(l.pixel[1]);
            out.f64(l.confidence);
        }
    }
    fn export(&self, path: &Path, format: &str) -> Result<(), ExportError> {
        if format != "json" {
            return Err(ExportError::unsupported::<Self>(format));
        }
        let text = serde_json::to_string_pretty(self).map_err(|e| ExportError::Other(e.to_string()))?;
        std::fs::write(path, text + "\n").map_err(|e| ExportError::io(path, e))
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

impl ArtifactType for Landmarks {
    const TYPE_NAME: &'static str = "landmarks";
    const DOC: &'static str = "named 2D landmarks (crop pixels, x = column, y = row) with confidences, COCO-17 names";
    const EXPORT_FORMATS: &'static [&'static str] = &["json"];
    fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
        let image_px = d.u32()?;
        let n = d.u64()? as usize;
        let mut landmarks = Vec::with_capacity(n.min(1 << 16));
        for _ in 0..n {
            let name = d.str()?;
            let pixel = [d.f64()?, d.f64()?];
            let confidence = d.f64()?;
            landmarks.push(Landmark { name, pixel, confidence });
        }
        Ok(Landmarks { image_px, landmarks })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_named_coco_and_coco_results_forms() {
        let named = r#"{"image_px": 512, "landmarks": [{"name": "nose", "pixel": [256.5, 100.0], "confidence": 0.9}]}"#;
        let l = parse_landmarks_json(named, None).unwrap();
        assert_eq!(l.landmarks[0].name, "nose");
        assert_eq!(l.landmarks[0].pixel, [256.5, 100.0]);

        let flat: Vec<String> = (0..17).map(|k| format!("{}, {}, 0.5", 10 * k, 20 * k)).collect();
        let coco = format!(r#"{{"keypoints": [{}]}}"#, flat.join(", "));
        assert!(parse_landmarks_json(&coco, None).unwrap_err().to_string().contains("image_px"));
        let l = parse_landmarks_json(&coco, Some(256)).unwrap();
        assert_eq!(l.image_px, 256);
        assert_eq!(l.landmarks[16].name, "right_ankle");
        assert_eq!(l.landmarks[16].pixel, [160.0, 320.0]);

        let people = format!(
            r#"[{{"image_px": 512, "score": 0.2, "keypoints": [{a}]}}, {{"image_px": 512, "score": 0.8, "keypoints": [{b}]}}]"#,
            a = vec!["1, 1, 1"; 17].join(", "),
            b = vec!["2, 2, 1"; 17].join(", ")
        );
        assert_eq!(parse_landmarks_json(&people, None).unwrap().landmarks[0].pixel, [2.0, 2.0]);
    }

    #[test]
    fn rejects_bad_files_with_the_reason() {
        assert!(parse_landmarks_json("{}", None).is_err());
        let short = r#"{"image_px": 512, "keypoints": [1, 2, 3]}"#;
        assert!(parse_landmarks_json(short, None).unwrap_err().to_string().contains("51"));
        let bad_conf = r#"{"image_px": 512, "landmarks": [{"name": "nose", "pixel": [1, 2], "confidence": 3}]}"#;
        assert!(parse_landmarks_json(bad_conf, None).unwrap_err().to_string().contains("confidence"));
    }

    #[test]
    fn encodes_and_decodes() {
        let l = Landmarks { image_px: 512, landmarks: vec![Landmark { name: "nose".into(), pixel: [1.5, 2.5], confidence: 0.25 }] };
        let mut e = Encoder::default();
        l.encode(&mut e);
        let back = Landmarks::decode(&mut Decoder::new(&e.bytes)).unwrap();
        assert_eq!(back, l);
    }
}

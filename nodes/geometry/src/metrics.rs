//! ECON's benchmark metrics (reference §10.3): Chamfer and P2S in cm from exact
//! point-to-mesh distances on dense seeded samples, plus the same numbers under ECON's own
//! protocol (1000 samples, triangles under 5e-3 units² measured to their edges).

use econ_types::Mesh;

use crate::bvh::{TriangleBvh, TriangleDistance};
use crate::error::GeometryError;
use crate::sample::sample_surface;

/// How the distance metrics are computed.
#[derive(Debug, Clone, PartialEq)]
pub struct DistanceMetricOptions {
    /// Samples drawn on each mesh for the dense (exact) numbers.
    pub n_samples: usize,
    /// Seed of the prediction's samples; the reference uses `seed + 1`.
    pub seed: u64,
    /// Centimetres per mesh unit: 100 for metres and for ECON's normalised frame.
    pub cm_per_unit: f64,
    /// Samples per mesh under ECON's protocol (1000 in ECON).
    pub econ_n_samples: usize,
    /// Triangles with a smaller area (units²) count as their edges under ECON's protocol
    /// (PyTorch3D `min_triangle_area`, 5e-3 in ECON).
    pub econ_min_triangle_area: f64,
}

impl Default for DistanceMetricOptions {
    fn default() -> Self {
        DistanceMetricOptions { n_samples: 100_000, seed: 1, cm_per_unit: 100.0, econ_n_samples: 1000, econ_min_triangle_area: 5e-3 }
    }
}

/// Distance metrics between a prediction and a reference mesh, in cm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistanceMetrics {
    /// Mean distance of reference samples to the prediction (ECON's "P2S").
    pub p2s_cm: f64,
    /// Mean distance of prediction samples to the reference.
    pub prediction_to_reference_cm: f64,
    /// `(p2s_cm + prediction_to_reference_cm) / 2` (ECON's "Chamfer").
    pub chamfer_cm: f64,
    /// Largest of all sample distances, both ways.
    pub hausdorff_cm: f64,
    /// P2S under ECON's protocol (few samples, edge distances for small triangles).
    pub p2s_cm_econ: f64,
    /// Chamfer under ECON's protocol.
    pub chamfer_cm_econ: f64,
}

/// Computes [`DistanceMetrics`] of `prediction` against `reference`.
pub fn distance_metrics(prediction: &Mesh, reference: &Mesh, options: &DistanceMetricOptions) -> Result<DistanceMetrics, GeometryError> {
    if options.n_samples == 0 || options.econ_n_samples == 0 {
        return Err(GeometryError::arg("sample counts must be positive"));
    }
    if !(options.cm_per_unit > 0.0) {
        return Err(GeometryError::arg("cm_per_unit must be positive"));
    }
    let prediction_bvh = TriangleBvh::new(prediction)?;
    let reference_bvh = TriangleBvh::new(reference)?;
    let mean_max = |bvh: &TriangleBvh, mesh: &Mesh, n: usize, seed: u64, mode: TriangleDistance| -> Result<(f64, f64), GeometryError> {
        let samples = sample_surface(mesh, n, seed)?;
        let d = bvh.distances(&samples.points, mode);
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        Ok((mean, d.iter().copied().fold(0.0, f64::max)))
    };
    let cm = options.cm_per_unit;
    let exact = TriangleDistance::Exact;
    let (p2s, p2s_max) = mean_max(&prediction_bvh, reference, options.n_samples, options.seed.wrapping_add(1), exact)?;
    let (pred_to_ref, pred_max) = mean_max(&reference_bvh, prediction, options.n_samples, options.seed, exact)?;
    let econ = TriangleDistance::EdgesBelowArea { min_triangle_area: options.econ_min_triangle_area };
    let (p2s_econ, _) = mean_max(&prediction_bvh, reference, options.econ_n_samples, options.seed.wrapping_add(1), econ)?;
    let (pred_to_ref_econ, _) = mean_max(&reference_bvh, prediction, options.econ_n_samples, options.seed, econ)?;
    Ok(DistanceMetrics {
        p2s_cm: cm * p2s,
        prediction_to_reference_cm: cm * pred_to_ref,
        chamfer_cm: cm * 0.5 * (p2s + pred_to_ref),
        hausdorff_cm: cm * p2s_max.max(pred_max),
        p2s_cm_econ: cm * p2s_econ,
        chamfer_cm_econ: cm * 0.5 * (p2s_econ + pred_to_ref_econ),
    })
}

/// ECON's normal-image error (`calculate_normal_consist`): over all pixels of all views,
/// the mean of `‖n_pred − n_ref‖²`, where every pixel is L2-normalised first and background
/// pixels hold `(−1, −1, −1)/√3` (black after ECON's `(rgb − 0.5)·2`), so background agrees
/// only with background. Views are matched by position (ECON: 0°, 90°, 180°, 270°).
pub fn normal_image_error(prediction: &[econ_types::NormalMap], reference: &[econ_types::NormalMap]) -> Result<f64, GeometryError> {
    if prediction.len() != reference.len() || prediction.is_empty() {
        return Err(GeometryError::arg(format!("{} predicted views for {} reference views", prediction.len(), reference.len())));
    }
    let background = [-1.0 / 3f64.sqrt(); 3];
    let pixel = |map: &econ_types::NormalMap, i: usize| -> [f64; 3] {
        if !map.mask[i] {
            return background;
        }
        let n = map.normal_in_world[i].map(|v| v as f64);
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if len > 0.0 { n.map(|v| v / len) } else { [0.0; 3] }
    };
    let (mut sum, mut n_pixels) = (0.0, 0usize);
    for (p, r) in prediction.iter().zip(reference) {
        let n = (p.width as usize) * (p.height as usize);
        if p.width != r.width || p.height != r.height || p.normal_in_world.len() != n || r.normal_in_world.len() != n
            || p.mask.len() != n || r.mask.len() != n
        {
            return Err(GeometryError::arg("normal maps of a view differ in size"));
        }
        for i in 0..n {
            let (a, b) = (pixel(p, i), pixel(r, i));
            sum += (0..3).map(|c| (a[c] - b[c]).powi(2)).sum::<f64>();
        }
        n_pixels += n;
    }
    if n_pixels == 0 {
        return Err(GeometryError::arg("the normal maps have no pixels"));
    }
    Ok(sum / n_pixels as f64)
}

//! Test-data readers for the shared data sets (PNG normal maps and masks as the reference
//! decodes them, `.npy`, and `.npz` GT depths).
#![allow(dead_code)]

use std::path::{Path, PathBuf};

pub fn data_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data"))
}

/// (width, height, world-frame normals per grid cell) decoded as `v/max·2 − 1`, no renormalisation.
pub fn read_normal_png(path: &Path) -> (u32, u32, Vec<[f64; 3]>) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let (w, h) = (img.width(), img.height());
    let normals = match img {
        image::DynamicImage::ImageRgb16(buf) => {
            buf.pixels().map(|p| p.0.map(|v| v as f64 / 65535.0 * 2.0 - 1.0)).collect()
        }
        image::DynamicImage::ImageRgba16(buf) => {
            buf.pixels().map(|p| [0, 1, 2].map(|c| p.0[c] as f64 / 65535.0 * 2.0 - 1.0)).collect()
        }
        other => other.to_rgb8().pixels().map(|p| p.0.map(|v| v as f64 / 255.0 * 2.0 - 1.0)).collect(),
    };
    (w, h, normals)
}

pub fn read_mask_png(path: &Path) -> Vec<bool> {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    img.to_luma16().pixels().map(|p| p.0[0] > 0).collect()
}

pub fn read_npy(path: &Path) -> (Vec<u64>, Vec<f64>) {
    let bytes = std::fs::read(path).unwrap();
    decode_npy(&bytes)
}

/// Reads member `name`.npy of an `.npz`.
pub fn read_npz_member(path: &Path, name: &str) -> (Vec<u64>, Vec<f64>) {
    use std::io::Read;
    let file = std::fs::File::open(path).unwrap();
    let mut zip = zip::ZipArchive::new(file).unwrap();
    let mut member = zip.by_name(&format!("{name}.npy")).unwrap();
    let mut bytes = Vec::new();
    member.read_to_end(&mut bytes).unwrap();
    decode_npy(&bytes)
}

/// OpenCV K.txt → (fx, fy, cx, cy).
pub fn read_k(path: &Path) -> (f64, f64, f64, f64) {
    let text = std::fs::read_to_string(path).unwrap();
    let v: Vec<f64> = text.split_whitespace().map(|t| t.parse().unwrap()).collect();
    (v[0], v[4], v[2], v[5])
}

/// MADE in mm after median-scale alignment `s = nanmedian(gt/est)` over the mask (data/README.md).
pub fn made_median_scaled(est: &[f64], gt: &[f64]) -> f64 {
    let mut ratios: Vec<f64> =
        est.iter().zip(gt).filter(|(e, g)| e.is_finite() && g.is_finite()).map(|(e, g)| g / e).collect();
    ratios.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let m = ratios.len();
    let s = if m % 2 == 1 { ratios[m / 2] } else { 0.5 * (ratios[m / 2 - 1] + ratios[m / 2]) };
    let errs: Vec<f64> =
        est.iter().zip(gt).filter(|(e, g)| e.is_finite() && g.is_finite()).map(|(e, g)| (s * e - g).abs()).collect();
    errs.iter().sum::<f64>() / errs.len() as f64
}

/// Decodes a 1-D or 2-D float `.npy`, returned in C (row-major) order even when stored in
/// Fortran order (DiLiGenT's `depth_gt.npy` is).
fn decode_npy(bytes: &[u8]) -> (Vec<u64>, Vec<f64>) {
    let npy = npyz::NpyFile::new(bytes).unwrap();
    let shape = npy.shape().to_vec();
    let fortran = npy.order() == npyz::Order::Fortran;
    let data: Vec<f64> = match npy.dtype() {
        npyz::DType::Plain(t) if t.size_field() == 8 => npy.into_vec::<f64>().unwrap(),
        _ => npy.into_vec::<f32>().unwrap().into_iter().map(|v| v as f64).collect(),
    };
    if fortran && shape.len() == 2 {
        let (rows, cols) = (shape[0] as usize, shape[1] as usize);
        let mut c_order = vec![0.0; rows * cols];
        for r in 0..rows {
            for c in 0..cols {
                c_order[r * cols + c] = data[c * rows + r];
            }
        }
        return (shape, c_order);
    }
    (shape, data)
}

/// The 512² d-BiNI case of ../shared/data/dbini_synthetic as the benchmark and the timing
/// example use it: the mask, its grid, world-frame GT normals at the mask pixels and the
/// coarse body priors (pixel units, valid where `depth_mask.png` is set).
pub struct DbiniCase {
    pub mask: Vec<bool>,
    pub grid: econ_bini::PixelGrid,
    pub front: Vec<[f64; 3]>,
    pub back: Vec<[f64; 3]>,
    pub prior_front: econ_bini::DepthPrior,
    pub prior_back: econ_bini::DepthPrior,
}

pub fn dbini_case() -> DbiniCase {
    let dir = data_dir().join("dbini_synthetic");
    let mask = read_mask_png(&dir.join("mask.png"));
    let depth_mask = read_mask_png(&dir.join("depth_mask.png"));
    let (w, h, nf) = read_normal_png(&dir.join("normal_front.png"));
    let (_, _, nb) = read_normal_png(&dir.join("normal_back.png"));
    let grid = econ_bini::PixelGrid::new(w, h, &mask);
    let prior = |name: &str| {
        let (_, d) = read_npy(&dir.join(name));
        let valid = grid.gather(&depth_mask);
        let value = grid.gather(&d).iter().zip(&valid).map(|(&v, &ok)| if ok { v } else { 0.0 }).collect();
        econ_bini::DepthPrior { value, valid }
    };
    DbiniCase {
        front: grid.gather(&nf),
        back: grid.gather(&nb),
        prior_front: prior("depth_front_prior.npy"),
        prior_back: prior("depth_back_prior.npy"),
        grid,
        mask,
    }
}

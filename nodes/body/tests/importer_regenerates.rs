//! The committed compact Anny file is reproducible: when `ECON_ANNY_WHEEL` names the
//! `anny-0.6.2-py3-none-any.whl` (from `pip download --no-deps anny==0.6.2`) and `python3` has
//! numpy, the importer regenerates `assets/anny_default.npz` (15 s to a few minutes). Byte for byte where numpy's BLAS picks the kernels the
//! file was made with (OpenBLAS `SkylakeX`); on other CPUs (`Zen`, `Haswell`) the SVD and the
//! matrix products round differently, and `tools/anny/compare_model.py` checks that only float
//! members moved, by at most 1e-9 (measured on a Zen 4 host: 5.6e-11 in `corner_basis_coords`,
//! one entry of 6e-34 in `corner_bone_orientation_offsets`, every other member identical).
//! Without the wheel, only the committed file's own consistency is checked.

use std::path::PathBuf;

const ASSET: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/anny_default.npz");
const IMPORTER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tools/anny/import_anny.py");
const COMPARE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tools/anny/compare_model.py");

#[test]
fn the_importer_regenerates_the_committed_model_file() {
    let committed = std::fs::read(ASSET).unwrap();
    assert!(committed.len() <= 16 * 1024 * 1024, "the committed model must stay within 16 MB");
    assert!(PathBuf::from(IMPORTER).is_file(), "importer missing at {IMPORTER}");
    assert_eq!(econ_body::anny::EMBEDDED_MODEL_FILE, &committed[..], "the embedded bytes are the committed file");
    let Some(wheel) = std::env::var_os("ECON_ANNY_WHEEL") else {
        eprintln!("ECON_ANNY_WHEEL not set: skipping the regeneration half of this test");
        return;
    };
    let out = std::env::temp_dir().join(format!("anny_default_regenerated_{}.npz", std::process::id()));
    let status = std::process::Command::new("python3").arg(IMPORTER).arg(&wheel).arg(&out).status().unwrap();
    assert!(status.success(), "importer failed: {status}");
    let regenerated = std::fs::read(&out).unwrap();
    // Another BLAS kernel set: only float members a few ulps off are allowed.
    let compared = (regenerated != committed).then(|| {
        eprintln!("regenerated file differs in its bytes ({} vs {}); comparing members", regenerated.len(), committed.len());
        std::process::Command::new("python3").arg(COMPARE).arg(ASSET).arg(&out).status().unwrap()
    });
    let _ = std::fs::remove_file(&out);
    if let Some(status) = compared {
        assert!(status.success(), "regenerated model differs from the committed one beyond float rounding (see above)");
    }
}

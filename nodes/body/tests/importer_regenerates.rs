//! The committed compact Anny file is reproducible: when `ECON_ANNY_WHEEL` names the
//! `anny-0.6.2-py3-none-any.whl` (from `pip download --no-deps anny==0.6.2`) and `python3` has
//! numpy, the importer regenerates `assets/anny_default.npz` byte for byte (takes minutes).
//! Without the wheel, only the committed file's own consistency is checked.

use std::path::PathBuf;

const ASSET: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/anny_default.npz");
const IMPORTER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tools/anny/import_anny.py");

#[test]
fn the_importer_regenerates_the_committed_model_file_byte_for_byte() {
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
    let _ = std::fs::remove_file(&out);
    assert!(regenerated == committed, "regenerated file differs ({} vs {} bytes)", regenerated.len(), committed.len());
}

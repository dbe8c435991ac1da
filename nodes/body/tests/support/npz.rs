//! `.npy` / `.npz` bytes for small synthetic SMPL-X-layout files, shared by the integration
//! tests and `from_params`'s unit tests (no SMPL-X data is ever shipped).

use std::io::{Cursor, Write};

/// `.npy` v1.0 bytes for a little-endian array (`descr` like `<f8`, `<i4`, `<u4`).
pub fn npy(descr: &str, shape: &[usize], payload: Vec<u8>) -> Vec<u8> {
    let shape_text = match shape.len() {
        1 => format!("({},)", shape[0]),
        _ => format!("({})", shape.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", ")),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_text}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend(payload);
    out
}

/// `.npy` bytes of a float64 array.
pub fn f64_npy(shape: &[usize], values: &[f64]) -> Vec<u8> {
    assert_eq!(shape.iter().product::<usize>(), values.len());
    npy("<f8", shape, values.iter().flat_map(|v| v.to_le_bytes()).collect())
}

/// `.npz` bytes with one `NAME.npy` member per entry.
pub fn npz(members: &[(&str, Vec<u8>)]) -> Vec<u8> {
    let mut writer = zip::ZipWriter::new(Cursor::new(Vec::new()));
    for (name, bytes) in members {
        writer.start_file(format!("{name}.npy"), zip::write::SimpleFileOptions::default()).unwrap();
        writer.write_all(bytes).unwrap();
    }
    writer.finish().unwrap().into_inner()
}

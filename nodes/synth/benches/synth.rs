//! Benchmark of `synth.subject` at the real size (512², 6 mm grid) for both families.

use econ_synth::{generate_subject, Family, SubjectSpec};

fn main() {
    divan::main();
}

#[divan::bench(args = [0, 1], sample_count = 3)]
fn subject_512(family: u32) {
    let family = if family == 0 { Family::Poses } else { Family::Outfits };
    let subject = generate_subject(&SubjectSpec::new(3, family), &|| false).expect("subject");
    divan::black_box(subject);
}

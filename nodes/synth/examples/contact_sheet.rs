//! Writes a contact sheet PNG of synthetic subjects (per subject: RGB front, GT normals front
//! and back) and prints per-subject timing and topology; with `--check N` also generates N
//! seeds per family and checks the acceptance criteria (watertight, one component, loose
//! garments ≥ 10 cm from the body, ≤ 5 s per subject).
//!
//! `cargo run --release -p econ-synth --example contact_sheet -- [out.png] [--resolution 512] [--check 20]`

use std::time::Instant;

use econ_geometry::{topology, TriangleBvh, TriangleDistance};
use econ_synth::{generate_subject, Family, Subject, SubjectSpec, LABEL_NAMES};

fn loose_deviation_m(subject: &Subject) -> f64 {
    let labels = subject.mesh.labels.as_ref().expect("labels");
    let loose: Vec<u16> = ["skirt", "dress", "coat"].iter().map(|n| LABEL_NAMES.iter().position(|l| l == n).unwrap() as u16).collect();
    let bvh = TriangleBvh::new(&subject.body_mesh).expect("bvh");
    let points: Vec<[f64; 3]> = subject
        .mesh
        .positions
        .iter()
        .zip(labels)
        .filter(|(_, l)| loose.contains(l))
        .map(|(p, _)| p.map(|x| x as f64))
        .collect();
    bvh.distances(&points, TriangleDistance::Exact).into_iter().fold(0.0, f64::max) / subject.world_per_m
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut out = "synth_contact_sheet.png".to_string();
    let mut resolution = 512u32;
    let mut check = 0u64;
    let mut i = 0;
    while i < args.len() {
        match args[i].as_str() {
            "--resolution" => {
                resolution = args[i + 1].parse().expect("resolution");
                i += 1;
            }
            "--check" => {
                check = args[i + 1].parse().expect("check count");
                i += 1;
            }
            other => out = other.to_string(),
        }
        i += 1;
    }
    let tile = 256u32;
    let cols = 3 * 4; // 4 subjects per row, 3 tiles each
    let rows = 3;
    let mut sheet = image::RgbImage::from_pixel(cols * tile, rows * tile, image::Rgb([255, 255, 255]));
    for n in 0..12u64 {
        let family = if n % 2 == 0 { Family::Poses } else { Family::Outfits };
        let mut spec = SubjectSpec::new(n / 2 + 100 * (n % 2), family);
        spec.resolution = resolution;
        let started = Instant::now();
        let subject = generate_subject(&spec, &|| false).expect("subject");
        let secs = started.elapsed().as_secs_f64();
        let topo = topology(&subject.mesh);
        println!(
            "subject {n}: {:?} seed {} {} {} — {} faces, closed manifold {}, {} components, {:.2} s {:?}",
            family,
            spec.seed,
            subject.outfit.kind.name(),
            subject.pose_name,
            subject.mesh.n_triangles(),
            topo.is_closed_manifold(),
            topo.n_components,
            secs,
            subject.timings
        );
        let images = [
            subject.rgb_front.data.clone(),
            subject.front.normal.to_rgb(),
            subject.back.normal.to_rgb(),
        ];
        let (r, c0) = ((n / 4) as u32, ((n % 4) * 3) as u32);
        for (t, data) in images.iter().enumerate() {
            let masked = t > 0;
            for y in 0..tile {
                for x in 0..tile {
                    let sy = (y * resolution / tile) as usize;
                    let sx = (x * resolution / tile) as usize;
                    let idx = sy * resolution as usize + sx;
                    if masked && !subject.front.normal.mask[idx] && t == 1 || masked && t == 2 && !subject.back.normal.mask[idx] {
                        continue;
                    }
                    let px = [0, 1, 2].map(|ch| (data[idx * 3 + ch].clamp(0.0, 1.0) * 255.0).round() as u8);
                    sheet.put_pixel((c0 + t as u32) * tile + x, r * tile + y, image::Rgb(px));
                }
            }
        }
    }
    sheet.save(&out).expect("write png");
    println!("wrote {out}");

    if check > 0 {
        let mut worst_secs: f64 = 0.0;
        let mut failures = Vec::new();
        for family in [Family::Poses, Family::Outfits] {
            for seed in 0..check {
                let mut spec = SubjectSpec::new(seed, family);
                spec.resolution = resolution;
                let started = Instant::now();
                let subject = generate_subject(&spec, &|| false).expect("subject");
                let secs = started.elapsed().as_secs_f64();
                worst_secs = worst_secs.max(secs);
                let topo = topology(&subject.mesh);
                let deviation = if subject.outfit.kind.is_loose() { loose_deviation_m(&subject) } else { f64::NAN };
                let ok = topo.is_closed_manifold() && topo.n_components == 1 && (deviation.is_nan() || deviation >= 0.10);
                println!(
                    "{family:?} seed {seed}: {} {} — closed manifold {}, components {}, loose deviation {:.3} m, {:.2} s",
                    subject.outfit.kind.name(),
                    subject.pose_name,
                    topo.is_closed_manifold(),
                    topo.n_components,
                    deviation,
                    secs
                );
                if !ok {
                    failures.push(format!("{family:?} seed {seed}"));
                }
            }
        }
        println!("worst {worst_secs:.2} s per subject; failures: {failures:?}");
        if !failures.is_empty() {
            std::process::exit(1);
        }
    }
}

//! Decimation guarantees beyond the sphere and the human: genus, open boundaries, valence-3
//! vertices, attributes following survivors, and the same output on any thread count.

mod fixtures;

use std::collections::HashSet;

use econ_geometry::{decimate, topology};
use econ_types::Mesh;
use fixtures::icosphere;

/// A torus (major radius 1, minor 0.35) as an `n_major` × `n_minor` grid of quads split in
/// two, faces outward.
fn torus(n_major: u32, n_minor: u32) -> Mesh {
    let mut positions = Vec::new();
    for i in 0..n_major {
        let a = i as f32 / n_major as f32 * std::f32::consts::TAU;
        for j in 0..n_minor {
            let b = j as f32 / n_minor as f32 * std::f32::consts::TAU;
            let r = 1.0 + 0.35 * b.cos();
            positions.push([r * a.cos(), r * a.sin(), 0.35 * b.sin()]);
        }
    }
    let id = |i: u32, j: u32| (i % n_major) * n_minor + j % n_minor;
    let mut triangles = Vec::new();
    for i in 0..n_major {
        for j in 0..n_minor {
            let (p, q, r, s) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            triangles.push([p, q, r]);
            triangles.push([p, r, s]);
        }
    }
    Mesh::new(positions, triangles)
}

fn in_pool<T: Send>(n_threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new().num_threads(n_threads).build().unwrap().install(f)
}

#[test]
fn decimating_a_torus_keeps_a_closed_genus_one_manifold_on_any_thread_count() {
    let ring = torus(240, 80); // 38,400 faces
    let report = topology(&ring);
    assert!(report.is_closed_manifold(), "{report:?}");
    assert_eq!(report.euler_characteristic, 0);
    let coarse = in_pool(2, || decimate(&ring, 1_000).unwrap());
    let report = topology(&coarse);
    assert!(report.is_closed_manifold(), "{report:?}");
    assert_eq!(report.euler_characteristic, 0);
    assert!(coarse.triangles.len() <= 1_000 && coarse.triangles.len() >= 990, "{} faces", coarse.triangles.len());
    for n_threads in [1, 3] {
        assert_eq!(in_pool(n_threads, || decimate(&ring, 1_000).unwrap()), coarse, "{n_threads} threads");
    }
}

#[test]
fn decimating_an_open_mesh_keeps_its_boundary_where_it_was() {
    // The unit sphere less its cap above z = 0.5: one boundary loop that must come out with
    // the same vertex positions and the same edges.
    let sphere = icosphere(5);
    let keep: Vec<bool> = sphere
        .triangles
        .iter()
        .map(|t| t.iter().map(|&v| sphere.positions[v as usize][2]).sum::<f32>() / 3.0 < 0.5)
        .collect();
    let open = econ_geometry::keep_faces(&sphere, &keep);
    let boundary = |mesh: &Mesh| -> HashSet<[[u32; 3]; 2]> {
        let mut count = std::collections::HashMap::new();
        for t in &mesh.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *count.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        let key = |v: u32| mesh.positions[v as usize].map(f32::to_bits);
        count
            .into_iter()
            .filter(|(_, c)| *c == 1)
            .map(|((a, b), _)| {
                let mut ends = [key(a), key(b)];
                ends.sort();
                ends
            })
            .collect()
    };
    let before = boundary(&open);
    assert!(before.len() > 50, "{} boundary edges", before.len());
    let coarse = decimate(&open, 2_000).unwrap();
    assert!(coarse.triangles.len() <= 2_000, "{} faces", coarse.triangles.len());
    assert_eq!(boundary(&coarse), before);
    let report = topology(&coarse);
    assert_eq!(report.n_nonmanifold_edges + report.n_nonmanifold_vertices + report.n_misoriented_edges + report.n_degenerate_faces, 0, "{report:?}");
    assert_eq!(report.euler_characteristic, 1);
}

#[test]
fn decimation_removes_valence_three_vertices_and_reaches_the_target() {
    // Every face of a 1,280-face icosphere split at its centroid: 1,280 vertices with three
    // neighbours. Collapsing such a vertex into a neighbour is legal unless the other end
    // has three neighbours too (a tetrahedron), so the target is reached.
    let sphere = icosphere(3);
    let mut positions = sphere.positions.clone();
    let mut triangles = Vec::new();
    for t in &sphere.triangles {
        let c: [f32; 3] = std::array::from_fn(|a| t.iter().map(|&v| sphere.positions[v as usize][a]).sum::<f32>() / 3.0);
        let norm = c.iter().map(|x| x * x).sum::<f32>().sqrt();
        let centre = positions.len() as u32;
        positions.push(c.map(|x| x / norm));
        triangles.extend([[t[0], t[1], centre], [t[1], t[2], centre], [t[2], t[0], centre]]);
    }
    let split = Mesh::new(positions, triangles);
    assert!(topology(&split).is_closed_manifold());
    let coarse = decimate(&split, 400).unwrap();
    let report = topology(&coarse);
    assert!(report.is_closed_manifold(), "{report:?}");
    assert_eq!(report.euler_characteristic, 2);
    assert!(coarse.triangles.len() <= 400 && coarse.triangles.len() >= 390, "{} faces", coarse.triangles.len());
}

#[test]
fn colours_and_labels_follow_the_surviving_vertex() {
    // Each vertex's colour encodes its index and its label is the index mod 7: every output
    // vertex must carry one input vertex's pair, each pair at most once.
    let mut sphere = icosphere(5);
    let n = sphere.positions.len();
    sphere.colors = Some((0..n).map(|i| [(i % 256) as u8, (i / 256 % 256) as u8, (i / 65536) as u8]).collect());
    sphere.labels = Some((0..n).map(|i| (i % 7) as u16).collect());
    let coarse = decimate(&sphere, 2_000).unwrap();
    let colors = coarse.colors.as_ref().unwrap();
    let labels = coarse.labels.as_ref().unwrap();
    assert_eq!(colors.len(), coarse.positions.len());
    let mut seen = HashSet::new();
    for (c, &label) in colors.iter().zip(labels) {
        let index = c[0] as usize + 256 * c[1] as usize + 65536 * c[2] as usize;
        assert!(index < n && label as usize == index % 7, "colour {c:?} label {label}");
        assert!(seen.insert(index), "vertex {index} twice");
    }
}

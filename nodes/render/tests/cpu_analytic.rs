//! The CPU rasterizer against analytic surfaces: a finely tessellated sphere, a rotated box,
//! a perspective plane; watertightness on a closed body mesh; view conventions.

mod common;

use econ_render::cpu::coverage_counts;
use econ_render::{
    normal_strip_image, render_cpu, render_four_views, render_view_cpu, Camera, DepthKind, Projection, ScreenMap,
    View, Viewpoint,
};
use econ_types::Mesh;

const RESOLUTION: u32 = 512;

/// World coordinates of the centre of pixel (row, col) for the n×n crop camera.
fn pixel_centre_in_world(row: u32, col: u32, n: u32) -> (f64, f64) {
    ((col as f64 + 0.5) * 2.0 / n as f64 - 1.0, 1.0 - (row as f64 + 0.5) * 2.0 / n as f64)
}

fn angle_free_error(a: [f32; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] as f64 - b[k]).abs()).fold(0.0, f64::max)
}

#[test]
fn sphere_normals_and_depth_match_the_analytic_sphere_front_and_back() {
    // Icosphere with 7 subdivisions (327,680 triangles, edge ≈ 0.0066 at r = 0.8): its
    // triangles sag at most e²/(6r) ≈ 9e-6 below the sphere, which is the whole error budget
    // of the tessellation. Checked inside 0.9 r, where the surface slope (≤ 2.3) keeps the
    // depth error below 2.1e-5; acceptance tolerances: normals 1e-3, depth 1e-4 (issue 3).
    let (radius, centre) = (0.8f64, [0.05f64, -0.03, 0.1]);
    let mesh = common::icosphere(7, radius as f32, centre.map(|c| c as f32));
    let camera = Camera::orthographic(RESOLUTION);
    for view in [View::Front, View::Back] {
        let rendered = render_cpu(&mesh, &camera, view);
        assert_eq!(rendered.depth.kind, DepthKind::WorldZ);
        let side = if view == View::Front { 1.0 } else { -1.0 };
        let (mut max_normal_err, mut max_depth_err, mut n_checked) = (0.0f64, 0.0f64, 0usize);
        for row in 0..RESOLUTION {
            for col in 0..RESOLUTION {
                let (x, y) = pixel_centre_in_world(row, col, RESOLUTION);
                let (dx, dy) = (x - centre[0], y - centre[1]);
                let rho2 = dx * dx + dy * dy;
                if rho2 > (0.9 * radius).powi(2) {
                    continue;
                }
                let dz = side * (radius * radius - rho2).sqrt();
                let i = (row * RESOLUTION + col) as usize;
                assert!(rendered.mask.data[i], "{view:?} pixel ({row},{col}) inside the sphere is not covered");
                let normal = [dx / radius, dy / radius, dz / radius];
                max_normal_err = max_normal_err.max(angle_free_error(rendered.normal.normal_in_world[i], normal));
                max_depth_err = max_depth_err.max((rendered.depth.depth[i] as f64 - (centre[2] + dz)).abs());
                n_checked += 1;
            }
        }
        assert!(n_checked > 100_000, "{n_checked} pixels checked");
        assert!(max_normal_err < 1e-3, "{view:?}: normal error {max_normal_err}");
        assert!(max_depth_err < 1e-4, "{view:?}: depth error {max_depth_err}");
    }
}

#[test]
fn sphere_silhouette_has_no_holes_and_no_spill() {
    // Every pixel centre inside the tessellated outline is covered; the outline lies between
    // r − sag and r (sag ≈ 1.3e-5 at subdivision 7), so pixels 1e-4 (0.026 px) inside r must be
    // covered and pixels outside r must not be.
    let (radius, centre) = (0.8f64, [0.05f64, -0.03, 0.1]);
    let mesh = common::icosphere(7, radius as f32, centre.map(|c| c as f32));
    let rendered = render_cpu(&mesh, &Camera::orthographic(RESOLUTION), View::Front);
    for row in 0..RESOLUTION {
        for col in 0..RESOLUTION {
            let (x, y) = pixel_centre_in_world(row, col, RESOLUTION);
            let rho = ((x - centre[0]).powi(2) + (y - centre[1]).powi(2)).sqrt();
            let covered = rendered.mask.get(row, col);
            if rho < radius - 1e-4 {
                assert!(covered, "hole at ({row},{col}), rho {rho}");
            }
            if rho > radius + 1e-6 {
                assert!(!covered, "spill at ({row},{col}), rho {rho}");
            }
        }
    }
}

/// Analytic ray (X, Y, Z varying) vs box: returns (z_near_front, normal_front, z_far_back,
/// normal_back, margin) with margin = how far (in Z) the ray is from switching faces or
/// leaving the box.
fn box_hit(x: f64, y: f64, half: [f64; 3], axes: [[f64; 3]; 3], centre: [f64; 3]) -> Option<(f64, [f64; 3], f64, [f64; 3], f64)> {
    // Along the ray, axis-k coordinate = a_k + b_k·Z.
    let mut upper: Vec<(f64, [f64; 3])> = Vec::new();
    let mut lower: Vec<(f64, [f64; 3])> = Vec::new();
    for k in 0..3 {
        let d = axes[k];
        let a = d[0] * (x - centre[0]) + d[1] * (y - centre[1]) - d[2] * centre[2];
        let b = d[2];
        if b.abs() < 1e-12 {
            if a.abs() >= half[k] {
                return None;
            }
            continue;
        }
        let (z1, z2) = ((half[k] - a) / b, (-half[k] - a) / b);
        let plus = d;
        let minus = d.map(|c| -c);
        // At z1 the coordinate is +half (normal +d); at z2 it is −half (normal −d).
        let (hi, lo) = if z1 > z2 { ((z1, plus), (z2, minus)) } else { ((z2, minus), (z1, plus)) };
        upper.push(hi);
        lower.push(lo);
    }
    upper.sort_by(|a, b| a.0.total_cmp(&b.0));
    lower.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (front, back) = (upper[0], lower[0]);
    if front.0 <= back.0 {
        return None;
    }
    let mut margin = front.0 - back.0;
    if upper.len() > 1 {
        margin = margin.min(upper[1].0 - upper[0].0).min(lower[0].0 - lower[1].0);
    }
    Some((front.0, front.1, back.0, back.1, margin))
}

#[test]
fn rotated_box_normals_and_depth_are_exact_front_and_back() {
    // Flat faces with per-face vertices: normals are the face normals and depth is the face
    // plane, so only f32 rounding remains. Tolerances: normals 1e-5 (f32 cross products of
    // unit-size edges), depth 1e-5 (f32 positions ~1, depth of a plane through them).
    // Pixels within 1e-3 (in Z) of a crease or the outline are skipped: there the pixel
    // centre may sit on either side of the snapped edge.
    let (half, centre) = ([0.5, 0.7, 0.3], [0.04, -0.02, 0.15]);
    let axes = common::box_axes(0.5, 0.35);
    let mesh = common::box_mesh(half, axes, centre);
    let camera = Camera::orthographic(RESOLUTION);
    let front = render_cpu(&mesh, &camera, View::Front);
    let back = render_cpu(&mesh, &camera, View::Back);
    let (mut n_checked, mut max_normal_err, mut max_depth_err) = (0usize, 0.0f64, 0.0f64);
    for row in 0..RESOLUTION {
        for col in 0..RESOLUTION {
            let (x, y) = pixel_centre_in_world(row, col, RESOLUTION);
            let i = (row * RESOLUTION + col) as usize;
            let Some((z_front, n_front, z_back, n_back, margin)) = box_hit(x, y, half, axes, centre) else {
                continue;
            };
            if margin < 1e-3 {
                continue;
            }
            assert!(front.mask.data[i] && back.mask.data[i], "pixel ({row},{col}) inside the box is not covered");
            max_normal_err = max_normal_err
                .max(angle_free_error(front.normal.normal_in_world[i], n_front))
                .max(angle_free_error(back.normal.normal_in_world[i], n_back));
            max_depth_err = max_depth_err
                .max((front.depth.depth[i] as f64 - z_front).abs())
                .max((back.depth.depth[i] as f64 - z_back).abs());
            n_checked += 1;
        }
    }
    assert!(n_checked > 60_000, "{n_checked} pixels checked");
    assert!(max_normal_err < 1e-5, "normal error {max_normal_err}");
    assert!(max_depth_err < 1e-5, "depth error {max_depth_err}");
}

#[test]
fn pixels_outside_the_box_stay_background() {
    let (half, centre) = ([0.5, 0.7, 0.3], [0.04, -0.02, 0.15]);
    let axes = common::box_axes(0.5, 0.35);
    let rendered = render_cpu(&common::box_mesh(half, axes, centre), &Camera::orthographic(256), View::Front);
    for row in 0..256 {
        for col in 0..256 {
            let (x, y) = pixel_centre_in_world(row, col, 256);
            let i = (row * 256 + col) as usize;
            match box_hit(x, y, half, axes, centre) {
                None => {
                    assert!(!rendered.mask.data[i], "spill at ({row},{col})");
                    assert!(rendered.depth.depth[i].is_nan());
                    assert_eq!(rendered.face.face[i], econ_types::FaceIndexMap::BACKGROUND);
                }
                Some((.., margin)) if margin > 1e-3 => assert!(rendered.mask.data[i]),
                Some(_) => {}
            }
        }
    }
}

#[test]
fn the_closed_body_mesh_is_hit_an_even_number_of_times_at_every_pixel_in_every_view() {
    // MakeHuman body (26,756 triangles, closed and consistently oriented): a ray enters as
    // often as it leaves, so any crack (a missed pixel on a shared edge) or double hit makes a
    // count odd or a signed count non-zero. Exact: no tolerance.
    let mesh = common::human_in_crop();
    let camera = Camera::orthographic(RESOLUTION);
    for viewpoint in [Viewpoint::Front, Viewpoint::Back, Viewpoint::Orbit { yaw_rad: 0.7 }, Viewpoint::Orbit { yaw_rad: 2.0 }]
    {
        let counts = coverage_counts(&mesh, &ScreenMap::new(&camera, viewpoint).unwrap());
        let n_covered = counts.hits.iter().filter(|&&h| h > 0).count();
        assert!(n_covered > 20_000, "{viewpoint:?}: {n_covered} pixels covered");
        let n_odd = counts.hits.iter().filter(|&&h| h % 2 == 1).count();
        let n_unbalanced = counts.signed_hits.iter().filter(|&&s| s != 0).count();
        assert_eq!((n_odd, n_unbalanced), (0, 0), "{viewpoint:?}: cracks or double hits");
    }
}

#[test]
fn the_face_only_render_is_the_full_renders_face_map() {
    // The body fit's visibility render skips shading; it must pick the same triangle at every
    // pixel (exactly) as the full render, in every kind of view.
    let mesh = common::human_in_crop();
    let camera = Camera::orthographic(RESOLUTION);
    for viewpoint in [Viewpoint::Front, Viewpoint::Back, Viewpoint::Orbit { yaw_rad: 0.7 }] {
        let full = render_view_cpu(&mesh, &camera, viewpoint);
        let faces = econ_render::render_view_faces_cpu(&mesh, &camera, viewpoint).unwrap();
        assert!(full.mask.data.iter().filter(|&&m| m).count() > 20_000);
        assert_eq!(faces, full.face, "{viewpoint:?}");
    }
    // Front and back in one pass: the same maps, bit for bit, at the fit's 256² and at 512².
    for n in [256, RESOLUTION] {
        let camera = Camera::orthographic(n);
        let [front, back] = econ_render::render_front_back_faces_cpu(&mesh, &camera).unwrap();
        assert_eq!(front, econ_render::render_view_faces_cpu(&mesh, &camera, Viewpoint::Front).unwrap(), "front at {n}²");
        assert_eq!(back, econ_render::render_view_faces_cpu(&mesh, &camera, Viewpoint::Back).unwrap(), "back at {n}²");
        assert_ne!(front, back);
    }
    let perspective = Camera { width: 64, height: 64, projection: econ_render::Projection::Perspective { fx: 60.0, fy: 60.0, cx: 32.0, cy: 32.0 } };
    assert!(econ_render::render_front_back_faces_cpu(&mesh, &perspective).is_err());
}

#[test]
fn front_and_back_silhouettes_of_an_orthographic_camera_coincide() {
    // Same pixel grid (the back view is mirrored onto the front one) and the same rays, so
    // the masks are identical pixel for pixel.
    let mesh = common::human_in_crop();
    let camera = Camera::orthographic(RESOLUTION);
    let front = render_cpu(&mesh, &camera, View::Front);
    let back = render_cpu(&mesh, &camera, View::Back);
    assert_eq!(front.mask, back.mask);
    // The back view sees the far side: its depth is never above the front depth.
    for (f, b) in front.depth.depth.iter().zip(&back.depth.depth) {
        assert!(f.is_nan() == b.is_nan());
        if !f.is_nan() {
            assert!(b <= f, "back depth {b} above front depth {f}");
        }
    }
}

#[test]
fn the_unmirrored_back_orbit_view_is_the_back_view_mirrored() {
    let mesh = common::human_in_crop();
    let n = 128u32;
    let camera = Camera::orthographic(n);
    let back = render_cpu(&mesh, &camera, View::Back);
    let orbit = render_view_cpu(&mesh, &camera, Viewpoint::Orbit { yaw_rad: std::f64::consts::PI });
    for row in 0..n {
        for col in 0..n {
            let a = (row * n + col) as usize;
            let b = (row * n + (n - 1 - col)) as usize;
            assert_eq!(back.mask.data[a], orbit.mask.data[b]);
            assert_eq!(back.normal.normal_in_world[a], orbit.normal.normal_in_world[b]);
        }
    }
}

#[test]
fn four_views_of_a_sphere_show_world_normals_from_front_right_back_and_left() {
    // Camera k sits in direction c_k = (sin yaw, 0, cos yaw) and sees the image-right axis
    // r_k = (cos yaw, 0, −sin yaw); at a pixel (x, y) inside the unit-ish sphere the visible
    // normal is x·r_k + y·up + √(1−x²−y²)·c_k. Icosphere subdivision 7 (subdivision 6 gives
    // 1.3e-3, each subdivision quarters it): inside 0.9 r below the 1e-3 acceptance tolerance.
    let radius = 0.7f64;
    let mesh = common::icosphere(7, radius as f32, [0.0; 3]);
    let n = 256u32;
    let maps = render_four_views(&mesh, n);
    for (k, map) in maps.iter().enumerate() {
        let yaw = econ_render::FOUR_VIEW_YAWS_RAD[k];
        let (s, c) = yaw.sin_cos();
        let mut max_err = 0.0f64;
        for row in 0..n {
            for col in 0..n {
                let (x, y) = pixel_centre_in_world(row, col, n);
                let (x, y) = (x / radius, y / radius);
                if x * x + y * y > 0.81 {
                    continue;
                }
                let z = (1.0 - x * x - y * y).sqrt();
                let expected = [x * c + z * s, y, -x * s + z * c];
                max_err = max_err.max(angle_free_error(map.normal_in_world[(row * n + col) as usize], expected));
            }
        }
        assert!(max_err < 1e-3, "view {k}: normal error {max_err}");
    }
    let front = render_cpu(&mesh, &Camera::orthographic(n), View::Front).normal;
    assert_eq!(maps[0], front, "the first of the four views is the front view");
}

#[test]
fn the_normal_strip_puts_the_views_side_by_side_with_econs_colours() {
    let mesh = common::icosphere(3, 0.5, [0.0; 3]);
    let maps = render_four_views(&mesh, 64);
    let strip = normal_strip_image(&maps);
    assert_eq!((strip.width, strip.height, strip.channels), (256, 64, 3));
    // Background is mid-grey; the sphere centre of view k is at column 32 + 64k and shows the
    // normal toward camera k, encoded (n + 1)/2.
    assert_eq!(strip.pixel(0, 0), &[0.5, 0.5, 0.5]);
    for (k, yaw) in econ_render::FOUR_VIEW_YAWS_RAD.iter().enumerate() {
        let px = strip.pixel(32, 32 + 64 * k as u32);
        let expected = [(yaw.sin() + 1.0) / 2.0, 0.5, (yaw.cos() + 1.0) / 2.0];
        for c in 0..3 {
            assert!((px[c] as f64 - expected[c]).abs() < 0.02, "view {k}: {px:?} vs {expected:?}");
        }
    }
    assert_eq!(normal_strip_image(&[]).data.len(), 0);
}

#[test]
fn perspective_depth_is_interpolated_perspective_correctly() {
    // One large tilted triangle in front of an OpenCV camera: depth along each pixel's ray is
    // the exact ray–plane intersection; screen-linear interpolation would be off by ~1e-2 here.
    // Tolerance 1e-5: f32 storage of depths ~3.
    let positions = vec![[-2.0, -2.0, -2.0], [2.0, -1.5, -4.0], [0.0, 2.5, -3.0]];
    let mesh = Mesh::new(positions.clone(), vec![[0, 1, 2]]);
    let (fx, fy, cx, cy) = (200.0f32, 220.0f32, 63.5f32, 60.0f32);
    let camera = Camera { width: 128, height: 128, projection: Projection::Perspective { fx, fy, cx, cy } };
    let rendered = render_cpu(&mesh, &camera, View::Front);
    assert_eq!(rendered.depth.kind, DepthKind::PerspectiveUpToScale);
    // Plane in the OpenCV camera frame (x, −y, −z of world).
    let to_cam = |p: [f32; 3]| [p[0] as f64, -p[1] as f64, -p[2] as f64];
    let [a, b, c] = [to_cam(positions[0]), to_cam(positions[1]), to_cam(positions[2])];
    let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let n = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
    let mut n_checked = 0;
    for row in 0..128u32 {
        for col in 0..128u32 {
            let i = (row * 128 + col) as usize;
            if !rendered.mask.data[i] {
                continue;
            }
            let ray = [(col as f64 - cx as f64) / fx as f64, (row as f64 - cy as f64) / fy as f64, 1.0];
            let t = (n[0] * a[0] + n[1] * a[1] + n[2] * a[2]) / (n[0] * ray[0] + n[1] * ray[1] + n[2] * ray[2]);
            let err = (rendered.depth.depth[i] as f64 - t).abs();
            assert!(err < 1e-5, "pixel ({row},{col}): depth {} vs {t}", rendered.depth.depth[i]);
            n_checked += 1;
        }
    }
    assert!(n_checked > 2000, "{n_checked}");
}

#[test]
fn perspective_sphere_normals_match_the_ray_traced_sphere() {
    // Sphere of radius 0.6 at world (0.1, 0, −3) seen by a 256² OpenCV camera; analytic
    // ray–sphere hits. Icosphere subdivision 7 (6 gives 1.3e-3): below the 1e-3 normal tolerance;
    // depth tolerance 1e-4 as for the orthographic case, on rays hitting within 0.9 r.
    let (radius, centre_world) = (0.6f64, [0.1f64, 0.0, -3.0]);
    let mesh = common::icosphere(7, radius as f32, centre_world.map(|c| c as f32));
    let (f, cx, cy) = (300.0f64, 127.5f64, 127.5f64);
    let camera = Camera {
        width: 256,
        height: 256,
        projection: Projection::Perspective { fx: f as f32, fy: f as f32, cx: cx as f32, cy: cy as f32 },
    };
    let rendered = render_cpu(&mesh, &camera, View::Front);
    let centre_cam = [centre_world[0], -centre_world[1], -centre_world[2]];
    let (mut max_normal_err, mut max_depth_err, mut n_checked) = (0.0f64, 0.0f64, 0);
    for row in 0..256u32 {
        for col in 0..256u32 {
            let d = [(col as f64 - cx) / f, (row as f64 - cy) / f, 1.0];
            let dd: f64 = d.iter().map(|x| x * x).sum();
            let dc: f64 = (0..3).map(|k| d[k] * centre_cam[k]).sum();
            let cc: f64 = centre_cam.iter().map(|x| x * x).sum();
            let disc = dc * dc - dd * (cc - radius * radius);
            // Distance of the ray from the centre below 0.9 r.
            if disc <= 0.0 || (cc - dc * dc / dd) > (0.9 * radius).powi(2) {
                continue;
            }
            let t = (dc - disc.sqrt()) / dd;
            let hit = d.map(|x| x * t);
            let normal_cam = [0, 1, 2].map(|k| (hit[k] - centre_cam[k]) / radius);
            let normal_world = [normal_cam[0], -normal_cam[1], -normal_cam[2]];
            let i = (row * 256 + col) as usize;
            assert!(rendered.mask.data[i]);
            max_normal_err = max_normal_err.max(angle_free_error(rendered.normal.normal_in_world[i], normal_world));
            max_depth_err = max_depth_err.max((rendered.depth.depth[i] as f64 - hit[2]).abs());
            n_checked += 1;
        }
    }
    assert!(n_checked > 1000, "{n_checked}");
    assert!(max_normal_err < 1e-3, "normal error {max_normal_err}");
    assert!(max_depth_err < 1e-4, "depth error {max_depth_err}");
}

#[test]
fn unusable_cameras_and_bad_indices_never_panic() {
    let mut mesh = common::icosphere(1, 0.5, [0.0; 3]);
    mesh.triangles.push([0, 1, 10_000]);
    let r = render_cpu(&mesh, &Camera::orthographic(32), View::Front);
    assert!(r.mask.n_inside() > 0);
    let zero = render_cpu(&mesh, &Camera::orthographic(0), View::Front);
    assert_eq!(zero.mask.data.len(), 0);
    let bad = Camera { width: 16, height: 16, projection: Projection::Orthographic { half_extent: f32::NAN } };
    assert_eq!(render_cpu(&mesh, &bad, View::Back).mask.n_inside(), 0);
    assert!(econ_render::try_render_view_cpu(&mesh, &bad, Viewpoint::Front).is_err());
    assert!(render_four_views(&mesh, 0).iter().all(|m| m.width == 0));
}

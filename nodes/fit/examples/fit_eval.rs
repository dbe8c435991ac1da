//! Fits perturbed bodies of synthetic subjects and prints joint error and silhouette IoU
//! before and after, for tuning the objective without the engine:
//! `CONFIGS="WN=20;WN=40,WIN=0.5" cargo run --release -p econ-fit --example fit_eval -- [n_seeds] [resolution]`.
//! Each `;`-separated config sets any of: ITERS, LR, SLR, WN (normal weight), WS (silhouette),
//! WJ (landmarks), NOISE (uniform landmark noise amplitude in px at 512², default 2), GNOISE (Gaussian landmark
//! noise σ instead, as `landmarks.from_body`; the graph's 2 px needs GNOISE=2), LEPS (landmark smoothing px), WIN
//! (silhouette fill weight), WP (pose prior), WSP (shape prior), NFOLLOW (normal targets follow the projection,
//! 1/0), RPX (render side), FS/FSH (scale/shape free, 1/0), PARTS (the silhouette errors by body joint), PK
//! (perturbation factor, 0 = start from the GT body),
//! OWN (1 = fit to the GT body's own renders), FEET (1 = add the heel/toe landmarks), ZERR (depth
//! error only), CURVE, PHASES, DEBUGN,
//! QUIET. Unset knobs take the node's defaults. Subjects are generated once and shared by the configs.

use std::time::Instant;

use econ_body::body::{posed_mesh, BodyFrame};
use econ_body::{AnnyModel, BodyModel};
use econ_fit::fit::{default_body_joints, FreeParams};
use econ_fit::objective::{LandmarkTarget, ObjectiveOptions, Observations};
use econ_fit::{fit_body, FitOptions};
use econ_render::{Camera, View};
use econ_synth::{generate_subject, perturb_body, Family, PerturbOptions, SubjectSpec};

fn joint_error_cm(model: &AnnyModel, a: &econ_body::Body, b: &econ_body::Body) -> f64 {
    let names = default_body_joints(model);
    let mut sum = 0.0;
    let z_only = std::env::var("ZERR").is_ok();
    for n in &names {
        let j = a.joint_names.iter().position(|x| x == n).unwrap();
        let (p, q) = (a.joints_m[j], b.joints_m[j]);
        sum += if z_only { (p[2] - q[2]).abs() * 100.0 } else { ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt() * 100.0 };
    }
    sum / names.len() as f64
}

fn iou(a: &econ_render::Mesh, b: &econ_render::Mesh) -> f64 {
    let cam = Camera::orthographic(512);
    let ma = econ_render::render_cpu(a, &cam, View::Front).mask;
    let mb = econ_render::render_cpu(b, &cam, View::Front).mask;
    let i = ma.data.iter().zip(&mb.data).filter(|(x, y)| **x && **y).count();
    let u = ma.data.iter().zip(&mb.data).filter(|(x, y)| **x || **y).count();
    i as f64 / u as f64
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n_seeds: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(3);
    let resolution: u32 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(512);
    let configs: Vec<String> = std::env::var("CONFIGS").unwrap_or_default().split(';').map(|s| s.to_string()).collect();
    let model = AnnyModel::embedded().unwrap();
    let mut subjects = Vec::new();
    for family in [Family::Poses, Family::Outfits] {
        for seed in 0..n_seeds {
            let mut spec = SubjectSpec::new(seed, family);
            spec.resolution = resolution;
            subjects.push((family, seed, generate_subject(&spec, &|| false).unwrap()));
        }
    }
    for config in &configs {
    let env = |k: &str, d: f64| {
        config.split(',').find_map(|kv| kv.split_once('=').filter(|(a, _)| *a == k).and_then(|(_, v)| v.parse().ok()))
            .or_else(|| std::env::var(k).ok().and_then(|v| v.parse().ok()))
            .unwrap_or(d)
    };
    let quiet = env("QUIET", 0.0) > 0.0;
    let mut totals = [0.0f64; 5];
    let mut n = 0.0;
    let mut part_extra = vec![0usize; 64];
    let mut part_missed = vec![0usize; 64];
    let mut part_union = vec![0usize; 64];
    let mut part_names: Vec<String> = Vec::new();
    for (family, seed, subject) in &subjects {
        let (family, seed) = (*family, *seed);
        {
            let k = env("PK", 1.0);
            let popts = PerturbOptions { seed, joint_noise_deg: 5.0 * k, shape_noise: 0.03 * k, translation_m: 0.015 * k, depth_translation_m: 0.0, scale_noise: 0.01 * k };
            let (est, est_mesh) = perturb_body(&subject.body, &popts).unwrap();
            let posed_gt = model.evaluate(&subject.body.params).unwrap();
            let mut rng = 0x1234u64 ^ seed;
            let noise_px = env("NOISE", 2.0);
            let mut noise = || {
                rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * noise_px * resolution as f64 / 512.0
            };
            // GNOISE: Gaussian noise of this standard deviation (px at 512²) instead, as `landmarks.from_body`.
            let gauss_px = env("GNOISE", 0.0);
            let mut grng = 0x9e37u64 ^ seed;
            let mut uniform = move || {
                grng = grng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((grng >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let mut gauss = move || {
                let (a, b) = (uniform(), uniform());
                (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos() * gauss_px * resolution as f64 / 512.0
            };
            let mut noise = move || if gauss_px > 0.0 { gauss() } else { noise() };
            let mut names: Vec<&str> = econ_fit::COCO17.to_vec();
            if env("FEET", 0.0) > 0.0 {
                names.extend(["left_heel", "right_heel", "left_big_toe", "right_big_toe", "left_small_toe", "right_small_toe"]);
            }
            let landmarks: Vec<LandmarkTarget> = names
                .iter()
                .map(|name| {
                    let k = posed_gt.keypoints.iter().position(|k| k.name == *name).unwrap();
                    let w = econ_body::body::to_frame(model, posed_gt.keypoints[k].position_m, BodyFrame::World, subject.body.params.scale);
                    let px = econ_body::crop_pixel_of_world(w, resolution);
                    LandmarkTarget { keypoint: k, pixel: [px[0] + noise(), px[1] + noise()], confidence: 1.0 }
                })
                .collect();
            let own = env("OWN", 0.0) > 0.0;
            let cam = Camera::orthographic(resolution);
            let own_front = econ_render::render_cpu(&subject.body_mesh, &cam, View::Front);
            let own_back = econ_render::render_cpu(&subject.body_mesh, &cam, View::Back);
            let obs = if own {
                Observations::new(&own_front.normal, &own_back.normal, &own_front.mask, landmarks).unwrap()
            } else {
                Observations::new(&subject.front.normal, &subject.back.normal, &subject.front.mask, landmarks).unwrap()
            };
            let names = model.joint_names();
            let joints = default_body_joints(model).iter().map(|j| names.iter().position(|n| n == j).unwrap()).collect();
            let defaults = ObjectiveOptions::default();
            let options = FitOptions {
                iterations: env("ITERS", 100.0) as u32,
                learning_rate: env("LR", 0.01),
                scale_learning_rate: env("SLR", 0.001),
                objective: ObjectiveOptions {
                    normal_weight: env("WN", defaults.normal_weight),
                    silhouette_weight: env("WS", 1.0),
                    landmark_weight: env("WJ", 1.0),
                    landmark_smoothing_px: env("LEPS", 1.0),
                    silhouette_fill_weight: env("WIN", defaults.silhouette_fill_weight),
                    prior_weight: env("WP", 0.0),
                    shape_prior_weight: env("WSP", 0.0),
                    normal_targets_follow_projection: env("NFOLLOW", defaults.normal_targets_follow_projection as u8 as f64) > 0.0,
                    render_px: env("RPX", 256.0) as u32,
                    ..Default::default()
                },
                free: FreeParams {
                    joints,
                    translation: true,
                    scale: env("FS", 1.0) > 0.0,
                    shape: if env("FSH", 0.0) > 0.0 { model.shape_defaults().into_iter().map(|s| s.0).collect() } else { vec![] },
                },
                shape_step: 1e-4,
            };
            if env("DEBUGN", 0.0) > 0.0 {
                let problem = econ_fit::fit::Problem::new(model, &est.params, &obs, &options);
                let state = problem.state(&problem.x0).unwrap();
                let targets = problem.targets(&state);
                let mut errs: Vec<f64> = targets.normals.iter().map(|nt| {
                    let (v, t) = (&nt.vertex, nt.normal());
                    let n = state.world_normal(*v as usize);
                    (n[0]-t[0]).abs() + (n[1]-t[1]).abs() + (n[2]-t[2]).abs()
                }).collect();
                errs.sort_by(|a, b| a.total_cmp(b));
                let k = errs.len();
                println!("normal L1 at start: median {:.4} p90 {:.4} p99 {:.4} mean {:.4} n {}", errs[k/2], errs[k*9/10], errs[k*99/100], errs.iter().sum::<f64>()/k as f64, k);
                let (names, labels) = model.vertex_labels();
                let mut by = vec![(0.0, 0usize, 0usize); names.len()];
                for nt in &targets.normals {
                    let (v, t) = (&nt.vertex, nt.normal());
                    let n = state.world_normal(*v as usize);
                    let e = (n[0]-t[0]).abs() + (n[1]-t[1]).abs() + (n[2]-t[2]).abs();
                    let l = labels[*v as usize] as usize;
                    by[l].0 += e; by[l].1 += 1; if e > 0.35 { by[l].2 += 1; }
                }
                for (l, name) in names.iter().enumerate() { if by[l].1 > 0 { println!("  {name}: n {} mean {:.3} over0.35 {}", by[l].1, by[l].0 / by[l].1 as f64, by[l].2); } }
                let v = targets.normals[k/3].vertex as usize;
                let p = state.world_vertices[v];
                println!("vertex {v}: world {:?} normal {:?} target {:?} mesh pos {:?}", p, state.world_normal(v), targets.normals[k/3].normal(), subject.body_mesh.positions[v]);
            }
            if env("PHASES", 0.0) > 0.0 {
                let problem = econ_fit::fit::Problem::new(model, &est.params, &obs, &options);
                let x = problem.x0.clone();
                let reps = 20;
                let t = Instant::now();
                for _ in 0..reps { let _ = problem.state(&x).unwrap(); }
                let t_state = t.elapsed().as_secs_f64() / reps as f64;
                let state = problem.state(&x).unwrap();
                let t = Instant::now();
                for _ in 0..reps { let _ = problem.targets(&state); }
                let t_targets = t.elapsed().as_secs_f64() / reps as f64;
                let targets = problem.targets(&state);
                let t = Instant::now();
                for _ in 0..reps { let _ = problem.evaluate(&x, Some(targets.clone())).unwrap(); }
                let t_eval = t.elapsed().as_secs_f64() / reps as f64;
                let t = Instant::now();
                for _ in 0..reps { let _ = model.fit_pieces(&est.params).unwrap(); }
                let t_pieces = t.elapsed().as_secs_f64() / reps as f64;
                let cam = Camera::orthographic(256);
                let mesh = state.mesh(model.triangles());
                let t = Instant::now();
                for _ in 0..reps { let _ = econ_render::render_cpu(&mesh, &cam, View::Front); }
                let t_render = t.elapsed().as_secs_f64() / reps as f64;
                println!("state {:.2} ms (pieces {:.2}), targets {:.2} ms (one render {:.2}), evaluate+grad {:.2} ms", t_state * 1e3, t_pieces * 1e3, t_targets * 1e3, t_render * 1e3, t_eval * 1e3);
            }
            let t = Instant::now();
            let result = fit_body(model, &est.params, &obs, &options, &mut |_, _| Ok(())).unwrap();
            let secs = t.elapsed().as_secs_f64();
            if env("CURVE", 0.0) > 0.0 {
                for r in result.curve.iter().step_by(5) {
                    println!("  it {:2}: total {:.4} n {:.4} s {:.4} j {:.4} lr {:.4} targets {} outline {} cover {}", r.iteration, r.total, r.normal, r.silhouette, r.landmarks, r.learning_rate, r.n_normal_targets, r.n_outline, r.n_uncovered);
                }
            }
            let posed = model.evaluate(&result.params).unwrap();
            let fit_mesh = posed_mesh(model, &posed, BodyFrame::World, result.params.scale);
            let fitted = econ_body::Body {
                joints_m: posed.joints_in_model.iter().map(|&j| econ_body::body::to_frame(model, j, BodyFrame::World, result.params.scale)).collect(),
                params: result.params.clone(),
                ..est.clone()
            };
            let e0 = joint_error_cm(model, &est, &subject.body);
            let e1 = joint_error_cm(model, &fitted, &subject.body);
            let i0 = iou(&est_mesh, &subject.body_mesh);
            let i1 = iou(&fit_mesh, &subject.body_mesh);
            if env("PARTS", 0.0) > 0.0 {
                // Symmetric difference of the fitted and GT front silhouettes by body part:
                // missed pixels labelled by the GT face, extra ones by the fitted face.
                let cam = Camera::orthographic(512);
                let rf = econ_render::render_cpu(&fit_mesh, &cam, View::Front);
                let rg = econ_render::render_cpu(&subject.body_mesh, &cam, View::Front);
                // Each vertex by its heaviest bone, lifted to the nearest body joint above it.
                let pieces = model.fit_pieces(&subject.body.params).unwrap();
                let names = model.joint_names();
                let body_joints: Vec<usize> = default_body_joints(model).iter().map(|j| names.iter().position(|n| n == j).unwrap()).collect();
                let lift = |mut k: usize| loop {
                    if let Some(p) = body_joints.iter().position(|&b| b == k) { break p; }
                    let parent = pieces.joint_parents[k];
                    if parent < 0 { break 0; }
                    k = parent as usize;
                };
                let labels: Vec<usize> = pieces.influences.iter().map(|inf| {
                    let k = inf.iter().max_by(|a, b| a.1.total_cmp(&b.1)).map_or(0, |e| e.0 as usize);
                    lift(k)
                }).collect();
                let label_names: Vec<String> = default_body_joints(model);
                let tris = model.triangles();
                let label_of = |f: u32| labels[tris[f as usize][0] as usize];
                for k in 0..rf.mask.data.len() {
                    match (rf.mask.data[k], rg.mask.data[k]) {
                        (true, false) => part_extra[label_of(rf.face.face[k])] += 1,
                        (false, true) => part_missed[label_of(rg.face.face[k])] += 1,
                        (true, true) => part_union[label_of(rg.face.face[k])] += 1,
                        _ => {}
                    }
                }
                part_names = label_names;
            }
            let last = result.curve.last().unwrap();
            if !quiet { println!(
                "{family:?} seed {seed}: joints {e0:.2} → {e1:.2} cm, IoU {i0:.4} → {i1:.4}, {secs:.2} s, loss {:.3} → {:.3} (loose {})",
                result.curve[0].total, last.total, last.loose
            ); }
            totals[0] += e0;
            totals[1] += e1;
            totals[2] += i0;
            totals[3] += i1;
            totals[4] += secs;
            n += 1.0;
        }
    }
    println!(
        "[{config}] mean: joints {:.2} → {:.2} cm, IoU {:.4} → {:.4}, {:.2} s per fit",
        totals[0] / n,
        totals[1] / n,
        totals[2] / n,
        totals[3] / n,
        totals[4] / n
    );
    let mut rows: Vec<(usize, usize, usize, &String)> =
        part_names.iter().enumerate().map(|(l, name)| (part_extra[l], part_missed[l], part_union[l], name)).collect();
    rows.sort_by_key(|r| std::cmp::Reverse(r.0 + r.1));
    for (extra, missed, both, name) in rows.iter().take(20) {
        println!("  {name}: extra {extra} missed {missed} (both {both}) px");
    }
    }
}

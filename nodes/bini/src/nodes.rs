//! The `bini`, `dbini` and `eval.depth_error` nodes: artifacts in, algorithm, artifacts out.

use econ_engine::{Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec};
use econ_types::{Camera, DepthKind, DepthMap, Mask, Mesh, Metrics, NormalMap};

use crate::grid::PixelGrid;
use crate::integrate::{
    DbiniWeights, DepthPrior, IntegrationError, SilhouetteRule, IrlsSettings, NormalField, Projection, bini, dbini,
};
use crate::mesh::{DepthJumps, Facing, RimPrior, grid_mesh, occlusion_rims, snap_occlusion_rims};
use crate::silhouette::{FarSide, far_side_pixels};
use crate::solver::Preconditioner;

fn node_error(e: IntegrationError) -> NodeError {
    match e {
        IntegrationError::InvalidInput(m) => NodeError::invalid(m),
        IntegrationError::Cancelled => NodeError::Cancelled,
    }
}

/// Length units of depths and meshes: pixels (file graphs) or ECON's world units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Units {
    /// Pixel units, depth growing away from the camera ([`DepthKind::AxialPx`]).
    Px,
    /// World units, `scale = width / 2` px per unit (256 at 512²), depth as world Z
    /// ([`DepthKind::WorldZ`], larger = closer to the camera).
    World,
}

fn parse_units(s: &str) -> Option<Units> {
    match s {
        "px" => Some(Units::Px),
        "world" => Some(Units::World),
        _ => None,
    }
}

/// What `dbini` does with the rim pixels of occluding limbs that integration joined to the
/// surface behind them ([`occlusion_rims`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RimTreatment {
    /// Leave them where integration put them (ECON).
    Keep,
    /// Leave them out of the meshes; the depth maps keep them.
    Drop,
    /// Move them onto their own limb ([`snap_occlusion_rims`]), in the depth maps and the meshes.
    Snap,
}

fn parse_rim_treatment(s: &str) -> Option<RimTreatment> {
    match s {
        "keep" => Some(RimTreatment::Keep),
        "drop" => Some(RimTreatment::Drop),
        "snap" => Some(RimTreatment::Snap),
        _ => None,
    }
}

const RIM_TREATMENT_CHOICES: &str = "must be \"keep\", \"drop\" or \"snap\"";

fn parse_preconditioner(s: &str) -> Option<Preconditioner> {
    match s {
        "jacobi" => Some(Preconditioner::Jacobi),
        "multigrid" => Some(Preconditioner::Multigrid),
        _ => None,
    }
}

/// Both nodes' `units` and `preconditioner` (already validated; an error means a bypassed check).
fn solver_choices(units: &str, preconditioner: &str) -> Result<(Units, Preconditioner), NodeError> {
    let units = parse_units(units).ok_or_else(|| NodeError::invalid("units must be \"px\" or \"world\""))?;
    let preconditioner =
        parse_preconditioner(preconditioner).ok_or_else(|| NodeError::invalid("preconditioner must be \"jacobi\" or \"multigrid\""))?;
    Ok((units, preconditioner))
}

/// IRLS progress as the node's progress, and the run's cancellation as the solver's.
fn irls_monitor<'a>(ctx: &'a NodeContext<'_>) -> impl FnMut(usize, usize, f64) -> Result<(), IntegrationError> + 'a {
    |it: usize, max: usize, energy: f64| {
        ctx.progress(it as f32 / max as f32, &format!("IRLS iteration {it}, energy {energy:.3}"));
        ctx.check_cancelled().map_err(|_| IntegrationError::Cancelled)
    }
}

fn choice_problems(units: &str, preconditioner: &str) -> Vec<ParamProblem> {
    let mut p = Vec::new();
    if parse_units(units).is_none() {
        p.push(ParamProblem::new("units", "must be \"px\" or \"world\""));
    }
    if parse_preconditioner(preconditioner).is_none() {
        p.push(ParamProblem::new("preconditioner", "must be \"jacobi\" or \"multigrid\""));
    }
    p
}

fn settings_problems(k: f64, max_iter: usize, tol: f64, cg_tol: f64, cg_max_iter: usize) -> Vec<ParamProblem> {
    let mut p = Vec::new();
    if !(k.is_finite() && k >= 0.0) {
        p.push(ParamProblem::new("k", "must be finite and ≥ 0"));
    }
    if max_iter == 0 {
        p.push(ParamProblem::new("max_iter", "must be ≥ 1"));
    }
    if !(tol.is_finite() && tol >= 0.0) {
        p.push(ParamProblem::new("tol", "must be finite and ≥ 0"));
    }
    if !(cg_tol.is_finite() && cg_tol > 0.0 && cg_tol < 1.0) {
        p.push(ParamProblem::new("cg_tol", "must be in (0, 1)"));
    }
    if cg_max_iter == 0 {
        p.push(ParamProblem::new("cg_max_iter", "must be ≥ 1"));
    }
    p
}

fn non_negative(p: &mut Vec<ParamProblem>, field: &str, v: f64) {
    if !(v.is_finite() && v >= 0.0) {
        p.push(ParamProblem::new(field, "must be finite and ≥ 0"));
    }
}

fn domain_mask(normal: &NormalMap, mask: Option<&Mask>, what: &str) -> Result<Vec<bool>, NodeError> {
    match mask {
        None => Ok(normal.mask.clone()),
        Some(m) => {
            if (m.width, m.height) != (normal.width, normal.height) {
                return Err(NodeError::invalid(format!(
                    "mask is {}×{} but {what} is {}×{}",
                    m.width, m.height, normal.width, normal.height
                )));
            }
            Ok(m.data.clone())
        }
    }
}

fn gather_normals(grid: &PixelGrid, normal: &NormalMap) -> Vec<[f64; 3]> {
    grid.gather(&normal.normal_in_world).into_iter().map(|n| n.map(|v| v as f64)).collect()
}

fn check_same_size(what: &str, width: u32, height: u32, normal: &NormalMap) -> Result<(), NodeError> {
    if (width, height) != (normal.width, normal.height) {
        return Err(NodeError::invalid(format!(
            "{what} is {width}×{height} but the normal map is {}×{}",
            normal.width, normal.height
        )));
    }
    Ok(())
}

/// Axial pixel depth (growing away from the camera) of a depth map value.
fn to_axial_px(kind: DepthKind, value: f32, scale_px_per_unit: f64) -> Result<f64, NodeError> {
    match kind {
        DepthKind::AxialPx => Ok(value as f64),
        DepthKind::WorldZ => Ok(-(value as f64) * scale_px_per_unit),
        DepthKind::PerspectiveUpToScale => {
            Err(NodeError::invalid("an orthographic depth prior cannot be a perspective depth known up to scale"))
        }
    }
}

/// Output frame positions (x right, y up, z toward the camera) of orthographic pixels.
fn orthographic_positions(grid: &PixelGrid, depth_px: &[f64], scale: f64) -> Vec<[f64; 3]> {
    let (half_w, half_h) = (grid.width as f64 / 2.0, grid.height as f64 / 2.0);
    grid.pixels
        .iter()
        .zip(depth_px)
        .map(|(&(row, col), &d)| {
            [(col as f64 + 0.5 - half_w) / scale, (half_h - (row as f64 + 0.5)) / scale, -d / scale]
        })
        .collect()
}

fn depth_map_from(grid: &PixelGrid, values: &[f64], keep: &[bool], kind: DepthKind) -> DepthMap {
    let mut map = DepthMap::new(grid.width, grid.height, kind);
    for ((&(row, col), &v), &k) in grid.pixels.iter().zip(values).zip(keep) {
        if k {
            map.depth[(row * grid.width + col) as usize] = v as f32;
        }
    }
    map
}

econ_engine::params! {
    /// Params of the `bini` node.
    pub struct BiniParams {
        /// Bilateral sharpness k (the official code's default).
        k: f64 = 2.0,
        /// Most IRLS iterations.
        max_iter: usize = 150,
        /// IRLS stops when the relative energy change is below this.
        tol: f64 = 1e-4,
        /// CG stops at ‖r‖ ≤ cg_tol·‖b‖ in every IRLS iteration.
        cg_tol: f64 = 1e-3,
        /// Most CG iterations per IRLS iteration.
        cg_max_iter: usize = 5000,
        /// Weight λ of the optional depth prior (BiNI's depth-normal fusion).
        lambda_prior: f64 = 1e-4,
        /// CG preconditioner: "jacobi" (the reference's; reproduces its IRLS trajectory and MADE exactly) or
        /// "multigrid" (fewer CG steps, lower final energy, but a different result on DiLiGenT: see README).
        preconditioner: String = "jacobi".to_string(),
        /// Orthographic output units: "px" (depth away from the camera in pixels) or "world" (world Z, width/2 px per unit).
        units: String = "px".to_string(),
        /// Faces with |n̂_z| at or below this are dropped from the mesh (0 keeps all, as the official BiNI).
        min_face_normal_z: f64 = 0.0,
        /// Jacobi path: keep the operator's coefficients in f64 instead of f32 (arithmetic is f64 either way; on
        /// DiLiGenT both give the official IRLS/CG counts and MADE, f32 streams a quarter fewer bytes).
        f64_operator: bool = false,
    }
}

impl Params for BiniParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut p = settings_problems(self.k, self.max_iter, self.tol, self.cg_tol, self.cg_max_iter);
        non_negative(&mut p, "lambda_prior", self.lambda_prior);
        p.extend(choice_problems(&self.units, &self.preconditioner));
        if !(self.min_face_normal_z.is_finite() && (0.0..1.0).contains(&self.min_face_normal_z)) {
            p.push(ParamProblem::new("min_face_normal_z", "must be in [0, 1)"));
        }
        p
    }
}

/// Bilateral normal integration of one normal map.
pub struct BiniNode;

impl Node for BiniNode {
    const KIND: &'static str = "bini";
    // 2: red-black solver (checkerboard pixel numbering, f32 multigrid with over-correction).
    // 3: the Jacobi path runs on the row-span stencil (`stencil.rs`): same IRLS and CG counts
    //    and MADE, dot products summed in another order, so the last bits differ.
    // 4: the stencil's coefficients are f32 by default (`f64_operator`), the diagonal summed
    //    from the stored weights: same counts and MADE on DiLiGenT, last bits differ.
    const VERSION: u32 = 4;
    const DOC: &'static str = "Bilateral normal integration (BiNI, Cao et al. 2022): a depth map and 2.5D mesh from one \
        normal map, orthographic or perspective (log-depth, depth up to scale), optionally fused with a depth prior.";
    type Params = BiniParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<NormalMap>("normal", "world-frame normals (x right, y up, z toward the viewer)"),
            PortSpec::optional::<Mask>("mask", "integration domain; default: the normal map's mask"),
            PortSpec::optional::<Camera>("camera", "perspective intrinsics; default orthographic"),
            PortSpec::optional::<DepthMap>("prior", "depth prior, NaN = none (axial px or world Z; positive depth when perspective)"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<DepthMap>("depth", "integrated depth, NaN outside the mask"),
            PortSpec::required::<Mesh>("mesh", "2.5D mesh, x right, y up, z toward the camera, outward faces"),
            PortSpec::required::<Metrics>("stats", "irls_iterations, cg_iterations, energy, n_pixels"),
        ]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &BiniParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let (units, preconditioner) = solver_choices(&params.units, &params.preconditioner)?;
        let normal = inputs.get::<NormalMap>("normal")?;
        let mask = domain_mask(normal, inputs.get_optional::<Mask>("mask")?, "the normal map")?;
        let camera = inputs.get_optional::<Camera>("camera")?;
        let (projection, half_extent) = match camera.map(|c| (c, c.projection)) {
            None => (Projection::Orthographic, 1.0),
            Some((c, p)) => {
                if (c.width, c.height) != (0, 0) {
                    check_same_size("the camera", c.width, c.height, normal)?;
                }
                match p {
                    econ_types::Projection::Orthographic { half_extent } => (Projection::Orthographic, half_extent as f64),
                    econ_types::Projection::Perspective { fx, fy, cx, cy } => (
                        Projection::Perspective { fx: fx as f64, fy: fy as f64, cx: cx as f64, cy: cy as f64 },
                        1.0,
                    ),
                }
            }
        };
        let perspective = matches!(projection, Projection::Perspective { .. });
        let scale = match units {
            Units::Px => 1.0,
            Units::World => normal.width as f64 / (2.0 * half_extent),
        };
        let world_scale = normal.width as f64 / (2.0 * half_extent);
        let grid = PixelGrid::new(normal.width, normal.height, &mask);
        let field = NormalField::from_world(&grid, &gather_normals(&grid, normal), projection).map_err(node_error)?;
        let prior = match inputs.get_optional::<DepthMap>("prior")? {
            None => None,
            Some(p) => {
                check_same_size("the depth prior", p.width, p.height, normal)?;
                let raw = grid.gather(&p.depth);
                let mut value = Vec::with_capacity(raw.len());
                let mut valid = Vec::with_capacity(raw.len());
                for d in raw {
                    let ok = d.is_finite();
                    let v = if !ok {
                        0.0
                    } else if perspective {
                        if p.kind == DepthKind::WorldZ || d <= 0.0 {
                            return Err(NodeError::invalid("a perspective depth prior must hold positive depths"));
                        }
                        (d as f64).ln()
                    } else {
                        to_axial_px(p.kind, d, world_scale)?
                    };
                    value.push(v);
                    valid.push(ok);
                }
                Some(DepthPrior { value, valid })
            }
        };
        let settings = IrlsSettings {
            k: params.k,
            max_iter: params.max_iter,
            tol: params.tol,
            cg_tol: params.cg_tol,
            cg_max_iter: params.cg_max_iter,
            preconditioner,
            jacobi_f32_operator: !params.f64_operator,
        };
        let mut monitor = irls_monitor(ctx);
        let result = bini(&grid, &field, prior.as_ref().map(|p| (p, params.lambda_prior)), &settings, &mut monitor)
            .map_err(node_error)?;
        let keep = vec![true; grid.n_pixels()];
        let flip = {
            let mean_b: f64 = grid.gather(&normal.normal_in_world).iter().map(|n| n[2] as f64).sum::<f64>();
            if mean_b < 0.0 { Facing::AwayFromCamera } else { Facing::TowardCamera }
        };
        let (depth, positions) = match projection {
            Projection::Perspective { fx, fy, cx, cy } => {
                let depth: Vec<f64> = result.z.iter().map(|z| z.exp()).collect();
                let positions = grid
                    .pixels
                    .iter()
                    .zip(&depth)
                    .map(|(&(row, col), &d)| [(col as f64 - cx) / fx * d, -(row as f64 - cy) / fy * d, -d])
                    .collect::<Vec<_>>();
                (depth_map_from(&grid, &depth, &keep, DepthKind::PerspectiveUpToScale), positions)
            }
            Projection::Orthographic => {
                let positions = orthographic_positions(&grid, &result.z, scale);
                let depth = match units {
                    Units::Px => depth_map_from(&grid, &result.z, &keep, DepthKind::AxialPx),
                    Units::World => {
                        let z: Vec<f64> = result.z.iter().map(|d| -d / scale).collect();
                        depth_map_from(&grid, &z, &keep, DepthKind::WorldZ)
                    }
                };
                (depth, positions)
            }
        };
        let mesh = grid_mesh(&grid, &positions, &keep, flip, params.min_face_normal_z, None);
        let mut stats = Metrics::default();
        stats.insert("irls_iterations", result.iterations() as f64);
        stats.insert("cg_iterations", result.cg_iterations as f64);
        stats.insert("energy", *result.energies.last().unwrap_or(&f64::NAN));
        stats.insert("n_pixels", grid.n_pixels() as f64);
        Ok(Outputs::new().with("depth", depth).with("mesh", mesh).with("stats", stats))
    }
}

econ_engine::params! {
    /// Params of the `dbini` node.
    pub struct DbiniParams {
        /// Bilateral sharpness k (ECON's config uses 4; the paper text says 2).
        k: f64 = 4.0,
        /// Most IRLS iterations.
        max_iter: usize = 150,
        /// IRLS stops when the relative energy change is below this.
        tol: f64 = 1e-4,
        /// CG stops at ‖r‖ ≤ cg_tol·‖b‖ in every IRLS iteration. ECON's Jacobi-CG uses 1e-3;
        /// a residual of 3e-3 after multigrid-CG leaves a smaller error than that (the smooth
        /// modes Jacobi-CG leaves behind are solved), and on the synthetic case gives equal or
        /// lower errors for 40 % of the CG work. Set 1e-3 with `preconditioner: "jacobi"` to
        /// follow the reference step by step.
        cg_tol: f64 = 3e-3,
        /// Most CG iterations per IRLS iteration.
        cg_max_iter: usize = 5000,
        /// λ_d: weight of the body-depth prior on Ω_n ∩ Ω_z (front and back).
        lambda_depth: f64 = 1e-4,
        /// λ_s: weight of front/back agreement on the silhouette ∂Ω_n.
        lambda_silhouette: f64 = 1e-6,
        /// The silhouette term holds only where both normals of a boundary pixel have |n_z| at or below this
        /// (occluding contours, not a skirt's hem or a cuff, whose front and back are apart); 1 = all of ∂Ω_n (ECON).
        silhouette_max_normal_z: f64 = 1.0,
        /// How the silhouette term ties a boundary pixel's depths: "meet" (front = back, ECON) or "bound" (apart by
        /// 0 up to the thickness a smooth contour has up to a pixel inside its outline, 2 (1/|n_z,front| +
        /// 1/|n_z,back|) px: true contours are not pinched, a surface carried away from its contour is pulled back).
        silhouette_rule: String = "meet".to_string(),
        /// Where the clothed silhouette follows the body's (within `far_side_mask_px`), a side that stands more than
        /// this (world units) off the body (in front of the front prior, behind the back one) while the other side
        /// lies within `far_side_near` of its prior is left out of that side's depth map and mesh: a leg below a
        /// skirt's hem whose back integration carried with the hem's depth, which the body then fills. 0 = off.
        far_side_drop: f64 = 0.0,
        /// See `far_side_drop` (world units).
        far_side_near: f64 = 0.04,
        /// See `far_side_drop` (pixels).
        far_side_mask_px: f64 = 3.0,
        /// λ_nB: weight of the back normal term (energy only, as ECON).
        lambda_back_normal: f64 = 1.0,
        /// Prior inflation in world units: front prior moved toward the camera, back prior away (ECON: 0.02).
        thickness: f64 = 0.02,
        /// Scale of a robust (Cauchy) depth prior in world units; 0 = ECON's quadratic prior. With
        /// a scale σ the body's pull on a pixel fades as 1 / (1 + r²/σ²) of the distance r between
        /// the integrated surface and the prior, so loose garments are not dragged onto the body.
        prior_robust_scale: f64 = 0.0,
        /// With a robust prior: pieces of a side that depth jumps larger than this (world units; the change beyond what
        /// the normals predict, as `max_depth_jump`) cut off from the side's largest piece keep the quadratic prior,
        /// since nothing else places them in depth (a shin seen between the other leg and the silhouette). 0 = off.
        detached_prior_jump: f64 = 0.0,
        /// Links touching a pixel with |n_z| below this do not join pieces for `detached_prior_jump` (along a
        /// silhouette both surfaces turn steep and meet, and a one-pixel band there would join a leg to the skirt
        /// beside it). 0 = every link counts.
        detached_min_normal_z: f64 = 0.0,
        /// Drop pixels where the front depth is not in front of the back depth.
        cut_intersection: bool = true,
        /// Units of the output depths and meshes ("px" or "world"; world = width/2 px per unit, 256 at 512²).
        units: String = "world".to_string(),
        /// Faces with |n̂_z| at or below this are dropped (ECON's remove_stretched_faces: 0.2).
        min_face_normal_z: f64 = 0.2,
        /// Also drop faces across depth discontinuities: an edge whose depth change differs from what the normals at
        /// its ends predict by more than this, world units (×256 px at 512²; in px with `units: "px"`). 0 = off (ECON).
        max_depth_jump: f64 = 0.0,
        /// The rim pixels of occluding limbs that integration joined to the surface behind them (a grazing normal
        /// whose inward neighbour lies across a far larger step than it predicts): the one-pixel lips that show as
        /// fins in side views where a limb passes in front of another. "keep" (ECON), "drop" (left out of the
        /// meshes) or "snap" (moved onto their own limb, their inward neighbour's depth plus the step the normals
        /// predict, in the depth maps and the meshes; the faces across the step then go by `min_face_normal_z`).
        occlusion_rims: String = "keep".to_string(),
        /// CG preconditioner: "multigrid" (fast) or "jacobi" (the reference's).
        preconditioner: String = "multigrid".to_string(),
    }
}

impl Params for DbiniParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut p = settings_problems(self.k, self.max_iter, self.tol, self.cg_tol, self.cg_max_iter);
        non_negative(&mut p, "lambda_depth", self.lambda_depth);
        non_negative(&mut p, "lambda_silhouette", self.lambda_silhouette);
        non_negative(&mut p, "far_side_drop", self.far_side_drop);
        non_negative(&mut p, "far_side_near", self.far_side_near);
        non_negative(&mut p, "far_side_mask_px", self.far_side_mask_px);
        non_negative(&mut p, "silhouette_max_normal_z", self.silhouette_max_normal_z);
        non_negative(&mut p, "lambda_back_normal", self.lambda_back_normal);
        non_negative(&mut p, "thickness", self.thickness);
        non_negative(&mut p, "prior_robust_scale", self.prior_robust_scale);
        non_negative(&mut p, "detached_prior_jump", self.detached_prior_jump);
        non_negative(&mut p, "detached_min_normal_z", self.detached_min_normal_z);
        non_negative(&mut p, "max_depth_jump", self.max_depth_jump);
        p.extend(choice_problems(&self.units, &self.preconditioner));
        if !(self.min_face_normal_z.is_finite() && (0.0..1.0).contains(&self.min_face_normal_z)) {
            p.push(ParamProblem::new("min_face_normal_z", "must be in [0, 1)"));
        }
        if parse_rim_treatment(&self.occlusion_rims).is_none() {
            p.push(ParamProblem::new("occlusion_rims", RIM_TREATMENT_CHOICES));
        }
        if parse_silhouette_rule(&self.silhouette_rule).is_none() {
            p.push(ParamProblem::new("silhouette_rule", SILHOUETTE_RULE_CHOICES));
        }
        p
    }
}

const SILHOUETTE_RULE_CHOICES: &str = "must be \"meet\" or \"bound\"";

fn parse_silhouette_rule(name: &str) -> Option<SilhouetteRule> {
    match name {
        "meet" => Some(SilhouetteRule::Meet),
        "bound" => Some(SilhouetteRule::Bound),
        _ => None,
    }
}

/// ECON's two-sided bilateral normal integration.
pub struct DbiniNode;

impl Node for DbiniNode {
    const KIND: &'static str = "dbini";
    // 2: red-black solver (f32 multigrid, two sweeps, over-correction), cg_tol default 3e-3.
    // 3: IRLS damps weights that reverse direction once the energy has risen (limit cycles on
    //    loose outfits); the robust prior starts at 10·tol of the quadratic stage and shifts
    //    the surfaces by the Cauchy-weighted prior offset.
    // 4: the robust prior starts from the converged quadratic stage again (10·tol cost the
    //    poses seed 6 0.2 cm of Chamfer) and shifts by ECON's plain mean offset; only the
    //    damping of VERSION 3 stays.
    // 5: `drop_occlusion_rims` (off by default: then the outputs are VERSION 4's); since
    //    replaced by `occlusion_rims` ("keep" by default, VERSION 4's outputs again; "drop" is
    //    the old `true`; "snap" added).
    const VERSION: u32 = 5;
    const DOC: &'static str = "ECON's d-BiNI: front and back depth integrated jointly from front/back normal maps (both on \
        the front pixel grid, orthographic) with a body-depth prior and silhouette consistency; outputs both depth maps \
        and the two 2.5D meshes.";
    type Params = DbiniParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<NormalMap>("normal_front", "front world-frame normals"),
            PortSpec::required::<NormalMap>("normal_back", "back world-frame normals, mirrored onto the front grid (z < 0)"),
            PortSpec::optional::<Mask>("mask", "clothed silhouette Ω_n; default: the front normal map's mask"),
            PortSpec::required::<DepthMap>("prior_front", "front body depth (axial px or world Z), NaN = none"),
            PortSpec::required::<DepthMap>("prior_back", "back body depth (axial px or world Z), NaN = none"),
            PortSpec::optional::<Mask>("prior_mask", "Ω_z where the priors hold; default: where both are finite"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<DepthMap>("depth_front", "front depth (axial px or world Z per `units`), NaN outside"),
            PortSpec::required::<DepthMap>("depth_back", "back depth (axial px or world Z per `units`), NaN outside"),
            PortSpec::required::<Mesh>("mesh_front", "front 2.5D mesh, outward toward the camera"),
            PortSpec::required::<Mesh>("mesh_back", "back 2.5D mesh, outward away from the camera"),
            PortSpec::required::<Metrics>(
                "stats",
                "irls_iterations, cg_iterations, energy, n_pixels, n_intersecting_px; n_rim_px_front, n_rim_px_back \
                 unless occlusion_rims is keep",
            ),
        ]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &DbiniParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let (units, preconditioner) = solver_choices(&params.units, &params.preconditioner)?;
        let rim_treatment =
            parse_rim_treatment(&params.occlusion_rims).ok_or_else(|| NodeError::invalid(format!("occlusion_rims {RIM_TREATMENT_CHOICES}")))?;
        let silhouette_rule = parse_silhouette_rule(&params.silhouette_rule)
            .ok_or_else(|| NodeError::invalid(format!("silhouette_rule {SILHOUETTE_RULE_CHOICES}")))?;
        let front = inputs.get::<NormalMap>("normal_front")?;
        let back = inputs.get::<NormalMap>("normal_back")?;
        check_same_size("the back normal map", back.width, back.height, front)?;
        let mask = domain_mask(front, inputs.get_optional::<Mask>("mask")?, "the front normal map")?;
        let prior_front = inputs.get::<DepthMap>("prior_front")?;
        let prior_back = inputs.get::<DepthMap>("prior_back")?;
        check_same_size("the front depth prior", prior_front.width, prior_front.height, front)?;
        check_same_size("the back depth prior", prior_back.width, prior_back.height, front)?;
        let prior_mask = inputs.get_optional::<Mask>("prior_mask")?;
        if let Some(m) = prior_mask {
            check_same_size("the prior mask", m.width, m.height, front)?;
        }
        let world_scale = front.width as f64 / 2.0;
        let scale = match units {
            Units::Px => 1.0,
            Units::World => world_scale,
        };
        let thickness_px = params.thickness * world_scale;
        let grid = PixelGrid::new(front.width, front.height, &mask);
        let field_front = NormalField::from_world(&grid, &gather_normals(&grid, front), Projection::Orthographic)
            .map_err(|e| node_error(e).prefixed("front normals: "))?;
        let field_back = NormalField::from_world(&grid, &gather_normals(&grid, back), Projection::Orthographic)
            .map_err(|e| node_error(e).prefixed("back normals: "))?;
        let valid_cells = prior_mask.map(|m| m.data.clone());
        let make_prior = |map: &DepthMap, inflate_px: f64| -> Result<DepthPrior, NodeError> {
            let raw = grid.gather(&map.depth);
            let allowed = valid_cells.as_ref().map(|v| grid.gather(v));
            let mut value = Vec::with_capacity(raw.len());
            let mut valid = Vec::with_capacity(raw.len());
            for (i, d) in raw.into_iter().enumerate() {
                let ok = d.is_finite() && allowed.as_ref().is_none_or(|a| a[i]);
                value.push(if ok { to_axial_px(map.kind, d, world_scale)? + inflate_px } else { 0.0 });
                valid.push(ok);
            }
            Ok(DepthPrior { value, valid })
        };
        let mut p_front = make_prior(prior_front, -thickness_px)?;
        let mut p_back = make_prior(prior_back, thickness_px)?;
        if prior_mask.is_none() {
            for i in 0..grid.n_pixels() {
                let both = p_front.valid[i] && p_back.valid[i];
                p_front.valid[i] = both;
                p_back.valid[i] = both;
            }
        }
        let settings = IrlsSettings {
            k: params.k,
            max_iter: params.max_iter,
            tol: params.tol,
            cg_tol: params.cg_tol,
            cg_max_iter: params.cg_max_iter,
            preconditioner,
            jacobi_f32_operator: false,
        };
        let lambdas = DbiniWeights {
            lambda_depth: params.lambda_depth,
            lambda_silhouette: params.lambda_silhouette,
            silhouette_max_normal_z: params.silhouette_max_normal_z,
            silhouette_rule,
            lambda_back_normal: params.lambda_back_normal,
            prior_robust_px: params.prior_robust_scale * world_scale,
            detached_jump_px: params.detached_prior_jump * world_scale,
            detached_min_normal_z: params.detached_min_normal_z,
        };
        let mut monitor = irls_monitor(ctx);
        let result = dbini(&grid, &field_front, &field_back, &p_front, &p_back, &lambdas, &settings, &mut monitor)
            .map_err(node_error)?;
        let n = grid.n_pixels();
        let (normal_front, normal_back) = (gather_normals(&grid, front), gather_normals(&grid, back));
        fn rim_prior(prior: &DepthPrior) -> RimPrior<'_> {
            RimPrior { depth_px: &prior.value, valid: &prior.valid }
        }
        let (mut z_front, mut z_back) = (result.z[..n].to_vec(), result.z[n..].to_vec());
        // Snapping moves a front rim toward the front camera and a back rim away from it, both
        // away from the other surface; the intersection cut is decided on the snapped depths,
        // where the depth maps and meshes have them.
        let mut n_rim_px = None;
        if rim_treatment == RimTreatment::Snap {
            let rims_front = occlusion_rims(&grid, &z_front, &normal_front, Facing::TowardCamera, rim_prior(&p_front));
            let rims_back = occlusion_rims(&grid, &z_back, &normal_back, Facing::AwayFromCamera, rim_prior(&p_back));
            let n_front = snap_occlusion_rims(&grid, &mut z_front, &normal_front, Facing::TowardCamera, &rims_front);
            let n_back = snap_occlusion_rims(&grid, &mut z_back, &normal_back, Facing::AwayFromCamera, &rims_back);
            n_rim_px = Some((n_front, n_back));
        }
        let (z_front, z_back) = (&z_front[..], &z_back[..]);
        let intersecting: Vec<bool> = z_front.iter().zip(z_back).map(|(f, b)| f >= b).collect();
        let n_intersecting = intersecting.iter().filter(|&&x| x).count();
        let keep: Vec<bool> = if params.cut_intersection {
            intersecting.iter().map(|&x| !x).collect()
        } else {
            vec![true; n]
        };
        // Per side: the pixels off the body where the other side is on it go too.
        let (mut keep_front_side, mut keep_back_side) = (keep.clone(), keep.clone());
        let mut n_far_side = None;
        if params.far_side_drop > 0.0 {
            let rule = FarSide {
                far_px: params.far_side_drop * world_scale,
                near_px: params.far_side_near * world_scale,
                mask_tolerance_px: params.far_side_mask_px,
            };
            let (far_front, far_back) = far_side_pixels(&grid, z_front, z_back, &p_front, &p_back, rule);
            for (k, far) in keep_front_side.iter_mut().zip(&far_front) {
                *k &= !far;
            }
            for (k, far) in keep_back_side.iter_mut().zip(&far_back) {
                *k &= !far;
            }
            n_far_side = Some((far_front.iter().filter(|&&f| f).count(), far_back.iter().filter(|&&f| f).count()));
        }
        let depth_out = |z: &[f64], keep: &[bool]| match units {
            Units::Px => depth_map_from(&grid, z, keep, DepthKind::AxialPx),
            Units::World => {
                let world_z: Vec<f64> = z.iter().map(|d| -d / scale).collect();
                depth_map_from(&grid, &world_z, keep, DepthKind::WorldZ)
            }
        };
        fn jumps(normal: &[[f64; 3]], max_jump: f64) -> Option<DepthJumps<'_>> {
            (max_jump > 0.0).then_some(DepthJumps { normal, max_jump })
        }
        let without_rims = |z: &[f64], normal: &[[f64; 3]], facing: Facing, prior: &DepthPrior, keep: &[bool]| -> (Vec<bool>, usize) {
            if rim_treatment != RimTreatment::Drop {
                return (keep.to_vec(), 0);
            }
            let rims = occlusion_rims(&grid, z, normal, facing, rim_prior(prior));
            let n_rims = rims.iter().filter(|&&r| r).count();
            (keep.iter().zip(rims).map(|(&k, rim)| k && !rim).collect(), n_rims)
        };
        let (keep_front, n_dropped_front) = without_rims(z_front, &normal_front, Facing::TowardCamera, &p_front, &keep_front_side);
        let (keep_back, n_dropped_back) = without_rims(z_back, &normal_back, Facing::AwayFromCamera, &p_back, &keep_back_side);
        if rim_treatment == RimTreatment::Drop {
            n_rim_px = Some((n_dropped_front, n_dropped_back));
        }
        let mesh_front = grid_mesh(
            &grid,
            &orthographic_positions(&grid, z_front, scale),
            &keep_front,
            Facing::TowardCamera,
            params.min_face_normal_z,
            jumps(&normal_front, params.max_depth_jump),
        );
        let mesh_back = grid_mesh(
            &grid,
            &orthographic_positions(&grid, z_back, scale),
            &keep_back,
            Facing::AwayFromCamera,
            params.min_face_normal_z,
            jumps(&normal_back, params.max_depth_jump),
        );
        let mut stats = Metrics::default();
        stats.insert("irls_iterations", result.iterations() as f64);
        stats.insert("cg_iterations", result.cg_iterations as f64);
        stats.insert("energy", *result.energies.last().unwrap_or(&f64::NAN));
        stats.insert("n_pixels", n as f64);
        stats.insert("n_intersecting_px", n_intersecting as f64);
        if let Some((n_front, n_back)) = n_far_side {
            stats.insert("n_far_side_px_front", n_front as f64);
            stats.insert("n_far_side_px_back", n_back as f64);
        }
        if let Some((n_front, n_back)) = n_rim_px {
            stats.insert("n_rim_px_front", n_front as f64);
            stats.insert("n_rim_px_back", n_back as f64);
        }
        Ok(Outputs::new()
            .with("depth_front", depth_out(z_front, &keep_front_side))
            .with("depth_back", depth_out(z_back, &keep_back_side))
            .with("mesh_front", mesh_front)
            .with("mesh_back", mesh_back)
            .with("stats", stats))
    }
}

trait Prefixed {
    fn prefixed(self, prefix: &str) -> Self;
}
impl Prefixed for NodeError {
    fn prefixed(self, prefix: &str) -> Self {
        match self {
            NodeError::InvalidInput(m) => NodeError::InvalidInput(format!("{prefix}{m}")),
            other => other,
        }
    }
}

/// Which offset the absolute error uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AbsoluteOffset {
    /// The estimate as it is (absolute only for methods that see a prior).
    AsIs,
    /// Shifted per side by `mean(prior − estimate)` over the prior's pixels (needs the prior inputs).
    Prior,
}

econ_engine::params! {
    /// Params of `eval.depth_error`.
    pub struct DepthErrorParams {
        /// Offset convention of the absolute errors: "as_is" or "prior".
        absolute_offset: String = "as_is".to_string(),
    }
}
impl Params for DepthErrorParams {
    fn validate(&self) -> Vec<ParamProblem> {
        match AbsoluteOffset::parse(&self.absolute_offset) {
            Some(_) => vec![],
            None => vec![ParamProblem::new("absolute_offset", "must be \"as_is\" or \"prior\"")],
        }
    }
}

impl AbsoluteOffset {
    fn parse(s: &str) -> Option<Self> {
        match s {
            "as_is" => Some(AbsoluteOffset::AsIs),
            "prior" => Some(AbsoluteOffset::Prior),
            _ => None,
        }
    }
}

/// Depth errors against ground truth (bini.md §5.2 conventions).
pub struct DepthErrorNode;

fn axial(map: &DepthMap) -> Result<Vec<f64>, NodeError> {
    match map.kind {
        DepthKind::AxialPx => Ok(map.depth.iter().map(|&v| v as f64).collect()),
        DepthKind::WorldZ => {
            let s = map.width as f64 / 2.0;
            Ok(map.depth.iter().map(|&v| -(v as f64) * s).collect())
        }
        DepthKind::PerspectiveUpToScale => Err(NodeError::invalid("depth errors need absolute (axial or world) depths")),
    }
}

impl Node for DepthErrorNode {
    const KIND: &'static str = "eval.depth_error";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Depth errors in pixels against ground truth over the pixels where both are defined, front \
        and (optionally) back pooled: absolute MAE/RMSE (as-is or prior-offset) and offset-free MAE/RMSE (per side \
        shifted by mean(gt − estimate)), plus the count of pixels where front ≥ back.";
    type Params = DepthErrorParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<DepthMap>("depth_front", "estimate (axial px or world Z)"),
            PortSpec::required::<DepthMap>("gt_front", "ground truth"),
            PortSpec::optional::<DepthMap>("depth_back", "back estimate"),
            PortSpec::optional::<DepthMap>("gt_back", "back ground truth"),
            PortSpec::optional::<DepthMap>("prior_front", "prior, for absolute_offset = prior"),
            PortSpec::optional::<DepthMap>("prior_back", "prior, for absolute_offset = prior"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Metrics>(
            "metrics",
            "mae_px, rmse_px, mae_offset_free_px, rmse_offset_free_px, n_px, n_front_behind_back_px",
        )]
    }
    fn run(&self, _: &NodeContext<'_>, params: &DepthErrorParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let mut sides = vec![("front", inputs.get::<DepthMap>("depth_front")?, inputs.get::<DepthMap>("gt_front")?)];
        match (inputs.get_optional::<DepthMap>("depth_back")?, inputs.get_optional::<DepthMap>("gt_back")?) {
            (Some(e), Some(g)) => sides.push(("back", e, g)),
            (None, None) => {}
            _ => return Err(NodeError::invalid("depth_back and gt_back come together")),
        }
        let (mut abs_sum, mut abs_sq, mut free_sum, mut free_sq, mut count) = (0.0, 0.0, 0.0, 0.0, 0usize);
        let mut estimates = Vec::new();
        for (name, est_map, gt_map) in sides {
            if (est_map.width, est_map.height) != (gt_map.width, gt_map.height) {
                return Err(NodeError::invalid(format!("{name}: estimate and ground truth differ in size")));
            }
            let est = axial(est_map)?;
            let gt = axial(gt_map)?;
            let both: Vec<usize> = (0..est.len()).filter(|&i| est[i].is_finite() && gt[i].is_finite()).collect();
            if both.is_empty() {
                return Err(NodeError::invalid(format!("{name}: no pixel has both an estimate and ground truth")));
            }
            let mode = AbsoluteOffset::parse(&params.absolute_offset)
                .ok_or_else(|| NodeError::invalid("absolute_offset must be \"as_is\" or \"prior\""))?;
            let abs_offset = match mode {
                AbsoluteOffset::AsIs => 0.0,
                AbsoluteOffset::Prior => {
                    let prior_map = inputs
                        .get_optional::<DepthMap>(&format!("prior_{name}"))?
                        .ok_or_else(|| NodeError::invalid(format!("absolute_offset = prior needs prior_{name}")))?;
                    let prior = axial(prior_map)?;
                    let pick: Vec<usize> =
                        (0..est.len()).filter(|&i| est[i].is_finite() && prior.get(i).is_some_and(|p| p.is_finite())).collect();
                    if pick.is_empty() {
                        return Err(NodeError::invalid(format!("{name}: the prior covers no estimated pixel")));
                    }
                    pick.iter().map(|&i| prior[i] - est[i]).sum::<f64>() / pick.len() as f64
                }
            };
            let free_offset = both.iter().map(|&i| gt[i] - est[i]).sum::<f64>() / both.len() as f64;
            for &i in &both {
                let a = (est[i] + abs_offset - gt[i]).abs();
                let f = (est[i] + free_offset - gt[i]).abs();
                abs_sum += a;
                abs_sq += a * a;
                free_sum += f;
                free_sq += f * f;
            }
            count += both.len();
            estimates.push(est);
        }
        let n = count as f64;
        let mut m = Metrics::default();
        m.insert("mae_px", abs_sum / n);
        m.insert("rmse_px", (abs_sq / n).sqrt());
        m.insert("mae_offset_free_px", free_sum / n);
        m.insert("rmse_offset_free_px", (free_sq / n).sqrt());
        m.insert("n_px", n);
        if let [f, b] = &estimates[..] {
            let behind = f.iter().zip(b).filter(|(f, b)| f.is_finite() && b.is_finite() && f >= b).count();
            m.insert("n_front_behind_back_px", behind as f64);
        }
        Ok(Outputs::new().with("metrics", m))
    }
}

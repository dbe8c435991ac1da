//! A floor under open hems: where the clothed front and back surfaces both end at the same
//! image row far apart in depth (a skirt's or a coat's lower edge), Poisson would close the gap
//! with a smooth cap that sags along the legs. A flat floor of small horizontal tiles between the
//! two edges, facing down, closes it where the clothing ends instead.

use econ_engine::{Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec};
use econ_types::{Camera, DepthMap, Mesh, Projection};

use crate::cut::check_front_grid_maps;
use crate::error::GeometryError;
use crate::topology::DisjointSets;

/// Thresholds of [`hem_floor`], in world units.
#[derive(Debug, Clone, Copy)]
pub struct HemRule {
    /// Front and back edges must lie farther apart than this along the view axis.
    pub min_gap: f64,
    /// A surface ends at a pixel when the pixel below is outside it or steps away from it by
    /// more than this (the leg behind a skirt's front).
    pub max_step: f64,
    /// At least one of the two edges must lie farther than this off the body (or where the body
    /// is absent): crossed feet end on one row far apart too, but on the body.
    pub body_margin: f64,
    /// Where the body's silhouette ends within this of the edge's row (world units), the edge
    /// is the bottom of a foot, not a hem: striding feet end on one row far apart too.
    pub sole_margin: f64,
    /// A hem runs across at least this many world units of adjacent columns (edges in
    /// neighbouring columns at most two rows apart); shorter runs are where limbs cross.
    pub min_width: f64,
}

/// The body's renders [`hem_floor`] compares the edges with (world Z on the front grid).
pub struct BodyDepths<'a> {
    pub front: &'a DepthMap,
    pub back: &'a DepthMap,
}

/// The floor tiles (two triangles each, normals −y) for the open hems of `front`/`back`
/// (clothed depths, world Z on the front pixel grid of ECON's orthographic frame, NaN outside).
/// Per column, a front edge and a back edge at most one row apart and more than `min_gap` apart
/// in depth, one of them more than `body_margin` off the body and neither within `sole_margin`
/// of where the body's silhouette ends (a foot), in a run at least `min_width` wide across
/// adjacent columns, get tiles one pixel square between them, at the lower edge's height,
/// except where a surface continues below both edges (a leg through the hem): its depth span
/// stays open.
pub fn hem_floor(front: &DepthMap, back: &DepthMap, body: &BodyDepths<'_>, rule: HemRule) -> Result<Mesh, GeometryError> {
    let width = check_front_grid_maps(&[
        ("cloth_front", front),
        ("cloth_back", back),
        ("body_front", body.front),
        ("body_back", body.back),
    ])?;
    let height = width;
    let half_extent = match Camera::orthographic(width).projection {
        Projection::Orthographic { half_extent } => half_extent as f64,
        _ => unreachable!("an orthographic camera"),
    };
    // Pixel (i, j)'s centre in the world frame (x right, y up), as the renders and d-BiNI place it.
    let px = 2.0 * half_extent / height as f64;
    let x_of = |i: usize| (i as f64 + 0.5) * px - half_extent * width as f64 / height as f64;
    let y_of = |j: usize| half_extent - (j as f64 + 0.5) * px;
    let (w, h) = (width as usize, height as usize);
    let at = |map: &DepthMap, i: usize, j: usize| -> f64 { if j < h { map.depth[j * w + i] as f64 } else { f64::NAN } };
    // Does the surface end below (i, j)? `away` is the sign of a step away from its camera.
    let ends_below = |map: &DepthMap, i: usize, j: usize, away: f64| {
        let (here, below) = (at(map, i, j), at(map, i, j + 1));
        here.is_finite() && (!below.is_finite() || away * (below - here) > rule.max_step)
    };
    let mut mesh = Mesh::default();
    let mut tile = |x: f64, y: f64, z: f64| {
        let (x0, x1, z0, z1) = ((x - 0.5 * px) as f32, (x + 0.5 * px) as f32, (z - 0.5 * px) as f32, (z + 0.5 * px) as f32);
        let base = mesh.positions.len() as u32;
        let y = y as f32;
        mesh.positions.extend([[x0, y, z0], [x1, y, z0], [x1, y, z1], [x0, y, z1]]);
        mesh.triangles.push([base, base + 1, base + 2]);
        mesh.triangles.push([base, base + 2, base + 3]);
    };
    let body_at = |i: usize, j: usize| j < h && body.front.depth[j * w + i].is_finite();
    let sole_rows = (rule.sole_margin / px).ceil() as usize;
    // The body's silhouette ends (a sole) in column `i` within `sole_rows` of row `j`.
    let sole_near = |i: usize, j: usize| (j.saturating_sub(sole_rows)..=(j + sole_rows).min(h - 1)).any(|b| body_at(i, b) && !body_at(i, b + 1));
    // The open edges: (column, row, front Z, back Z).
    let mut edges: Vec<(usize, usize, f64, f64)> = Vec::new();
    for i in 0..w {
        for jf in 0..h {
            // Front edge: the surface below steps away from the front camera (smaller Z).
            if !ends_below(front, i, jf, -1.0) {
                continue;
            }
            for jb in jf.saturating_sub(1)..=(jf + 1).min(h - 1) {
                // Back edge: the surface below steps toward the front camera (larger Z).
                if !ends_below(back, i, jb, 1.0) {
                    continue;
                }
                let (z_front, z_back) = (at(front, i, jf), at(back, i, jb));
                if z_front - z_back <= rule.min_gap {
                    continue;
                }
                // Comparisons with NaN (no body there) are false: an edge off the body is loose.
                let tight_front = z_front - at(body.front, i, jf) <= rule.body_margin;
                let tight_back = at(body.back, i, jb) - z_back <= rule.body_margin;
                if tight_front && tight_back {
                    continue;
                }
                let j = jf.max(jb);
                if sole_near(i, j) {
                    continue;
                }
                edges.push((i, j, z_front, z_back));
                break;
            }
        }
    }
    // Runs of edges across adjacent columns (union-find over column neighbours two rows apart).
    let mut runs = DisjointSets::new(edges.len());
    let mut column_start = 0; // first edge of the previous column
    for e in 0..edges.len() {
        let (i, j, _, _) = edges[e];
        while edges[column_start].0 + 1 < i {
            column_start += 1;
        }
        for f in column_start..e {
            if edges[f].0 + 1 == i && edges[f].1.abs_diff(j) <= 2 {
                runs.union(e as u32, f as u32);
            }
        }
    }
    let mut columns_of_run: std::collections::HashMap<u32, std::collections::BTreeSet<usize>> = Default::default();
    for (e, edge) in edges.iter().enumerate() {
        columns_of_run.entry(runs.find(e as u32)).or_default().insert(edge.0);
    }
    let min_columns = (rule.min_width / px).ceil() as usize;
    for e in 0..edges.len() {
        if columns_of_run[&runs.find(e as u32)].len() < min_columns {
            continue;
        }
        let (i, j, z_front, z_back) = edges[e];
        // A surface through the hem (a leg) keeps its span open.
        let (leg_front, leg_back) = (at(front, i, j + 1), at(back, i, j + 1));
        let leg = (leg_front.is_finite() && leg_back.is_finite()).then_some((leg_back - px, leg_front + px));
        let n_tiles = ((z_front - z_back) / px).floor() as usize;
        for k in 0..n_tiles {
            let z = z_back + (k as f64 + 0.5) * px;
            if leg.is_some_and(|(lo, hi)| z > lo && z < hi) {
                continue;
            }
            tile(x_of(i), y_of(j), z);
        }
    }
    Ok(mesh)
}

econ_engine::params! {
    /// Params of `mesh.hem_floor`.
    pub struct HemFloorParams {
        /// Front and back edges farther apart than this along the view axis are an open hem
        /// (world units; 0.04 = 10 px at 512²).
        min_gap: f64 = 0.04,
        /// A surface ends where the pixel below leaves it or steps away by more than this (world
        /// units).
        max_step: f64 = 0.04,
        /// One of the two edges must lie farther than this off the body's render, or off the
        /// body altogether (world units; crossed feet end on one row far apart too).
        body_margin: f64 = 0.02,
        /// An edge within this of the body silhouette's lower end is a foot's sole, not a hem
        /// (world units; 0.016 = 4 px at 512²).
        sole_margin: f64 = 0.016,
        /// A hem runs across at least this width of adjacent columns (world units; 0.03 ≈ 8 px
        /// at 512²); narrower runs are where limbs cross.
        min_width: f64 = 0.03,
    }
}
impl Params for HemFloorParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = vec![];
        for (field, value) in [
            ("min_gap", self.min_gap),
            ("max_step", self.max_step),
            ("body_margin", self.body_margin),
            ("sole_margin", self.sole_margin),
            ("min_width", self.min_width),
        ] {
            if !(value.is_finite() && value > 0.0) {
                problems.push(ParamProblem::new(field, "must be finite and > 0"));
            }
        }
        problems
    }
}

/// `mesh.hem_floor`: a flat floor under open hems (not in ECON).
pub struct HemFloorNode;
impl Node for HemFloorNode {
    const KIND: &'static str = "mesh.hem_floor";
    const VERSION: u32 = 2;
    const DOC: &'static str = "Tiles a flat, downward-facing floor between the clothed front and back surfaces where both end \
        at the same row far apart in depth (a skirt's hem), so Poisson closes the clothing there instead of with a cap \
        sagging along the legs (not in ECON).";
    type Params = HemFloorParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<DepthMap>("cloth_front", "clothed front depth, world Z on the front grid (d-BiNI)"),
            PortSpec::required::<DepthMap>("cloth_back", "clothed back depth, world Z on the front grid (d-BiNI)"),
            PortSpec::required::<DepthMap>("body_front", "the body's front render depth, world Z"),
            PortSpec::required::<DepthMap>("body_back", "the body's back render depth, world Z on the front grid"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Mesh>("mesh", "the floor tiles (may be empty)")]
    }
    fn run(&self, _: &NodeContext<'_>, params: &HemFloorParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let front = inputs.get::<DepthMap>("cloth_front")?;
        let back = inputs.get::<DepthMap>("cloth_back")?;
        let body = BodyDepths { front: inputs.get::<DepthMap>("body_front")?, back: inputs.get::<DepthMap>("body_back")? };
        let rule = HemRule {
            min_gap: params.min_gap,
            max_step: params.max_step,
            body_margin: params.body_margin,
            sole_margin: params.sole_margin,
            min_width: params.min_width,
        };
        let floor = hem_floor(front, back, &body, rule).map_err(|e| NodeError::invalid(e.to_string()))?;
        Ok(Outputs::new().with("mesh", floor))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use econ_types::DepthKind;

    const RULE: HemRule = HemRule { min_gap: 0.04, max_step: 0.04, body_margin: 0.02, sole_margin: 0.016, min_width: 0.03 };

    /// A 64² scene: a skirt (front Z 0.2, back −0.2) over rows 10–30, columns 10–40, with a leg
    /// (front 0.05, back −0.05) below it in columns 20–24, rows 31–50, whose last rows close
    /// (gap 0.07, then 0.03, as a contour does); a tight sleeve (front 0.01, back −0.01) in
    /// rows 40–45, columns 50–60.
    fn scene() -> (DepthMap, DepthMap) {
        scene_with(false)
    }

    /// With `crossed_feet`, also two feet in columns 45–55: the front one (front 0.1, back 0.05)
    /// ends on row 60, the rear one (front −0.05, back −0.1) behind it on the same row, so the
    /// front view ends on the front foot and the back view on the rear one.
    fn scene_with(crossed_feet: bool) -> (DepthMap, DepthMap) {
        let n = 64;
        let mut front = DepthMap::new(n, n, DepthKind::WorldZ);
        let mut back = DepthMap::new(n, n, DepthKind::WorldZ);
        let mut set = |rows: std::ops::Range<usize>, cols: std::ops::Range<usize>, f: f32, b: f32| {
            for j in rows {
                for i in cols.clone() {
                    front.depth[j * n as usize + i] = f;
                    back.depth[j * n as usize + i] = b;
                }
            }
        };
        set(10..31, 10..41, 0.2, -0.2);
        set(31..51, 20..25, 0.05, -0.05);
        set(49..50, 20..25, 0.035, -0.035);
        set(50..51, 20..25, 0.015, -0.015);
        set(40..46, 50..61, 0.01, -0.01);
        if crossed_feet {
            set(52..61, 45..56, 0.1, -0.1);
        }
        (front, back)
    }

    /// The body under the scene: absent under the skirt's sides and its hem, the leg's own
    /// depths in the leg, and with `crossed_feet` the feet's outer depths.
    fn body(crossed_feet: bool) -> (DepthMap, DepthMap) {
        let (mut front, mut back) = (DepthMap::new(64, 64, DepthKind::WorldZ), DepthMap::new(64, 64, DepthKind::WorldZ));
        for j in 10..51 {
            for i in 20..25 {
                front.depth[j * 64 + i] = 0.05;
                back.depth[j * 64 + i] = -0.05;
            }
        }
        if crossed_feet {
            for j in 52..61 {
                for i in 45..56 {
                    front.depth[j * 64 + i] = 0.1;
                    back.depth[j * 64 + i] = -0.1;
                }
            }
        }
        (front, back)
    }

    fn floor(front: &DepthMap, back: &DepthMap, crossed_feet: bool) -> Result<Mesh, GeometryError> {
        let (body_front, body_back) = body(crossed_feet);
        hem_floor(front, back, &BodyDepths { front: &body_front, back: &body_back }, RULE)
    }

    #[test]
    fn the_floor_spans_the_hem_facing_down_and_leaves_the_leg_and_the_sleeve_alone() {
        let (front, back) = scene();
        let floor = floor(&front, &back, false).unwrap();
        let px = 2.0 / 64.0;
        let y_hem = 1.0 - 30.5 * px;
        assert!(!floor.triangles.is_empty());
        // All tiles at the hem's height, inside the skirt's columns and depth span.
        for p in &floor.positions {
            assert!((p[1] as f64 - y_hem).abs() < 1e-6, "tile at y {}", p[1]);
            let column = (p[0] as f64 + 1.0) / px;
            assert!((9.5..41.5).contains(&column), "tile in column {column}");
            assert!(p[2] >= -0.2 - 1e-6 && p[2] <= 0.2 + 1e-6, "tile at z {}", p[2]);
        }
        // Every face points down.
        for t in &floor.triangles {
            let [a, b, c] = t.map(|v| floor.positions[v as usize]);
            let (e1, e2) = ([b[0] - a[0], b[2] - a[2]], [c[0] - a[0], c[2] - a[2]]);
            // y of (b − a) × (c − a) with both edges in the y = const plane.
            let ny = e1[1] * e2[0] - e1[0] * e2[1];
            assert!(ny < 0.0, "face normal y {ny}");
        }
        // The leg's span stays open: no tile centre in the leg's columns between its depths.
        for quad in floor.positions.chunks(4) {
            let x = (quad[0][0] + quad[1][0]) as f64 / 2.0;
            let z = (quad[0][2] + quad[2][2]) as f64 / 2.0;
            let column = ((x + 1.0) / px).floor() as usize;
            if (20..25).contains(&column) {
                assert!(!(-0.05..=0.05).contains(&z), "tile inside the leg at column {column}, z {z}");
            }
        }
        // The skirt's 31 columns are covered, about 0.4 / px tiles each (fewer in the leg's).
        let n_tiles = floor.triangles.len() / 2;
        let per_column = (0.4 / px).floor() as usize;
        assert!(n_tiles > 26 * per_column && n_tiles <= 31 * per_column, "{n_tiles} tiles");
    }

    #[test]
    fn surfaces_that_meet_or_lack_a_partner_get_no_floor() {
        let (front, mut back) = scene();
        // Only the tight sleeve and the leg: nothing to close.
        for j in 10..31 {
            for i in 10..41 {
                back.depth[j * 64 + i] = f32::NAN;
            }
        }
        let floor = floor(&front, &back, false).unwrap();
        assert!(floor.triangles.is_empty(), "{} faces", floor.triangles.len());
    }

    #[test]
    fn crossed_feet_on_the_body_get_no_floor_but_the_skirt_keeps_its_own() {
        let (front, back) = scene_with(true);
        let with_feet = floor(&front, &back, true).unwrap();
        let (front, back) = scene();
        let without = floor(&front, &back, false).unwrap();
        assert_eq!(with_feet.triangles.len(), without.triangles.len(), "the feet add no floor");
        // Off the body, the same feet would be closed like a hem.
        let (front, back) = scene_with(true);
        let off_body = floor(&front, &back, false).unwrap();
        assert!(off_body.triangles.len() > without.triangles.len());
    }

    #[test]
    fn feet_where_the_body_ends_get_no_floor_even_off_the_bodys_depth() {
        // The body's silhouette ends on the feet's row, but its depths are far from the
        // clothed ones (a loose shoe, a body placed a little off): the sole rule still holds.
        let (front, back) = scene_with(true);
        let (mut body_front, mut body_back) = body(false);
        for j in 52..61 {
            for i in 45..56 {
                body_front.depth[j * 64 + i] = 0.0;
                body_back.depth[j * 64 + i] = 0.0;
            }
        }
        let with_feet = hem_floor(&front, &back, &BodyDepths { front: &body_front, back: &body_back }, RULE).unwrap();
        let (front, back) = scene();
        let without = floor(&front, &back, false).unwrap();
        assert_eq!(with_feet.triangles.len(), without.triangles.len());
    }

    #[test]
    fn runs_narrower_than_min_width_get_no_floor() {
        // At 64² a column is 0.03125 wide: the skirt's 31 columns pass 0.2 (7 columns), the
        // feet's 11 columns off the body pass too, and 0.4 (13 columns) leaves only the skirt.
        let (front, back) = scene_with(true);
        let (body_front, body_back) = body(false);
        let count = |min_width: f64| {
            hem_floor(&front, &back, &BodyDepths { front: &body_front, back: &body_back }, HemRule { min_width, ..RULE })
                .unwrap()
                .triangles
                .len()
        };
        let (skirt_front, skirt_back) = scene();
        let skirt_only = floor(&skirt_front, &skirt_back, false).unwrap().triangles.len();
        assert!(count(0.2) > skirt_only);
        assert_eq!(count(0.4), skirt_only);
        assert_eq!(count(1.5), 0, "no run is 48 columns wide");
    }

    #[test]
    fn mismatched_maps_are_an_error() {
        let (front, _) = scene();
        let back = DepthMap::new(32, 32, DepthKind::WorldZ);
        assert!(floor(&front, &back, false).is_err());
    }
}

//! Iso-polygons of one grid cell, decided face by face so that neighbouring cells agree.
//!
//! Each cube face contributes oriented segments between its edge crossings; ambiguous faces
//! (four crossings) are resolved with the asymptotic decider, which only looks at that face's
//! four values, so both cells sharing a face make the same choice. The segments of a cell
//! close into loops; every loop becomes one polygon whose normal points toward larger values.
//! Together the loops form a closed, oriented 2-manifold.

/// Corners are numbered `x + 2y + 4z`. Faces list their corners counter-clockwise seen from
/// outside the cube.
const FACES: [[[u8; 3]; 4]; 6] = [
    [[1, 0, 0], [1, 1, 0], [1, 1, 1], [1, 0, 1]],
    [[0, 0, 0], [0, 0, 1], [0, 1, 1], [0, 1, 0]],
    [[0, 1, 0], [0, 1, 1], [1, 1, 1], [1, 1, 0]],
    [[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]],
    [[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
    [[0, 0, 0], [0, 1, 0], [1, 1, 0], [1, 0, 0]],
];

fn corner_index(c: [u8; 3]) -> usize {
    (c[0] + 2 * c[1] + 4 * c[2]) as usize
}

/// Local edge id `axis * 4 + u + 2 v` (u, v: the other two coordinates in increasing axis order).
pub(crate) fn edge_id(a: [u8; 3], b: [u8; 3]) -> u8 {
    let axis = (0..3).find(|&k| a[k] != b[k]).unwrap_or(0);
    let others: Vec<u8> = (0..3).filter(|&k| k != axis).map(|k| a[k]).collect();
    axis as u8 * 4 + others[0] + 2 * others[1]
}

/// The lower corner (coordinates) and axis of a local edge.
pub(crate) fn edge_start(edge: u8) -> ([i32; 3], usize) {
    let axis = (edge / 4) as usize;
    let u = (edge & 1) as i32;
    let v = ((edge >> 1) & 1) as i32;
    let start = match axis {
        0 => [0, u, v],
        1 => [u, 0, v],
        _ => [u, v, 0],
    };
    (start, axis)
}

/// Loops of local edge ids for a cell with corner values `values` (index `x + 2y + 4z`).
/// A corner is outside when its value is `>= iso`.
pub(crate) fn cell_loops(values: &[f32; 8], iso: f32, loops: &mut Vec<Vec<u8>>) {
    loops.clear();
    let mut next = [u8::MAX; 12];
    for face in &FACES {
        let f: [f32; 4] = std::array::from_fn(|k| values[corner_index(face[k])] - iso);
        let pos: [bool; 4] = std::array::from_fn(|k| f[k] >= 0.0);
        let edge = |k: usize| edge_id(face[k % 4], face[(k + 1) % 4]);
        let n_crossings = (0..4).filter(|&k| pos[k] != pos[(k + 1) % 4]).count();
        match n_crossings {
            2 => {
                let a = (0..4).find(|&k| !pos[k] && pos[(k + 1) % 4]).unwrap_or(0);
                let b = (0..4).find(|&k| pos[k] && !pos[(k + 1) % 4]).unwrap_or(0);
                next[edge(b) as usize] = edge(a);
            }
            4 => {
                let saddle = (f[0] * f[2] - f[1] * f[3]) / (f[0] + f[2] - f[1] - f[3]);
                let centre_outside = saddle >= 0.0;
                for k in 0..4 {
                    let prev = (k + 3) % 4;
                    if pos[k] && !centre_outside {
                        // Outside corners are cut off one by one.
                        next[edge(k) as usize] = edge(prev);
                    } else if !pos[k] && centre_outside {
                        next[edge(prev) as usize] = edge(k);
                    }
                }
            }
            _ => {}
        }
    }
    let mut used = [false; 12];
    for start in 0..12u8 {
        if next[start as usize] == u8::MAX || used[start as usize] {
            continue;
        }
        let mut lp = Vec::with_capacity(6);
        let mut e = start;
        while !used[e as usize] && next[e as usize] != u8::MAX {
            used[e as usize] = true;
            lp.push(e);
            e = next[e as usize];
        }
        loops.push(lp);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_configs_close(iso: f32) {
        let mut loops = Vec::new();
        for config in 0u32..256 {
            // Values ±1 with a slight asymmetry so saddles are decided.
            let values: [f32; 8] = std::array::from_fn(|k| if config >> k & 1 == 1 { 1.0 + 0.1 * k as f32 } else { -1.0 - 0.05 * k as f32 });
            cell_loops(&values, iso, &mut loops);
            let n_crossing_edges = (0..12u8)
                .filter(|&e| {
                    let (s, axis) = edge_start(e);
                    let mut t = s;
                    t[axis] = 1;
                    let ci = |c: [i32; 3]| (c[0] + 2 * c[1] + 4 * c[2]) as usize;
                    (values[ci(s)] >= iso) != (values[ci(t)] >= iso)
                })
                .count();
            let n_loop_edges: usize = loops.iter().map(|l| l.len()).sum();
            assert_eq!(n_loop_edges, n_crossing_edges, "config {config}: every crossing is on exactly one loop");
            assert!(loops.iter().all(|l| l.len() >= 3), "config {config}: loops are polygons");
        }
    }

    #[test]
    fn every_corner_configuration_gives_closed_loops_through_every_crossing() {
        all_configs_close(0.0);
    }
}

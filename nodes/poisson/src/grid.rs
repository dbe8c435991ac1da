//! Block-sparse node grids of one octree level: 8³-node blocks found through a hash map.
//!
//! A level-`L` grid has nodes `0..=2^L` per axis (node `i` sits at `i / 2^L` in the unit
//! cube). Fields are plain `Vec<f32>` indexed by `block * BLOCK_NODES + local`, with
//! `local = x + 8 y + 64 z`.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

pub(crate) const BLOCK: i32 = 8;
pub(crate) const BLOCK_NODES: usize = 512;

/// A multiply-shift hasher for packed block keys (the keys are already well spread).
#[derive(Default)]
pub(crate) struct KeyHasher(u64);
impl Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    }
    fn write_u64(&mut self, k: u64) {
        self.0 = (k ^ (k >> 29)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
}
pub(crate) type KeyMap<V> = HashMap<u64, V, BuildHasherDefault<KeyHasher>>;

pub(crate) fn block_key(b: [i32; 3]) -> u64 {
    (b[0] as u64 & 0x1F_FFFF) | ((b[1] as u64 & 0x1F_FFFF) << 21) | ((b[2] as u64 & 0x1F_FFFF) << 42)
}

/// The set of allocated blocks of one level.
pub(crate) struct Layout {
    pub level: u32,
    /// `2^level`: the largest node coordinate.
    pub n_max: i32,
    index: KeyMap<u32>,
    pub blocks: Vec<[i32; 3]>,
}

impl Layout {
    pub fn new(level: u32) -> Self {
        Layout { level, n_max: 1 << level, index: KeyMap::default(), blocks: Vec::new() }
    }
    pub fn n_blocks(&self) -> usize {
        self.blocks.len()
    }
    pub fn n_slots(&self) -> usize {
        self.blocks.len() * BLOCK_NODES
    }
    fn block_in_domain(&self, b: [i32; 3]) -> bool {
        let last = self.n_max / BLOCK;
        b.iter().all(|&c| (0..=last).contains(&c))
    }
    /// Adds a block (ignored outside the domain); returns its index if allocated.
    pub fn ensure_block(&mut self, b: [i32; 3]) -> Option<u32> {
        if !self.block_in_domain(b) {
            return None;
        }
        let next = self.blocks.len() as u32;
        let idx = *self.index.entry(block_key(b)).or_insert(next);
        if idx == next {
            self.blocks.push(b);
        }
        Some(idx)
    }
    pub fn block_index(&self, b: [i32; 3]) -> Option<u32> {
        self.index.get(&block_key(b)).copied()
    }
    pub fn node_of_slot(&self, slot: usize) -> [i32; 3] {
        let b = self.blocks[slot / BLOCK_NODES];
        let l = slot % BLOCK_NODES;
        [b[0] * BLOCK + (l & 7) as i32, b[1] * BLOCK + ((l >> 3) & 7) as i32, b[2] * BLOCK + (l >> 6) as i32]
    }
    /// Walks the box of nodes `lo .. lo + size` (x fastest) as x-runs that stay inside one
    /// block: `run(offset in the box, first slot or None if the block is not allocated, length)`.
    /// Each block the box overlaps is looked up once.
    fn box_runs(&self, lo: [i32; 3], size: [usize; 3], mut run: impl FnMut(usize, Option<usize>, usize)) {
        let segs: [Segments; 3] = std::array::from_fn(|a| Segments::new(lo[a], size[a]));
        let (sx, sy) = (size[0], size[0] * size[1]);
        for &(bz, lz, nz, oz) in segs[2].as_slice() {
            for &(by, ly, ny, oy) in segs[1].as_slice() {
                for &(bx, lx, nx, ox) in segs[0].as_slice() {
                    let block = if bx < 0 || by < 0 || bz < 0 { None } else { self.block_index([bx, by, bz]) };
                    for z in 0..nz {
                        for y in 0..ny {
                            let o = (oz + z) * sy + (oy + y) * sx + ox;
                            let first = block.map(|i| i as usize * BLOCK_NODES + (lz + z) * 64 + (ly + y) * 8 + lx);
                            run(o, first, nx);
                        }
                    }
                }
            }
        }
    }
    /// Copies the box of nodes `lo .. lo + size` of `field` into `out` (x fastest),
    /// writing `fill` for nodes whose block is not allocated, row by row.
    pub fn gather_box(&self, field: &[f32], lo: [i32; 3], size: [usize; 3], fill: f32, out: &mut [f32]) {
        self.box_runs(lo, size, |o, first, n| match first {
            Some(src) => out[o..o + n].copy_from_slice(&field[src..src + n]),
            None => out[o..o + n].fill(fill),
        });
    }
}

impl Layout {
    /// Slots of the nodes of the box `lo .. lo + size` (x fastest) into `out`, `u32::MAX`
    /// where the block is not allocated; one lookup per overlapped block.
    pub fn box_slots(&self, lo: [i32; 3], size: [usize; 3], out: &mut [u32]) {
        self.box_runs(lo, size, |o, first, n| {
            for (x, slot) in out[o..o + n].iter_mut().enumerate() {
                *slot = first.map_or(u32::MAX, |s| (s + x) as u32);
            }
        });
    }
}

/// Sorts block (or node) coordinates lexicographically and removes duplicates; coordinates
/// must lie in `-1 .. 2^20`.
pub(crate) fn sort_dedup_coords(coords: &mut Vec<[i32; 3]>) {
    const OFF: i64 = 1;
    let pack = |c: &[i32; 3]| -> u64 { (((c[0] as i64 + OFF) << 42) | ((c[1] as i64 + OFF) << 21) | (c[2] as i64 + OFF)) as u64 };
    let mut keys: Vec<u64> = coords.iter().map(pack).collect();
    keys.sort_unstable();
    keys.dedup();
    let mask = (1u64 << 21) - 1;
    coords.clear();
    coords.extend(keys.iter().map(|&k| [((k >> 42) as i64 - OFF) as i32, (((k >> 21) & mask) as i64 - OFF) as i32, ((k & mask) as i64 - OFF) as i32]));
}

/// The pieces of a node range `lo .. lo + len` on one axis that fall in distinct blocks:
/// (block coordinate, first local index, count, offset in the range).
struct Segments {
    items: [(i32, usize, usize, usize); 4],
    n: usize,
}

impl Segments {
    fn new(lo: i32, len: usize) -> Self {
        let mut items = [(0, 0, 0, 0); 4];
        let mut n = 0;
        let mut at = 0usize;
        while at < len {
            let node = lo + at as i32;
            let local = (node & 7) as usize;
            let count = (BLOCK as usize - local).min(len - at);
            assert!(n < items.len(), "gather boxes span at most 4 blocks per axis");
            items[n] = (node >> 3, local, count, at);
            n += 1;
            at += count;
        }
        Segments { items, n }
    }
    fn as_slice(&self) -> &[(i32, usize, usize, usize)] {
        &self.items[..self.n]
    }
}

/// Whether block `bi` has a slot where `keep` holds, and if so, per axis, whether such a slot
/// lies within `lo_reach` slots of its low face and within `hi_reach` of its high face.
pub(crate) fn kept_near_faces(bi: usize, keep: &impl Fn(usize) -> bool, lo_reach: i32, hi_reach: i32) -> Option<([bool; 3], [bool; 3])> {
    let mut lo = [false; 3];
    let mut hi = [false; 3];
    let mut any = false;
    for l in 0..BLOCK_NODES {
        if keep(bi * BLOCK_NODES + l) {
            any = true;
            let c = [(l & 7) as i32, ((l >> 3) & 7) as i32, (l >> 6) as i32];
            for a in 0..3 {
                lo[a] |= c[a] < lo_reach;
                hi[a] |= c[a] > BLOCK - 1 - hi_reach;
            }
        }
    }
    any.then_some((lo, hi))
}

/// Blocks of `layout` plus those needed to hold the one-node dilation of the nodes where
/// `keep` holds.
pub(crate) fn dilated_blocks(layout: &Layout, keep: impl Fn(usize) -> bool) -> Vec<[i32; 3]> {
    reach_blocks(layout, keep, 1, 1)
}

/// Coarse-level blocks that receive the restriction of a fine level's nodes where `keep` holds.
pub(crate) fn parent_blocks(fine: &Layout, keep: impl Fn(usize) -> bool) -> Vec<[i32; 3]> {
    let mut out = Vec::new();
    for (bi, b) in fine.blocks.iter().enumerate() {
        if !(0..BLOCK_NODES).any(|l| keep(bi * BLOCK_NODES + l)) {
            continue;
        }
        // Fine nodes 8b .. 8b+7 have parents 4b-0 .. 4b+4 (floor/ceil of n/2).
        for dz in 0..=(b[2] & 1) {
            for dy in 0..=(b[1] & 1) {
                for dx in 0..=(b[0] & 1) {
                    out.push([(b[0] >> 1) + dx, (b[1] >> 1) + dy, (b[2] >> 1) + dz]);
                }
            }
        }
    }
    out
}

/// Degree-1 prolongation: `fine[f] = Σ_parents w · coarse[parent]` for every slot of `fine_layout`
/// (weights ½ per odd coordinate). `fill` stands for coarse nodes that are not allocated.
pub(crate) fn prolong(coarse_layout: &Layout, coarse: &[f32], fine_layout: &Layout, fill: f32) -> Vec<f32> {
    use rayon::prelude::*;
    let mut fine = vec![0.0f32; fine_layout.n_slots()];
    fine.par_chunks_mut(BLOCK_NODES).enumerate().for_each_init(
        || vec![0.0f32; 10 * 10 * 10],
        |buf, (bi, out)| {
            let fb = fine_layout.blocks[bi];
            // Parents of fine nodes 8fb .. 8fb+7 are coarse nodes 4fb .. 4fb+4.
            let lo = [4 * fb[0], 4 * fb[1], 4 * fb[2]];
            coarse_layout.gather_box(coarse, lo, [5, 5, 5], fill, buf);
            // Separably, axis by axis: fine node c takes coarse c/2 (even c) or the mean of
            // c/2 and c/2 + 1 (odd c).
            let refine = |src: &[f32], stride: usize, c: usize| -> f32 {
                let x0 = c / 2;
                if c & 1 == 0 { src[x0 * stride] } else { 0.5 * src[x0 * stride] + 0.5 * src[(x0 + 1) * stride] }
            };
            refine_box_to_block(buf, 5, refine, out);
        },
    );
    fine
}

/// Degree-1 restriction (transpose of [`prolong`]): `coarse[m] = Σ_k w_k fine[2m+k]`.
pub(crate) fn restrict(fine_layout: &Layout, fine: &[f32], coarse_layout: &Layout) -> Vec<f32> {
    use rayon::prelude::*;
    let mut coarse = vec![0.0f32; coarse_layout.n_slots()];
    coarse.par_chunks_mut(BLOCK_NODES).enumerate().for_each_init(
        || vec![0.0f32; 17 * 17 * 17],
        |buf, (bi, out)| {
            let cb = coarse_layout.blocks[bi];
            // Coarse nodes 8cb .. 8cb+7 gather fine nodes 16cb-1 .. 16cb+15.
            let lo = [16 * cb[0] - 1, 16 * cb[1] - 1, 16 * cb[2] - 1];
            fine_layout.gather_box(fine, lo, [17, 17, 17], 0.0, buf);
            // Separably, axis by axis: coarse c gathers ½ 1 ½ of fine 2c-1 ..= 2c+1.
            let gather = |src: &[f32], stride: usize, c: usize| -> f32 {
                0.5 * src[2 * c * stride] + src[(2 * c + 1) * stride] + 0.5 * src[(2 * c + 2) * stride]
            };
            let mut t1 = vec![0.0f32; 17 * 17 * 8];
            for zy in 0..17 * 17 {
                for x in 0..8 {
                    t1[zy * 8 + x] = gather(&buf[zy * 17..], 1, x);
                }
            }
            let mut t2 = [0.0f32; 17 * 8 * 8];
            for z in 0..17 {
                for y in 0..8 {
                    for x in 0..8 {
                        t2[z * 64 + y * 8 + x] = gather(&t1[z * 136 + x..], 8, y);
                    }
                }
            }
            for z in 0..8 {
                for yx in 0..64 {
                    out[z * 64 + yx] = gather(&t2[yx..], 64, z);
                }
            }
        },
    );
    coarse
}

pub(crate) fn layout_from(level: u32, blocks: impl IntoIterator<Item = [i32; 3]>) -> Layout {
    let mut layout = Layout::new(level);
    for b in blocks {
        layout.ensure_block(b);
    }
    layout
}

/// Blocks of `layout` whose kept slots reach `lo` slots below and `hi` slots above themselves
/// (per axis; `lo`, `hi` ≤ 8): the blocks that such a stencil touches.
pub(crate) fn reach_blocks(layout: &Layout, keep: impl Fn(usize) -> bool, lo_reach: i32, hi_reach: i32) -> Vec<[i32; 3]> {
    let mut out = Vec::new();
    for (bi, b) in layout.blocks.iter().enumerate() {
        let Some((lo, hi)) = kept_near_faces(bi, &keep, lo_reach, hi_reach) else { continue };
        let range = |a: usize| (if lo[a] { -1 } else { 0 })..=(if hi[a] { 1 } else { 0 });
        for dz in range(2) {
            for dy in range(1) {
                for dx in range(0) {
                    out.push([b[0] + dx, b[1] + dy, b[2] + dz]);
                }
            }
        }
    }
    out
}

/// Fine-level cell blocks that hold the refinement of the quadratic B-splines of the coarse
/// cells where `keep` holds. Coarse cell `c` refines into fine cells `2c-1 ..= 2c+2`.
pub(crate) fn child_cell_blocks(coarse: &Layout, keep: impl Fn(usize) -> bool) -> Vec<[i32; 3]> {
    let mut out = Vec::new();
    for (bi, b) in coarse.blocks.iter().enumerate() {
        let Some((lo, hi)) = kept_near_faces(bi, &keep, 1, 1) else { continue };
        let range = |a: usize| (if lo[a] { -1 } else { 0 })..=(if hi[a] { 2 } else { 1 });
        for dz in range(2) {
            for dy in range(1) {
                for dx in range(0) {
                    out.push([2 * b[0] + dx, 2 * b[1] + dy, 2 * b[2] + dz]);
                }
            }
        }
    }
    out
}

/// Refinement of a cell-centred quadratic B-spline field to the next level: fine cell `j` is
/// ¾ of its parent `j/2` plus ¼ of the parent's neighbour on `j`'s side (per axis).
pub(crate) fn prolong_cells(coarse_layout: &Layout, coarse: &[f32], fine_layout: &Layout) -> Vec<f32> {
    use rayon::prelude::*;
    let mut fine = vec![0.0f32; fine_layout.n_slots()];
    fine.par_chunks_mut(BLOCK_NODES).enumerate().for_each_init(
        || vec![0.0f32; 6 * 6 * 6],
        |buf, (bi, out)| {
            let fb = fine_layout.blocks[bi];
            // Fine cells 8fb .. 8fb+7 draw on coarse cells 4fb-1 .. 4fb+4.
            let lo = [4 * fb[0] - 1, 4 * fb[1] - 1, 4 * fb[2] - 1];
            coarse_layout.gather_box(coarse, lo, [6, 6, 6], 0.0, buf);
            // Separably, axis by axis: fine cell l is ¾ of buffer cell l/2 + 1 plus ¼ of its
            // neighbour on l's side.
            let refine = |src: &[f32], stride: usize, l: usize| -> f32 {
                let p = (l >> 1) + 1;
                let q = if l & 1 == 1 { p + 1 } else { p - 1 };
                0.75 * src[p * stride] + 0.25 * src[q * stride]
            };
            refine_box_to_block(buf, 6, refine, out);
        },
    );
    fine
}

/// Applies a 1-D refinement rule separably (x, then y, then z) to a gathered `n³` box (x
/// fastest, `n` ≤ 6), filling the 8³ fine block `out`. `refine(src, stride, c)` gives fine
/// coordinate `c` from the coarse values `src[0], src[stride], …` along one axis.
pub(crate) fn refine_box_to_block(buf: &[f32], n: usize, refine: impl Fn(&[f32], usize, usize) -> f32, out: &mut [f32]) {
    debug_assert!(n <= 6 && buf.len() >= n * n * n && out.len() == BLOCK_NODES);
    let mut t1 = [0.0f32; 6 * 6 * 8];
    for zy in 0..n * n {
        for x in 0..8 {
            t1[zy * 8 + x] = refine(&buf[zy * n..], 1, x);
        }
    }
    let mut t2 = [0.0f32; 6 * 8 * 8];
    for z in 0..n {
        for y in 0..8 {
            for x in 0..8 {
                t2[z * 64 + y * 8 + x] = refine(&t1[z * 8 * n + x..], 8, y);
            }
        }
    }
    for z in 0..8 {
        for yx in 0..64 {
            out[z * 64 + yx] = refine(&t2[yx..], 64, z);
        }
    }
}

/// The one-node box dilation of `mask` over the slots of `layout`: a node is set where it or
/// any of its 26 neighbours is (neighbours in blocks that are not allocated count as unset).
pub(crate) fn dilate_nodes(layout: &Layout, mask: &[bool]) -> Vec<bool> {
    use rayon::prelude::*;
    let mut dilated = vec![false; layout.n_slots()];
    dilated.par_chunks_mut(BLOCK_NODES).enumerate().for_each_init(
        || (vec![false; 10 * 10 * 10], vec![false; 10 * 10 * 8], vec![false; 10 * 8 * 8]),
        |(buf, t1, t2), (bi, out)| {
            let b = layout.blocks[bi];
            // The block's nodes 8b .. 8b+7 with a one-node halo: 8b-1 .. 8b+8.
            let lo = [b[0] * BLOCK - 1, b[1] * BLOCK - 1, b[2] * BLOCK - 1];
            layout.box_runs(lo, [10, 10, 10], |o, first, n| match first {
                Some(src) => buf[o..o + n].copy_from_slice(&mask[src..src + n]),
                None => buf[o..o + n].fill(false),
            });
            if !buf.iter().any(|&m| m) {
                return;
            }
            // Separably: along x, then y, then z, each node ORs itself and both neighbours.
            for zy in 0..10 * 10 {
                let row = &buf[zy * 10..zy * 10 + 10];
                for x in 0..8 {
                    t1[zy * 8 + x] = row[x] | row[x + 1] | row[x + 2];
                }
            }
            for z in 0..10 {
                for y in 0..8 {
                    for x in 0..8 {
                        let at = |k: usize| t1[(z * 10 + y + k) * 8 + x];
                        t2[(z * 8 + y) * 8 + x] = at(0) | at(1) | at(2);
                    }
                }
            }
            for z in 0..8 {
                for yx in 0..64 {
                    out[z * 64 + yx] = t2[z * 64 + yx] | t2[(z + 1) * 64 + yx] | t2[(z + 2) * 64 + yx];
                }
            }
        },
    );
    dilated
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dilating_a_node_sets_its_3x3x3_box_across_block_faces() {
        // Two blocks side by side along x; the node sits on the first block's +x face.
        let layout = layout_from(5, [[0, 0, 0], [1, 0, 0]]);
        let mut mask = vec![false; layout.n_slots()];
        let mut slot = [0u32];
        layout.box_slots([7, 3, 0], [1, 1, 1], &mut slot);
        mask[slot[0] as usize] = true;
        let dilated = dilate_nodes(&layout, &mask);
        let set: Vec<[i32; 3]> = (0..layout.n_slots()).filter(|&s| dilated[s]).map(|s| layout.node_of_slot(s)).collect();
        // 3 × 3 × 2 nodes: z = −1 lies outside the domain (no block there).
        assert_eq!(set.len(), 18, "{set:?}");
        for n in &set {
            assert!((6..=8).contains(&n[0]) && (2..=4).contains(&n[1]) && (0..=1).contains(&n[2]), "{n:?}");
        }
    }
}

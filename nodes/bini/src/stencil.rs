//! Matrix-free Jacobi-preconditioned CG for one-layer BiNI (the reference's solver), on a
//! row-span layout of the pixel grid.
//!
//! The BiNI normal matrix is a 5-point stencil on the mask pixels. Here each image row that
//! has mask pixels stores one contiguous span of cells, from its first to its last mask
//! column (the few non-mask cells inside a span are padding with all coefficients 0). The left
//! and right neighbours of a cell are the cells before and after it, and the up and down
//! neighbours are at a fixed offset for the whole row, so the matrix-vector product is five
//! streams of unit-stride loads: no index arrays, no gathers, and it vectorises.
//!
//! Per cell the operator keeps its up, down and right edge weights, the reference's Jacobi
//! inverse `1/max(diag, 1e-5)` and, only where BiNI has a depth prior, the diagonal shift,
//! struct-of-arrays, in f64 or f32 (the vectors are f64 and so is all arithmetic). The
//! diagonal itself is summed from the stored edge weights in the stencil, in the assembly's
//! order: with f64 coefficients it is the assembled diagonal bit for bit, with f32 the rounded
//! operator keeps zero row sums (plus the shift), so it has the same null space. The left weight is the right weight of the cell before (the assembly makes both
//! ends of an edge add the same two terms, so it is the same number bit for bit). Where a
//! neighbour is missing its weight is 0, and the load at the fixed offset reads some other
//! cell of the padded array (a finite value times 0); guards of `width + 9` zero cells before
//! and after the spans keep those loads in bounds. Spans are padded to whole blocks of
//! [`LANES`] cells; padding cells have a zero row, so their residual, search direction and
//! solution stay 0.
//!
//! Each CG step is two passes: `x += αp`, `p = D⁻¹r + βp` and, one row behind, `q = Ap` with
//! `p·q`; then `r −= αq` with `r·r` and `r·D⁻¹r` (after the last step `x` moves alone). Per
//! node this is the arithmetic of [`crate::solver::CgSolver`]'s Jacobi path, with the
//! stopping test `‖r‖ ≤ tol·‖b‖` after each step; only the order of the dot products' sums
//! differs, and, with f32 coefficients (BiNI's default), the operator's rounding. The passes run on a team of
//! threads that lives for one CG solve and meets at a
//! spinning barrier after each pass (a rayon fork-join per pass costs more than the second
//! core saves at these sizes). Dot products are summed per row in fixed lanes, the row sums
//! per block of [`BLOCK_ROWS`] rows and the block sums in order, with the threads' ranges
//! starting at blocks, so the result does not depend on the number of threads. The kernels are
//! compiled for AVX-512, AVX2 and the baseline and picked at run time; none uses fused
//! multiply-adds, so all give the same bits.

use std::hint::spin_loop;
use std::ops::Range;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use rayon::prelude::*;

use crate::grid::NO_PIXEL;
use crate::solver::{CgReport, Laplacian, SLOT_DOWN, SLOT_LEFT, SLOT_PARTNER, SLOT_RIGHT, SLOT_UP};

/// Lanes of the dot-product accumulators (independent partial sums, so the loops vectorise).
const LANES: usize = 8;
/// Dot products are summed per block of this many consecutive rows (in row order), then over
/// the blocks in order; the threads' row ranges start at block boundaries, so the order does
/// not depend on the number of threads, and a reduction reads one partial sum per block
/// instead of one per row (fewer cache lines to fetch from the other core).
const BLOCK_ROWS: usize = 8;
/// A thread of the team gets at least this many cells; smaller problems use fewer threads.
const MIN_CELLS_PER_THREAD: usize = 6_000;
/// Chunk length of the rayon passes that copy the operator and vectors in and out (any
/// length gives the same result: they only copy).
const PAR_CHUNK: usize = 4096;
/// CG steps the leader times before it decides whether the team is worth its barriers.
const STEPS_BEFORE_SOLO: usize = 8;
/// Spins at a barrier before yielding the core (a busy host may have descheduled the thread
/// being waited for).
const SPINS_BEFORE_YIELD: u32 = 500;

/// One image row's span of cells.
#[derive(Debug, Clone, Copy)]
struct Row {
    /// First cell.
    start: usize,
    len: usize,
    /// Cell offset of the up / down neighbour (0 when that image row has no mask pixels:
    /// then every up / down weight of this row is 0).
    up: isize,
    down: isize,
}

impl Row {
    fn cells(&self) -> Range<usize> {
        self.start..self.start + self.len
    }
}

/// The number type of the stored coefficients: f64 (the assembled operator bit for bit) or
/// f32 (half the bytes; the vectors and all arithmetic stay f64).
pub(crate) trait Coef: Copy + Default + Send + Sync + Into<f64> + 'static {
    fn round(v: f64) -> Self;
}

impl Coef for f64 {
    fn round(v: f64) -> Self {
        v
    }
}

impl Coef for f32 {
    fn round(v: f64) -> Self {
        v as f32
    }
}

/// The operator's coefficients per cell. The diagonal is not stored: the stencil adds it up
/// from the four edge weights it loads anyway (and the shift), in the assembly's order, so it
/// is the same number bit for bit and the product streams one array fewer.
#[derive(Debug, Clone)]
struct Coefficients<C> {
    up: Vec<C>,
    down: Vec<C>,
    right: Vec<C>,
    /// The diagonal shift (depth prior) per cell, the partner weight folded in.
    shift: Vec<C>,
    /// Whether any shift is non-zero; without one (BiNI without a prior) no pass streams it.
    has_shift: bool,
    jacobi_inv: Vec<C>,
}

/// Jacobi-CG on the row-span layout (see the module docs).
pub(crate) struct StencilCg<C> {
    rows: Vec<Row>,
    /// Pixel (grid numbering) → cell.
    cell_of_pixel: Vec<u32>,
    /// Cell → pixel, [`NO_PIXEL`] for padding and guards.
    pixel_of_cell: Vec<u32>,
    coef: Coefficients<C>,
    x: Vec<f64>,
    r: Vec<f64>,
    /// The search direction, one copy per thread of the team: each thread keeps it on its own
    /// rows and on the rows just above and below them (see [`Team::work`]).
    p: Vec<Vec<f64>>,
    q: Vec<f64>,
    b: Vec<f64>,
    /// Row ranges of the team's threads, balanced by cells.
    parts: Vec<Range<usize>>,
    isa: Isa,
    /// Tests: the leader always (`Some(true)`) or never (`Some(false)`) goes on alone after
    /// the timed steps; `None` decides by the timing.
    #[cfg(test)]
    force_solo: Option<bool>,
}

impl<C: Coef> StencilCg<C> {
    /// The layout of the pixels `pixels` (`(row, col)`, any order) of a `width`-wide grid.
    pub fn new(pixels: &[(u32, u32)], width: u32, threads: usize) -> Self {
        let height = pixels.iter().map(|&(r, _)| r as usize + 1).max().unwrap_or(0);
        let mut span: Vec<Option<(u32, u32)>> = vec![None; height];
        for &(r, c) in pixels {
            let s = &mut span[r as usize];
            *s = Some(match *s {
                None => (c, c),
                Some((lo, hi)) => (lo.min(c), hi.max(c)),
            });
        }
        // Rows are padded to whole blocks of LANES cells (no scalar tails in the kernels).
        let guard = (width as usize + 1 + LANES).next_multiple_of(LANES);
        // First cell of each image row's span (usize::MAX where empty).
        let mut first = vec![usize::MAX; height];
        let mut next = guard;
        for (image_row, s) in span.iter().enumerate() {
            if let Some((lo, hi)) = s {
                first[image_row] = next;
                next += ((hi - lo + 1) as usize).next_multiple_of(LANES);
            }
        }
        let n_cells = next + guard;
        // Where column `col` of image row `image_row` would sit (its span's origin + col).
        let origin = |image_row: usize| first[image_row] as isize - span[image_row].map_or(0, |(lo, _)| lo as isize);
        let mut rows = Vec::new();
        for image_row in 0..height {
            let Some((lo, hi)) = span[image_row] else { continue };
            let own = origin(image_row);
            let offset = |other: Option<usize>| match other {
                Some(o) if o < height && span[o].is_some() => origin(o) - own,
                _ => 0,
            };
            rows.push(Row {
                start: first[image_row],
                len: ((hi - lo + 1) as usize).next_multiple_of(LANES),
                up: offset(image_row.checked_sub(1)),
                down: offset(Some(image_row + 1)),
            });
        }
        let cell_of_pixel: Vec<u32> =
            pixels.iter().map(|&(r, c)| (origin(r as usize) + c as isize) as u32).collect();
        let mut pixel_of_cell = vec![NO_PIXEL; n_cells];
        for (i, &cell) in cell_of_pixel.iter().enumerate() {
            pixel_of_cell[cell as usize] = i as u32;
        }
        let zeros = || vec![0.0; n_cells];
        let coef_zeros = || vec![C::default(); n_cells];
        let coef = Coefficients {
            up: coef_zeros(),
            down: coef_zeros(),
            right: coef_zeros(),
            shift: coef_zeros(),
            has_shift: false,
            jacobi_inv: coef_zeros(),
        };
        let parts = split_rows(&rows, threads);
        let p = parts.iter().map(|_| zeros()).collect();
        StencilCg { rows, cell_of_pixel, pixel_of_cell, coef, x: zeros(), r: zeros(), p, q: zeros(), b: zeros(),
            parts,
            isa: Isa::detect(),
            #[cfg(test)]
            force_solo: None,
        }
    }

    /// Copies the assembled operator (one layer, grid numbering; partner weights count only in
    /// the diagonal) into the cells.
    pub fn update(&mut self, op: &Laplacian) {
        // The diagonal the stencil forms is `(((shift + up) + down) + left) + right`, the
        // assembly's order; a partner weight (none in one-layer BiNI) is folded into the shift.
        let has_shift = op.shift.par_iter().zip(&op.weight).any(|(&s, a)| s != 0.0 || a[SLOT_PARTNER] != 0.0);
        let c = &mut self.coef;
        c.has_shift = has_shift;
        (
            c.up.par_chunks_mut(PAR_CHUNK),
            c.down.par_chunks_mut(PAR_CHUNK),
            c.right.par_chunks_mut(PAR_CHUNK),
            c.shift.par_chunks_mut(PAR_CHUNK),
            c.jacobi_inv.par_chunks_mut(PAR_CHUNK),
            self.pixel_of_cell.par_chunks(PAR_CHUNK),
        )
            .into_par_iter()
            .for_each(|(up, down, right, shift, inv, pixel)| {
                for k in 0..pixel.len() {
                    let i = pixel[k];
                    if i == NO_PIXEL {
                        continue;
                    }
                    let (a, shift_i) = (&op.weight[i as usize], op.shift[i as usize] + op.weight[i as usize][SLOT_PARTNER]);
                    // The diagonal of the operator as stored (the rounded weights' sum in f32).
                    let stored = |v: f64| into_f64(C::round(v));
                    let d = stored(shift_i) + stored(a[SLOT_UP]) + stored(a[SLOT_DOWN]) + stored(a[SLOT_LEFT]) + stored(a[SLOT_RIGHT]);
                    up[k] = C::round(a[SLOT_UP]);
                    down[k] = C::round(a[SLOT_DOWN]);
                    right[k] = C::round(a[SLOT_RIGHT]);
                    shift[k] = C::round(shift_i);
                    inv[k] = C::round(1.0 / d.max(1e-5));
                }
            });
    }

    /// Solves `A x = b` (grid numbering) from the warm start in `x`, stopping after the first
    /// step with `‖b − A x‖ ≤ rel_tol·‖b‖` (recursive residual) or `max_iter` steps.
    pub fn solve(&mut self, b: &[f64], x: &mut [f64], rel_tol: f64, max_iter: usize) -> CgReport {
        let x_in: &[f64] = x;
        (self.b.par_chunks_mut(PAR_CHUNK), self.x.par_chunks_mut(PAR_CHUNK), self.pixel_of_cell.par_chunks(PAR_CHUNK))
            .into_par_iter()
            .for_each(|(b_out, x_out, pixel)| {
                for k in 0..pixel.len() {
                    if let Some(i) = (pixel[k] != NO_PIXEL).then_some(pixel[k] as usize) {
                        b_out[k] = b[i];
                        x_out[k] = x_in[i];
                    }
                }
            });
        let iterations = self.run(rel_tol, max_iter);
        let x_cells = &self.x;
        x.par_chunks_mut(PAR_CHUNK).zip(self.cell_of_pixel.par_chunks(PAR_CHUNK)).for_each(|(out, cells)| {
            for (o, &c) in out.iter_mut().zip(cells) {
                *o = x_cells[c as usize];
            }
        });
        CgReport { iterations }
    }

    fn run(&mut self, rel_tol: f64, max_iter: usize) -> usize {
        // Cells outside a thread's rows are read only with weight 0, but must be finite.
        self.p.par_iter_mut().for_each(|p| p.fill(0.0));
        let team = Team {
            rows: &self.rows,
            parts: &self.parts,
            coef: &self.coef,
            b: &self.b,
            x: SharedVec::new(&mut self.x),
            r: SharedVec::new(&mut self.r),
            p: self.p.iter_mut().map(|p| SharedVec::new(p)).collect(),
            q: SharedVec::new(&mut self.q),
            partials: [0, 1]
                .map(|_| (0..self.rows.len().div_ceil(BLOCK_ROWS)).map(|_| [AtomicU64::new(0), AtomicU64::new(0)]).collect()),
            barrier: SpinBarrier::new(self.parts.len()),
            go_solo: AtomicBool::new(false),
            departed: AtomicUsize::new(0),
            #[cfg(test)]
            force_solo: self.force_solo,
            isa: self.isa,
            rel_tol,
            max_iter,
        };
        let parts = &self.parts;
        if parts.len() == 1 {
            return team.work(0, parts[0].clone());
        }
        std::thread::scope(|s| {
            let team = &team;
            for (index, part) in parts.iter().enumerate().skip(1) {
                let part = part.clone();
                s.spawn(move || team.work(index, part));
            }
            team.work(0, parts[0].clone())
        })
    }
}

/// Number of threads a problem of `n_pixels` unknowns uses out of `available`.
pub(crate) fn threads_for(n_pixels: usize, available: usize) -> usize {
    (n_pixels / MIN_CELLS_PER_THREAD).clamp(1, available.max(1))
}

/// Splits the rows into `threads` contiguous ranges of about equal cell counts, each starting
/// at a block of [`BLOCK_ROWS`] rows.
fn split_rows(rows: &[Row], threads: usize) -> Vec<Range<usize>> {
    let total: usize = rows.iter().map(|r| r.len).sum();
    let threads = threads.clamp(1, rows.len().div_ceil(BLOCK_ROWS).max(1));
    let mut parts = Vec::with_capacity(threads);
    let (mut begin, mut cells) = (0, 0);
    for (k, row) in rows.iter().enumerate() {
        cells += row.len;
        let t = parts.len() + 1;
        if t < threads && (k + 1) % BLOCK_ROWS == 0 && cells * threads >= total * t {
            parts.push(begin..k + 1);
            begin = k + 1;
        }
    }
    parts.push(begin..rows.len());
    parts
}

/// Adds the sums of consecutive rows, in row order, into their block's partial sums and
/// stores each block's when the next block starts (and at the end).
struct BlockSums {
    block: usize,
    sums: (f64, f64),
}

impl BlockSums {
    fn new(first_row: usize) -> Self {
        BlockSums { block: first_row / BLOCK_ROWS, sums: (0.0, 0.0) }
    }

    fn add<C: Coef>(&mut self, team: &Team<'_, C>, set: usize, row: usize, sums: (f64, f64)) {
        if row / BLOCK_ROWS != self.block {
            team.store(set, self.block, self.sums);
            *self = BlockSums::new(row);
        }
        self.sums.0 += sums.0;
        self.sums.1 += sums.1;
    }

    fn finish<C: Coef>(self, team: &Team<'_, C>, set: usize) {
        team.store(set, self.block, self.sums);
    }
}

/// A vector the team's threads share: each pass writes only its own cells and reads only
/// cells that no thread writes in that pass (the barrier between passes orders the accesses).
#[derive(Clone, Copy)]
struct SharedVec {
    ptr: *mut f64,
    len: usize,
}

// SAFETY: access goes through the methods below, whose callers keep writes and reads of
// different threads apart as the type's docs say.
unsafe impl Send for SharedVec {}
unsafe impl Sync for SharedVec {}

impl SharedVec {
    fn new(v: &mut [f64]) -> Self {
        SharedVec { ptr: v.as_mut_ptr(), len: v.len() }
    }

    /// # Safety
    /// No thread may write any element while the slice lives.
    unsafe fn all(&self) -> &[f64] {
        unsafe { std::slice::from_raw_parts(self.ptr, self.len) }
    }

    /// # Safety
    /// No other thread may read or write any element while the slice lives.
    #[allow(clippy::mut_from_ref)]
    unsafe fn all_mut(&self) -> &mut [f64] {
        unsafe { std::slice::from_raw_parts_mut(self.ptr, self.len) }
    }

    /// # Safety
    /// No other thread may read or write `range` while the slice lives.
    #[allow(clippy::mut_from_ref)]
    unsafe fn part_mut(&self, range: Range<usize>) -> &mut [f64] {
        assert!(range.start <= range.end && range.end <= self.len);
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(range.start), range.len()) }
    }
}

/// A sense-counting barrier that spins (then yields) instead of sleeping.
struct SpinBarrier {
    threads: usize,
    arrived: AtomicUsize,
    generation: AtomicUsize,
    /// Set when a thread of the team panics, so that the others stop waiting for it.
    poisoned: AtomicBool,
}

impl SpinBarrier {
    fn new(threads: usize) -> Self {
        SpinBarrier { threads, arrived: AtomicUsize::new(0), generation: AtomicUsize::new(0), poisoned: AtomicBool::new(false) }
    }

    fn wait(&self) {
        if self.threads == 1 {
            return;
        }
        let generation = self.generation.load(Ordering::Acquire);
        if self.arrived.fetch_add(1, Ordering::AcqRel) + 1 == self.threads {
            self.arrived.store(0, Ordering::Relaxed);
            self.generation.fetch_add(1, Ordering::AcqRel);
            return;
        }
        self.spin_while(|| self.generation.load(Ordering::Acquire) == generation);
    }

    /// Waits until the other `threads − 1` threads have counted themselves in `departed`.
    fn wait_for_departures(&self, departed: &AtomicUsize) {
        self.spin_while(|| departed.load(Ordering::Acquire) + 1 < self.threads);
    }

    /// Spins, then yields the core, while `waiting()` holds (or until a thread panics).
    fn spin_while(&self, waiting: impl Fn() -> bool) {
        let mut spins = 0u32;
        while waiting() {
            assert!(!self.poisoned.load(Ordering::Relaxed), "another thread of the CG team panicked");
            if spins < SPINS_BEFORE_YIELD {
                spins += 1;
                spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    }
}

/// A thread's view of the team's synchronisation.
struct Clock {
    /// No more barriers: one thread (or the leader alone) does all rows.
    solo: bool,
    /// The leader's start of the timed steps and its time spent waiting since.
    timing: Option<(Instant, Duration)>,
}

/// Poisons the barrier if its thread unwinds (a panic in one thread of the team must not
/// leave the others waiting for it forever).
struct PoisonOnUnwind<'a>(&'a SpinBarrier);

impl Drop for PoisonOnUnwind<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.poisoned.store(true, Ordering::Relaxed);
        }
    }
}

/// What the team's threads share during one solve.
struct Team<'a, C> {
    rows: &'a [Row],
    /// Row ranges of the threads.
    parts: &'a [Range<usize>],
    coef: &'a Coefficients<C>,
    b: &'a [f64],
    x: SharedVec,
    r: SharedVec,
    /// Thread `t`'s copy of the search direction (only thread `t` touches it, but for the
    /// leader's take-over, see [`Team::work`]).
    p: Vec<SharedVec>,
    q: SharedVec,
    /// Two partial sums per block of rows, as f64 bits, in two sets used by turns: a set is written
    /// again only after the next reduction's barrier, which every thread reaches after it has
    /// read the set, so one barrier per reduction suffices. (A leader that goes on alone
    /// passes no more barriers, so it first waits for the others to leave: see `departed`.)
    partials: [Vec<[AtomicU64; 2]>; 2],
    barrier: SpinBarrier,
    /// Set by the leader when it finishes the solve alone (see [`Team::work`]).
    go_solo: AtomicBool,
    /// The other threads that have left the solve after the leader went on alone.
    departed: AtomicUsize,
    #[cfg(test)]
    force_solo: Option<bool>,
    isa: Isa,
    rel_tol: f64,
    max_iter: usize,
}

impl<C: Coef> Team<'_, C> {
    fn cells(&self, part: &Range<usize>) -> Range<usize> {
        self.rows[part.start].start..self.rows[part.end - 1].cells().end
    }

    fn store(&self, set: usize, block: usize, sums: (f64, f64)) {
        self.partials[set][block][0].store(sums.0.to_bits(), Ordering::Relaxed);
        self.partials[set][block][1].store(sums.1.to_bits(), Ordering::Relaxed);
    }

    /// Waits for the team and returns the partial sums of set `*set` added in block order;
    /// the next reduction uses the other set.
    fn reduce(&self, set: &mut usize, clock: &mut Clock) -> (f64, f64) {
        self.wait(clock);
        let mut sums = (0.0, 0.0);
        for p in &self.partials[*set] {
            sums.0 += f64::from_bits(p[0].load(Ordering::Relaxed));
            sums.1 += f64::from_bits(p[1].load(Ordering::Relaxed));
        }
        *set ^= 1;
        sums
    }

    /// Whether the leader goes on alone, having waited `waited` of the `elapsed` time.
    fn go_on_alone(&self, waited: Duration, elapsed: Duration) -> bool {
        #[cfg(test)]
        if let Some(forced) = self.force_solo {
            return forced;
        }
        waited > elapsed - waited
    }

    /// Waits for the team, unless the leader goes on alone; the leader times its waits.
    fn wait(&self, clock: &mut Clock) {
        if clock.solo {
            return;
        }
        match &mut clock.timing {
            Some((_, waited)) => {
                let start = Instant::now();
                self.barrier.wait();
                *waited += start.elapsed();
            }
            None => self.barrier.wait(),
        }
    }

    /// Thread `index`'s share of the CG solve over rows `part` (thread 0, the leader, has the
    /// first part). Every thread computes the same scalars from the same sums, so all take
    /// the same branches.
    ///
    /// A CG step is two passes. The first moves `x` along the old direction, forms the new
    /// direction `p = D⁻¹r + βp` and, one row behind, `q = Ap` with `p·q`: the product of a
    /// row needs the new direction of the rows above and below it, so each thread forms the
    /// direction on its own rows and, in its own copy of `p`, also on the row just above and
    /// the row just below them (from `r`, which no thread writes in this pass, and from its
    /// copy of the old direction there, formed the same way a step earlier: the same bits as
    /// the owner's). The second pass is `r −= αq` with `r·r` and `r·D⁻¹r`. Per node this is
    /// the arithmetic of three passes (`q = Ap`; `r −= αq`; `x += αp`, `p = D⁻¹r + βp`), in
    /// the same order, with one barrier and one stream of `p` fewer per step.
    ///
    /// On a busy host a thread of the team can lose its core for a scheduler tick, and every
    /// barrier then waits for it. The leader therefore times the first [`STEPS_BEFORE_SOLO`]
    /// steps: if it spent more time waiting at the barriers than computing, it copies the
    /// other threads' directions into its own and finishes the solve alone (the result is the
    /// same for any number of threads).
    fn work(&self, index: usize, part: Range<usize>) -> usize {
        let _poison = PoisonOnUnwind(&self.barrier);
        let leader = index == 0;
        let n_rows = self.rows.len();
        let mut part = part;
        let mut own = self.cells(&part);
        let coef = self.coef;
        let mut set = 0;
        let mut clock = Clock { solo: self.barrier.threads == 1, timing: None };
        // r = b − A x; sums ‖b‖², r·D⁻¹r.
        {
            // SAFETY: this pass writes only r at the own cells and reads x, which no thread
            // writes in it.
            let (x, r) = unsafe { (self.x.all(), self.r.part_mut(own.clone())) };
            let mut blocks = BlockSums::new(part.start);
            for k in part.clone() {
                let row = &self.rows[k];
                let cells = row.cells();
                let r = &mut r[cells.start - own.start..cells.end - own.start];
                stencil_row(self.isa, row, x, coef, r);
                let sums = initial_residual(self.isa, &self.b[cells.clone()], &coef.jacobi_inv[cells], r);
                blocks.add(self, set, k, sums);
            }
            blocks.finish(self, set);
        }
        let (b_norm_sq, mut rz) = self.reduce(&mut set, &mut clock);
        let tol_sq = self.rel_tol * self.rel_tol * b_norm_sq;
        let mut iterations = 0;
        // The step along the current direction and the weight of the old direction in the
        // next one; x moves by the former in the next step's first pass (or alone at the end).
        let (mut alpha, mut beta) = (0.0, 0.0);
        if leader && !clock.solo {
            clock.timing = Some((Instant::now(), Duration::ZERO));
        }
        loop {
            if iterations == self.max_iter {
                // SAFETY: writes x at the own cells; p is this thread's.
                let (x, p) = unsafe { (self.x.part_mut(own.clone()), self.p[index].all()) };
                if iterations > 0 {
                    move_x::<C>(self.isa, alpha, &p[own.clone()], x);
                }
                break;
            }
            let first = iterations == 0;
            {
                // SAFETY: writes x and q at the own cells and this thread's p; reads r, which
                // no thread writes in this pass.
                let (x, q, r, p) =
                    unsafe { (self.x.part_mut(own.clone()), self.q.part_mut(own.clone()), self.r.all(), self.p[index].all_mut()) };
                let base = own.start;
                let mut new_direction_of = |k: usize, p: &mut [f64]| {
                    let cells = self.rows[k].cells();
                    let x = part.contains(&k).then(|| &mut x[cells.start - base..cells.end - base]);
                    let (r, inv, p) = (&r[cells.clone()], &coef.jacobi_inv[cells.clone()], &mut p[cells]);
                    new_direction(self.isa, first, alpha, beta, r, inv, x, p);
                };
                if part.start > 0 {
                    new_direction_of(part.start - 1, p);
                }
                new_direction_of(part.start, p);
                let mut blocks = BlockSums::new(part.start);
                for k in part.clone() {
                    if k + 1 < n_rows {
                        new_direction_of(k + 1, p);
                    }
                    let row = &self.rows[k];
                    let cells = row.cells();
                    let pq = stencil_row(self.isa, row, p, coef, &mut q[cells.start - base..cells.end - base]);
                    blocks.add(self, set, k, (pq, 0.0));
                }
                blocks.finish(self, set);
            }
            let (pq, _) = self.reduce(&mut set, &mut clock);
            if !(pq > 0.0) {
                break;
            }
            alpha = rz / pq;
            {
                // SAFETY: writes r at the own cells; reads q at the own cells, which this
                // thread wrote.
                let (r, q) = unsafe { (self.r.part_mut(own.clone()), self.q.all()) };
                let mut blocks = BlockSums::new(part.start);
                for k in part.clone() {
                    let cells = self.rows[k].cells();
                    let local = cells.start - own.start..cells.end - own.start;
                    let sums = advance(self.isa, alpha, &mut r[local], &q[cells.clone()], &coef.jacobi_inv[cells]);
                    blocks.add(self, set, k, sums);
                }
                blocks.finish(self, set);
            }
            // Decided before the barrier of this reduction, read by all after it.
            if iterations + 1 == STEPS_BEFORE_SOLO
                && let Some((start, waited)) = clock.timing.take()
                && self.go_on_alone(waited, start.elapsed())
            {
                self.go_solo.store(true, Ordering::Relaxed);
            }
            let (r_norm_sq, rz_new) = self.reduce(&mut set, &mut clock);
            iterations += 1;
            if r_norm_sq <= tol_sq {
                // SAFETY: writes x at the own cells; p is this thread's.
                let (x, p) = unsafe { (self.x.part_mut(own.clone()), self.p[index].all()) };
                move_x::<C>(self.isa, alpha, &p[own.clone()], x);
                break;
            }
            beta = rz_new / rz;
            rz = rz_new;
            if !clock.solo && iterations == STEPS_BEFORE_SOLO && self.go_solo.load(Ordering::Relaxed) {
                if !leader {
                    // Done reading the team's sums (the leader writes them again from now on).
                    self.departed.fetch_add(1, Ordering::Release);
                    return iterations;
                }
                self.barrier.wait_for_departures(&self.departed);
                // SAFETY: the other threads wrote their directions before the barrier just
                // passed and touch nothing after it.
                let mine = unsafe { self.p[0].all_mut() };
                for (t, theirs) in self.p.iter().enumerate().skip(1) {
                    let (theirs, cells) = (unsafe { theirs.all() }, self.cells(&self.parts[t]));
                    mine[cells.clone()].copy_from_slice(&theirs[cells]);
                }
                clock.solo = true;
                part = 0..n_rows;
                own = self.cells(&part);
            }
        }
        iterations
    }
}

/// The vector instructions the kernels are compiled for (the arithmetic, and so every
/// result, is the same for all: no fused multiply-adds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Isa {
    Baseline,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return Isa::Avx2;
            }
        }
        Isa::Baseline
    }
}

/// Defines `fn name(isa, args…)` that runs the body compiled for `isa`'s instructions (each
/// version is a separate function, so its slice arguments keep their no-alias guarantees and
/// the loops vectorise).
macro_rules! multiversion {
    ($(#[$m:meta])* fn $name:ident<C: Coef>($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty $body:block) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        fn $name<C: Coef>(isa: Isa, $($arg: $ty),*) -> $ret {
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn body<C: Coef>($($arg: $ty),*) -> $ret $body
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f")]
            #[allow(clippy::too_many_arguments)]
            fn avx512<C: Coef>($($arg: $ty),*) -> $ret {
                body::<C>($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2")]
            #[allow(clippy::too_many_arguments)]
            fn avx2<C: Coef>($($arg: $ty),*) -> $ret {
                body::<C>($($arg),*)
            }
            match isa {
                // SAFETY: `Isa::detect` found the processor's support for these features.
                #[cfg(target_arch = "x86_64")]
                Isa::Avx512 => unsafe { avx512::<C>($($arg),*) },
                // SAFETY: as above.
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2 => unsafe { avx2::<C>($($arg),*) },
                Isa::Baseline => body::<C>($($arg),*),
            }
        }
    };
}

#[inline(always)]
fn into_f64<C: Coef>(c: C) -> f64 {
    c.into()
}

/// `a[o..o + LANES]` as an array (one bounds check per block, none per element).
#[inline(always)]
fn block<T>(a: &[T], o: usize) -> &[T; LANES] {
    a[o..o + LANES].try_into().expect("block in bounds")
}

#[inline(always)]
fn block_mut(a: &mut [f64], o: usize) -> &mut [f64; LANES] {
    (&mut a[o..o + LANES]).try_into().expect("block in bounds")
}

/// The lanes added in a fixed order.
#[inline(always)]
fn sum_lanes(a: &[f64; LANES]) -> f64 {
    ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]))
}

/// Runs `$body` for each full block of [`LANES`] elements of `0..n`, `$o` its first index
/// (the kernels do the tail element by element, into lane `k mod LANES`).
macro_rules! for_blocks {
    ($n:expr, |$o:ident| $body:block) => {{
        let n = $n;
        let full = n - n % LANES;
        let mut $o = 0;
        while $o < full {
            $body
            $o += LANES;
        }
    }};
}

multiversion! {
/// `out = A v` over one row's cells (`out` is that row's slice) and returns `v·out` over
/// them, with the same grouping of the sum as the red-black operator: `d v − ((w_up v_up +
/// w_down v_down) + (w_left v_left + w_right v_right))`.
fn stencil_row<C: Coef>(row: &Row, v: &[f64], c: &Coefficients<C>, out: &mut [f64]) -> f64 {
    let (s, n) = (row.start, row.len);
    let shifted = |offset: isize| &v[(s as isize + offset) as usize..][..n];
    let (vc, vl, vr, vu, vd) = (&v[s..s + n], shifted(-1), shifted(1), shifted(row.up), shifted(row.down));
    let (wu, wd, wr, wl) = (&c.up[s..s + n], &c.down[s..s + n], &c.right[s..s + n], &c.right[s - 1..s - 1 + n]);
    let out = &mut out[..n];
    let f = into_f64::<C>;
    // Without a shift the diagonal is `((up + down) + left) + right`: `0 + up` is `up`.
    let diag = |sh: Option<&[C]>, k: usize| {
        let base = match sh {
            Some(sh) => f(sh[k]) + f(wu[k]),
            None => f(wu[k]),
        };
        ((base + f(wd[k])) + f(wl[k])) + f(wr[k])
    };
    let node = |sh: Option<&[C]>, k: usize| {
        diag(sh, k) * vc[k] - ((f(wu[k]) * vu[k] + f(wd[k]) * vd[k]) + (f(wl[k]) * vl[k] + f(wr[k]) * vr[k]))
    };
    let mut acc = [0.0; LANES];
    let shift = c.has_shift.then(|| &c.shift[s..s + n]);
    // One loop per case, so that neither tests for the shift per cell.
    macro_rules! blocks {
        ($sh:expr) => {
            for_blocks!(n, |o| {
                let (vc_, vl_, vr_, vu_, vd_) = (block(vc, o), block(vl, o), block(vr, o), block(vu, o), block(vd, o));
                let (wu_, wd_, wr_, wl_) = (block(wu, o), block(wd, o), block(wr, o), block(wl, o));
                let sh_ = $sh.map(|sh: &[C]| block(sh, o));
                let y = block_mut(out, o);
                for l in 0..LANES {
                    let base = match sh_ {
                        Some(sh_) => f(sh_[l]) + f(wu_[l]),
                        None => f(wu_[l]),
                    };
                    let d = ((base + f(wd_[l])) + f(wl_[l])) + f(wr_[l]);
                    let v = d * vc_[l]
                        - ((f(wu_[l]) * vu_[l] + f(wd_[l]) * vd_[l]) + (f(wl_[l]) * vl_[l] + f(wr_[l]) * vr_[l]));
                    y[l] = v;
                    acc[l] += vc_[l] * v;
                }
            })
        };
    }
    match shift {
        Some(sh) => blocks!(Some(sh)),
        None => blocks!(None::<&[C]>),
    }
    for k in n - n % LANES..n {
        let v = node(shift, k);
        out[k] = v;
        acc[k % LANES] += vc[k] * v;
    }
    sum_lanes(&acc)
}
}

multiversion! {
/// `r = b − r` (r holding `A x`); returns `(b·b, r·D⁻¹r)`.
fn initial_residual<C: Coef>(b: &[f64], inv: &[C], r: &mut [f64]) -> (f64, f64) {
    let n = r.len();
    let (b, inv) = (&b[..n], &inv[..n]);
    let mut bb = [0.0; LANES];
    let mut rz = [0.0; LANES];
    for k in 0..n {
        let v = b[k] - r[k];
        r[k] = v;
        let z = v * into_f64(inv[k]);
        bb[k % LANES] += b[k] * b[k];
        rz[k % LANES] += v * z;
    }
    (sum_lanes(&bb), sum_lanes(&rz))
}
}

multiversion! {
/// `r −= αq`; returns `(r·r, r·D⁻¹r)` of the new `r`.
fn advance<C: Coef>(alpha: f64, r: &mut [f64], q: &[f64], inv: &[C]) -> (f64, f64) {
    let n = r.len();
    let (q, inv) = (&q[..n], &inv[..n]);
    let mut rr = [0.0; LANES];
    let mut rz = [0.0; LANES];
    for_blocks!(n, |o| {
        let r_ = block_mut(r, o);
        let (q_, i_) = (block(q, o), block(inv, o));
        for l in 0..LANES {
            let v = r_[l] - alpha * q_[l];
            r_[l] = v;
            rr[l] += v * v;
            rz[l] += v * (v * into_f64(i_[l]));
        }
    });
    for k in n - n % LANES..n {
        let v = r[k] - alpha * q[k];
        r[k] = v;
        rr[k % LANES] += v * v;
        rz[k % LANES] += v * (v * into_f64(inv[k]));
    }
    (sum_lanes(&rr), sum_lanes(&rz))
}
}

multiversion! {
/// `x += αp`.
fn move_x<C: Coef>(alpha: f64, p: &[f64], x: &mut [f64]) -> () {
    let n = x.len();
    let p = &p[..n];
    for k in 0..n {
        x[k] += alpha * p[k];
    }
}
}

multiversion! {
/// The first step's direction `p = D⁻¹r`, or else `x += αp` (where `x` is given) and then
/// `p = D⁻¹r + βp`.
fn new_direction<C: Coef>(first: bool, alpha: f64, beta: f64, r: &[f64], inv: &[C], x: Option<&mut [f64]>, p: &mut [f64]) -> () {
    let n = p.len();
    let (r, inv) = (&r[..n], &inv[..n]);
    if first {
        for k in 0..n {
            p[k] = r[k] * into_f64(inv[k]);
        }
    } else if let Some(x) = x {
        let x = &mut x[..n];
        for k in 0..n {
            x[k] += alpha * p[k];
            p[k] = r[k] * into_f64(inv[k]) + beta * p[k];
        }
    } else {
        for k in 0..n {
            p[k] = r[k] * into_f64(inv[k]) + beta * p[k];
        }
    }
}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::PixelGrid;
    use crate::solver::{CgSolver, N_SLOTS, NodeCoord, Preconditioner};

    /// A BiNI-like operator on an irregular mask (holes, rows split into several runs, empty
    /// rows between parts): random symmetric edge weights, a shift on some pixels, one
    /// isolated pixel. Without `with_shift` no pixel has a shift (BiNI without a prior: the
    /// stencil streams no shift array).
    fn test_problem(width: u32, height: u32, with_shift: bool) -> (PixelGrid, Laplacian) {
        let inside = |r: u32, c: u32| {
            let (dr, dc) = (r as f64 - height as f64 / 2.0, c as f64 - width as f64 / 2.0);
            let disc = dr * dr + dc * dc < (height as f64 / 2.2).powi(2);
            disc && (r * 7 + c * 3) % 11 != 0 && r != height / 3 && !(c > width / 2 && c < width / 2 + 3)
        };
        let mut mask: Vec<bool> = (0..height).flat_map(|r| (0..width).map(move |c| inside(r, c))).collect();
        mask[(width + 1) as usize] = true; // isolated corner pixel
        let grid = PixelGrid::new(width, height, &mask);
        let n = grid.n_pixels();
        let mut rand = crate::solver::tests::uniform(0x2545f4914f6cdd1d);
        let mut op = Laplacian { nbr: vec![[0; N_SLOTS]; n], weight: vec![[0.0; N_SLOTS]; n], shift: vec![0.0; n] };
        for i in 0..n {
            let nb = [grid.up[i], grid.down[i], grid.left[i], grid.right[i]];
            for (s, &j) in nb.iter().enumerate() {
                op.nbr[i][s] = if j == NO_PIXEL { i as u32 } else { j };
            }
            op.nbr[i][SLOT_PARTNER] = i as u32;
            if with_shift && i % 13 == 0 {
                op.shift[i] = 1e-3;
            }
        }
        // Each edge once, from its upper / left end; `a + b` on both ends as the assembly does.
        for i in 0..n {
            for (s, back) in [(SLOT_DOWN, SLOT_UP), (SLOT_RIGHT, SLOT_LEFT)] {
                let j = op.nbr[i][s] as usize;
                if j != i {
                    let (a, b) = (0.05 + rand(), rand() * 0.5);
                    op.weight[i][s] = a + b;
                    op.weight[j][back] = b + a;
                }
            }
        }
        (grid, op)
    }

    fn coords(grid: &PixelGrid) -> Vec<NodeCoord> {
        grid.pixels.iter().map(|&(row, col)| NodeCoord { layer: 0, row, col }).collect()
    }

    /// Whether coefficients of type `C` are the assembled operator bit for bit.
    fn exact<C>() -> bool {
        size_of::<C>() == 8
    }

    #[test]
    fn the_stencil_equals_the_assembled_operator() {
        for with_shift in [true, false] {
            check_operator::<f64>(with_shift);
            check_operator::<f32>(with_shift);
        }
    }

    fn check_operator<C: Coef>(with_shift: bool) {
        let (grid, op) = test_problem(57, 41, with_shift);
        let n = grid.n_pixels();
        let mut cg = StencilCg::<C>::new(&grid.pixels, grid.width, 1);
        cg.update(&op);
        assert_eq!(cg.coef.has_shift, with_shift);
        let v: Vec<f64> = (0..n).map(|i| ((i * 31 % 97) as f64 - 48.0) / 10.0).collect();
        let mut expected = vec![0.0; n];
        op.apply(&v, &mut expected);
        let mut cells = vec![0.0; cg.x.len()];
        for (i, &c) in cg.cell_of_pixel.iter().enumerate() {
            cells[c as usize] = v[i];
        }
        let mut out = vec![f64::NAN; cells.len()];
        for row in &cg.rows {
            stencil_row(Isa::detect(), row, &cells, &cg.coef, &mut out[row.cells()]);
        }
        // Rounding the coefficients to f32 moves each term by at most 2⁻²⁴ of itself.
        let tol = if exact::<C>() { 1e-12 } else { 1.5e-7 };
        for (i, &c) in cg.cell_of_pixel.iter().enumerate() {
            let got = out[c as usize];
            let d = op.shift[i] + op.weight[i].iter().sum::<f64>();
            let terms = d * v[i].abs() + (0..N_SLOTS).map(|s| op.weight[i][s] * v[op.nbr[i][s] as usize].abs()).sum::<f64>();
            assert!((got - expected[i]).abs() <= tol * terms.max(1e-300), "pixel {i}: {got} vs {}", expected[i]);
            if exact::<C>() {
                // Bit for bit the red-black operator's row: the assembled diagonal (shift, then
                // up, down, left, right and partner weights) and its grouping of the products.
                let (a, at) = (&op.weight[i], |s: usize| v[op.nbr[i][s] as usize]);
                let d = op.shift[i] + a[SLOT_UP] + a[SLOT_DOWN] + a[SLOT_LEFT] + a[SLOT_RIGHT] + a[SLOT_PARTNER];
                let row = d * v[i] - ((a[SLOT_UP] * at(SLOT_UP) + a[SLOT_DOWN] * at(SLOT_DOWN)) + (a[SLOT_LEFT] * at(SLOT_LEFT) + a[SLOT_RIGHT] * at(SLOT_RIGHT)));
                // (Zeros compare as values: a missing neighbour's 0 × another cell's value may
                // carry the other sign.)
                assert!(got == row && (got == 0.0 || got.to_bits() == row.to_bits()), "pixel {i}: {got} vs {row}");
            }
        }
        // Padding cells have a zero row.
        let mut is_pixel = vec![false; cells.len()];
        cg.cell_of_pixel.iter().for_each(|&c| is_pixel[c as usize] = true);
        for row in &cg.rows {
            for c in row.cells().filter(|&c| !is_pixel[c]) {
                assert_eq!(out[c], 0.0, "padding cell {c}");
            }
        }
    }

    /// `‖b − A x‖ / ‖b‖` with the assembled (f64) operator.
    fn relative_residual(op: &Laplacian, b: &[f64], x: &[f64]) -> f64 {
        let mut ax = vec![0.0; b.len()];
        op.apply(x, &mut ax);
        let r: f64 = ax.iter().zip(b).map(|(a, b)| (a - b).powi(2)).sum();
        (r / b.iter().map(|v| v * v).sum::<f64>()).sqrt()
    }

    /// The stencil CG against the red-black Jacobi CG (the reference-exact path before it):
    /// the same arithmetic per node, dot products summed in another order. With f64
    /// coefficients the iterates agree to rounding and the step counts match; with f32
    /// coefficients (the operator rounded to 1 part in 1.7e7) the steps agree to 2 % and
    /// both solutions meet the tolerance on the f64 operator.
    #[test]
    fn the_stencil_cg_agrees_with_the_red_black_jacobi_cg() {
        for with_shift in [true, false] {
            check_against_red_black::<f64>(with_shift);
            check_against_red_black::<f32>(with_shift);
        }
    }

    fn check_against_red_black<C: Coef>(with_shift: bool) {
        let (grid, op) = test_problem(83, 71, with_shift);
        let n = grid.n_pixels();
        let x_true: Vec<f64> = (0..n).map(|i| ((i * 13 % 41) as f64).sin()).collect();
        let mut b = vec![0.0; n];
        op.apply(&x_true, &mut b);
        let x0: Vec<f64> = (0..n).map(|i| ((i * 7 % 19) as f64 - 9.0) * 0.01).collect();
        for (tol, max_iter) in [(1e-3, 5000), (1e-5, 5000), (1e-8, 25)] {
            let mut reference = CgSolver::new(&op, &coords(&grid), Preconditioner::Jacobi);
            let mut x_ref = x0.clone();
            let steps_ref = reference.solve(&b, &mut x_ref, tol, max_iter).iterations;
            for (threads, force_solo) in [(1, None), (2, Some(false)), (3, Some(false)), (2, Some(true)), (3, Some(true))] {
                let mut cg = StencilCg::<C>::new(&grid.pixels, grid.width, threads);
                cg.force_solo = force_solo;
                cg.update(&op);
                let mut x = x0.clone();
                let steps = cg.solve(&b, &mut x, tol, max_iter).iterations;
                let scale = x_ref.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let diff = x.iter().zip(&x_ref).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
                let (res, res_ref) = (relative_residual(&op, &b, &x), relative_residual(&op, &b, &x_ref));
                let what = format!(
                    "{} coefficients, tol {tol:e}, {threads} threads (alone after {STEPS_BEFORE_SOLO} steps: {force_solo:?}): steps {steps} vs {steps_ref}, max |Δx| {diff:e} of {scale:e}, \
                     residual {res:e} vs {res_ref:e}",
                    std::any::type_name::<C>()
                );
                eprintln!("{what}");
                if exact::<C>() {
                    assert_eq!(steps, steps_ref, "{what}");
                    assert!(diff <= 1e-9 * scale, "{what}");
                } else {
                    assert!(steps.abs_diff(steps_ref) <= 1.max(steps_ref / 50), "{what}");
                    assert!(diff <= 1e-4 * scale, "{what}");
                    if steps < max_iter {
                        assert!(res <= 1.05 * tol && res_ref <= 1.05 * tol, "{what}");
                    } else {
                        assert!(diff <= 1e-5 * scale, "{what}");
                    }
                }
            }
        }
    }

    #[test]
    fn the_result_does_not_depend_on_the_thread_count() {
        check_thread_count::<f64>();
        check_thread_count::<f32>();
    }

    fn check_thread_count<C: Coef>() {
        let (grid, op) = test_problem(120, 90, true);
        let n = grid.n_pixels();
        let b: Vec<f64> = (0..n).map(|i| ((i * 17 % 23) as f64 - 11.0) * 0.1).collect();
        let mean = b.iter().sum::<f64>() / n as f64;
        let b: Vec<f64> = b.iter().map(|v| v - mean).collect();
        let mut results = Vec::new();
        // The leader finishing alone after the timed steps (a busy host) gives the same bits.
        for (threads, force_solo) in [(1, None), (2, Some(false)), (3, Some(false)), (4, Some(false)), (2, Some(true)), (3, Some(true)), (4, Some(true))] {
            let mut cg = StencilCg::<C>::new(&grid.pixels, grid.width, threads);
            assert_eq!(cg.parts.len(), threads);
            cg.force_solo = force_solo;
            cg.update(&op);
            let mut x = vec![0.0; n];
            let steps = cg.solve(&b, &mut x, 1e-6, 5000).iterations;
            assert!(steps > STEPS_BEFORE_SOLO);
            results.push((steps, x));
        }
        for r in &results[1..] {
            assert_eq!(r.0, results[0].0);
            assert!(r.1.iter().zip(&results[0].1).all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }
}

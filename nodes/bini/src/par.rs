//! Fixed-chunk data parallelism for the solver's passes: a pass over a long array is split into
//! chunks of [`CHUNK`] elements that run on the rayon pool (the one the engine installs for the
//! node), and per-chunk partial sums are added in chunk order, so every result is the same for
//! any number of threads. Short passes stay on the calling thread.

use std::ops::Range;

use rayon::prelude::*;

/// A per-chunk partial result: a sum, or several sums.
pub(crate) trait Partial: Copy + Send + Default + std::ops::AddAssign {}
impl Partial for f64 {}

/// Two sums computed in one pass.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Sums2(pub f64, pub f64);

impl std::ops::AddAssign for Sums2 {
    fn add_assign(&mut self, other: Self) {
        self.0 += other.0;
        self.1 += other.1;
    }
}
impl Partial for Sums2 {}

/// Passes over fewer nodes than this run on the calling thread: below it the fork-join costs
/// more than the second core saves.
pub(crate) const PARALLEL_MIN_NODES: usize = 12_288;
/// Chunk length of the parallel passes (fixed, so that sums are added in the same order for
/// any thread count).
pub(crate) const CHUNK: usize = 4096;

/// Runs `kernel(range, out_chunk) -> partial` over `out` in fixed chunks (in parallel when `out`
/// is long) and returns the partial results added in chunk order.
pub(crate) fn chunked<T: Send, F>(out: &mut [T], kernel: F) -> f64
where
    F: Fn(Range<usize>, &mut [T]) -> f64 + Sync,
{
    let n = out.len();
    if n < PARALLEL_MIN_NODES {
        let mut total = 0.0;
        for (c, chunk) in out.chunks_mut(CHUNK).enumerate() {
            let start = c * CHUNK;
            total += kernel(start..start + chunk.len(), chunk);
        }
        return total;
    }
    let partials: Vec<f64> = out
        .par_chunks_mut(CHUNK)
        .enumerate()
        .map(|(c, chunk)| {
            let start = c * CHUNK;
            kernel(start..start + chunk.len(), chunk)
        })
        .collect();
    partials.iter().sum()
}

/// Like [`chunked`] over two outputs of the same length.
pub(crate) fn chunked2<A: Send, B: Send, P: Partial, F>(a: &mut [A], b: &mut [B], kernel: F) -> P
where
    F: Fn(Range<usize>, &mut [A], &mut [B]) -> P + Sync,
{
    let n = a.len();
    debug_assert_eq!(n, b.len());
    if n < PARALLEL_MIN_NODES {
        let mut total = P::default();
        for (c, (ca, cb)) in a.chunks_mut(CHUNK).zip(b.chunks_mut(CHUNK)).enumerate() {
            let start = c * CHUNK;
            total += kernel(start..start + ca.len(), ca, cb);
        }
        return total;
    }
    let partials: Vec<P> = a
        .par_chunks_mut(CHUNK)
        .zip(b.par_chunks_mut(CHUNK))
        .enumerate()
        .map(|(c, (ca, cb))| {
            let start = c * CHUNK;
            kernel(start..start + ca.len(), ca, cb)
        })
        .collect();
    partials.into_iter().fold(P::default(), |mut t, p| {
        t += p;
        t
    })
}

/// Like [`chunked`] over three outputs of the same length.
pub(crate) fn chunked3<A: Send, B: Send, C: Send, F>(a: &mut [A], b: &mut [B], c: &mut [C], kernel: F) -> f64
where
    F: Fn(Range<usize>, &mut [A], &mut [B], &mut [C]) -> f64 + Sync,
{
    let n = a.len();
    debug_assert!(n == b.len() && n == c.len());
    let run = |(k, ((ca, cb), cc)): (usize, ((&mut [A], &mut [B]), &mut [C]))| {
        let start = k * CHUNK;
        kernel(start..start + ca.len(), ca, cb, cc)
    };
    if n < PARALLEL_MIN_NODES {
        return a.chunks_mut(CHUNK).zip(b.chunks_mut(CHUNK)).zip(c.chunks_mut(CHUNK)).enumerate().map(run).sum();
    }
    let partials: Vec<f64> =
        a.par_chunks_mut(CHUNK).zip(b.par_chunks_mut(CHUNK)).zip(c.par_chunks_mut(CHUNK)).enumerate().map(run).collect();
    partials.iter().sum()
}

/// Like [`chunked`] for a reduction that writes nothing.
pub(crate) fn chunked_sum<F>(n: usize, kernel: F) -> f64
where
    F: Fn(Range<usize>) -> f64 + Sync,
{
    let ranges = (0..n.div_ceil(CHUNK)).map(|c| c * CHUNK..((c + 1) * CHUNK).min(n));
    if n < PARALLEL_MIN_NODES {
        return ranges.map(kernel).sum();
    }
    let partials: Vec<f64> = ranges.collect::<Vec<_>>().into_par_iter().map(&kernel).collect();
    partials.iter().sum()
}


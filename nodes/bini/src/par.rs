//! Fixed-chunk data parallelism for the solver's passes: a pass over a long array is split into
//! chunks of [`CHUNK`] elements that run on the rayon pool (the one the engine installs for the
//! node), and per-chunk partial sums are added in chunk order, so every result is the same for
//! any number of threads. Short passes stay on the calling thread.

use std::ops::Range;

use rayon::prelude::*;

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
pub(crate) fn chunked2<A: Send, B: Send, F>(a: &mut [A], b: &mut [B], kernel: F) -> f64
where
    F: Fn(Range<usize>, &mut [A], &mut [B]) -> f64 + Sync,
{
    let n = a.len();
    debug_assert_eq!(n, b.len());
    if n < PARALLEL_MIN_NODES {
        let mut total = 0.0;
        for (c, (ca, cb)) in a.chunks_mut(CHUNK).zip(b.chunks_mut(CHUNK)).enumerate() {
            let start = c * CHUNK;
            total += kernel(start..start + ca.len(), ca, cb);
        }
        return total;
    }
    let partials: Vec<f64> = a
        .par_chunks_mut(CHUNK)
        .zip(b.par_chunks_mut(CHUNK))
        .enumerate()
        .map(|(c, (ca, cb))| {
            let start = c * CHUNK;
            kernel(start..start + ca.len(), ca, cb)
        })
        .collect();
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


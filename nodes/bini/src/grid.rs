//! The integration domain: mask pixels numbered checkerboard-first (see [`PixelGrid`]), with their 4-neighbours.

/// Marks a missing neighbour.
pub const NO_PIXEL: u32 = u32::MAX;

/// Mask pixels and their neighbours inside the mask. `up` is the row above (row − 1), `down`
/// the row below. Pixels are numbered checkerboard-first: all pixels with even `row + col` in
/// raster order (row-major, row 0 at the top), then all odd ones. Every 4-neighbour of a pixel
/// has the other parity, which is the red-black numbering the solver works in: with this order
/// its renumbering is a few contiguous block moves instead of a scattered gather.
#[derive(Debug, Clone)]
pub struct PixelGrid {
    pub width: u32,
    pub height: u32,
    /// `(row, col)` of each pixel.
    pub pixels: Vec<(u32, u32)>,
    /// Grid cell → pixel index or [`NO_PIXEL`].
    pub index_of_cell: Vec<u32>,
    pub up: Vec<u32>,
    pub down: Vec<u32>,
    pub left: Vec<u32>,
    pub right: Vec<u32>,
}

impl PixelGrid {
    /// Numbers the pixels of `mask` (row-major, `width × height`).
    pub fn new(width: u32, height: u32, mask: &[bool]) -> Self {
        let (w, h) = (width as usize, height as usize);
        let mut index_of_cell = vec![NO_PIXEL; w * h];
        let mut pixels = Vec::new();
        for parity in 0..2 {
            for row in 0..h {
                for col in ((row + parity) % 2..w).step_by(2) {
                    if mask[row * w + col] {
                        index_of_cell[row * w + col] = pixels.len() as u32;
                        pixels.push((row as u32, col as u32));
                    }
                }
            }
        }
        let at = |row: isize, col: isize| -> u32 {
            if row < 0 || col < 0 || row as usize >= h || col as usize >= w {
                NO_PIXEL
            } else {
                index_of_cell[row as usize * w + col as usize]
            }
        };
        let mut up = Vec::with_capacity(pixels.len());
        let mut down = Vec::with_capacity(pixels.len());
        let mut left = Vec::with_capacity(pixels.len());
        let mut right = Vec::with_capacity(pixels.len());
        for &(row, col) in &pixels {
            let (r, c) = (row as isize, col as isize);
            up.push(at(r - 1, c));
            down.push(at(r + 1, c));
            left.push(at(r, c - 1));
            right.push(at(r, c + 1));
        }
        PixelGrid { width, height, pixels, index_of_cell, up, down, left, right }
    }

    pub fn n_pixels(&self) -> usize {
        self.pixels.len()
    }

    /// Number of 4-neighbour links (each counted once).
    pub fn n_links(&self) -> usize {
        self.down.iter().chain(&self.right).filter(|&&j| j != NO_PIXEL).count()
    }

    /// ECON's silhouette set ∂Ω: pixels that are not interior, where interior means all four
    /// neighbours are in the mask and at least one of them also has all four.
    pub fn boundary(&self) -> Vec<bool> {
        let full: Vec<bool> = (0..self.n_pixels())
            .map(|i| [self.up[i], self.down[i], self.left[i], self.right[i]].iter().all(|&j| j != NO_PIXEL))
            .collect();
        (0..self.n_pixels())
            .map(|i| {
                let nbrs = [self.up[i], self.down[i], self.left[i], self.right[i]];
                let interior = full[i] && nbrs.iter().any(|&j| full[j as usize]);
                !interior
            })
            .collect()
    }

    /// Scatters per-pixel values onto the full grid, NaN outside.
    pub fn to_image(&self, values: &[f64]) -> Vec<f64> {
        let mut out = vec![f64::NAN; self.width as usize * self.height as usize];
        for (&(row, col), &v) in self.pixels.iter().zip(values) {
            out[row as usize * self.width as usize + col as usize] = v;
        }
        out
    }

    /// Gathers the grid values at the mask pixels.
    pub fn gather<T: Copy>(&self, image: &[T]) -> Vec<T> {
        self.pixels.iter().map(|&(row, col)| image[row as usize * self.width as usize + col as usize]).collect()
    }
}

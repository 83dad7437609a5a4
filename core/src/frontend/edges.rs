//! Edge pixels by directional Sobel operators (paper section 3.2.1, Eq. 3).
//!
//! `Sobel_left = [1 0 -1; 2 0 -2; 1 0 -1]` and `Sobel_right = -Sobel_left`, applied by
//! correlation (as `cv2.filter2D` does): `L(v, u) = sum_k Sobel_left(k) I(v + dv, u + du)`,
//! `R = -L`. A pixel is a candidate when `L > T` (an edge with the bright side on the left) or
//! `R > T` (bright side on the right), i.e. `|L| > T`, with `T` on the raw response of a 0..255
//! image: 50 for the reflectance map, 80 for the camera (appendix A.2). The one-pixel border has
//! no response. On the reflectance map only pixels that hold a point (index map) are candidates,
//! since an edge pixel must lead back to a 3D point; the wavelet filter may have given empty
//! pixels a value, and those are skipped.
//!
//! **Selection of at most N pixels (ours; the paper does not say).** The image is cut into
//! cells (8 x 8 by default). Candidates are ranked inside their cell by strength `|L|`
//! (ties: lower pixel index first). Selection goes by rank: every cell's strongest, then every
//! cell's second strongest, and so on; within the rank where the budget runs out, the strongest
//! candidates of that rank win (ties: lower pixel index). So a textured patch cannot take the
//! budget from the rest of the image, and strength still decides inside a cell. Fewer than N
//! candidates means all of them are returned; the count is reported, never padded.

use super::azimuth_window::AzimuthWindow;
use super::error::FrontendError;
use super::image::{Grey, IndexMap};

/// The most pixels a selection cell may hold.
pub const MAX_CELL_PIXELS: usize = 256;

/// One edge pixel `o = (u, v)` of `O_r` or `O_c`, with its Sobel response.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct EdgePixel {
    /// Column, pixels.
    pub u: u16,
    /// Row, pixels.
    pub v: u16,
    /// `Sobel_left` response `L` (0..255 image scale); positive: the left operator fired,
    /// negative: the right one did (`R = -L`).
    pub response: f32,
}

impl EdgePixel {
    /// The pixel at `(0, 0)` with no response (empty storage).
    pub const ZERO: Self = Self {
        u: 0,
        v: 0,
        response: 0.0,
    };

    /// Strength `|L|`, the selection key.
    pub fn strength(&self) -> f32 {
        libm::fabsf(self.response)
    }
}

/// Settings of edge-pixel extraction.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct EdgeConfig {
    /// Threshold `T` on the Sobel response of the 0..255 image.
    pub threshold: f32,
    /// Most pixels to select, `N` (3000).
    pub max_pixels: usize,
    /// Selection cell width, pixels.
    pub cell_width: usize,
    /// Selection cell height, pixels.
    pub cell_height: usize,
}

impl EdgeConfig {
    /// The reflectance map: `T = 50`, `N_r = 3000`, 8 x 8 cells.
    pub const REFLECTANCE: Self = Self {
        threshold: 50.0,
        max_pixels: 3000,
        cell_width: 8,
        cell_height: 8,
    };
    /// The camera image: `T = 80`, `N_c = 3000`, 8 x 8 cells.
    pub const CAMERA: Self = Self {
        threshold: 80.0,
        ..Self::REFLECTANCE
    };
}

/// What the extraction found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct EdgeStats {
    /// Pixels over the threshold (and holding a point, when an index map was given).
    pub candidates: usize,
    /// Pixels selected and written, `min(candidates, N, out.len())`.
    pub selected: usize,
}

/// Writes the directional Sobel response `L` of every pixel into `response` (0 on the border).
pub fn sobel_left(image: Grey<'_>, response: &mut [f32]) -> Result<(), FrontendError> {
    let (h, w) = (image.height(), image.width());
    if response.len() < h * w {
        return Err(FrontendError::BufferTooSmall {
            needed: h * w,
            got: response.len(),
        });
    }
    let px = image.pixels();
    let out = &mut response[..h * w];
    if h < 3 || w < 3 {
        out.fill(0.0);
        return Ok(());
    }
    // Only the border has no response: every other pixel is written below.
    out[..w].fill(0.0);
    out[(h - 1) * w..].fill(0.0);
    for y in 1..h - 1 {
        out[y * w] = 0.0;
        out[y * w + w - 1] = 0.0;
        let a = &px[(y - 1) * w..][..w];
        let b = &px[y * w..][..w];
        let c = &px[(y + 1) * w..][..w];
        let o = &mut out[y * w + 1..][..w - 2];
        let cols = a.iter().zip(&a[2..]).zip(b.iter().zip(&b[2..]));
        let cols = cols.zip(c.iter().zip(&c[2..]));
        for (o, (((a0, a2), (b0, b2)), (c0, c2))) in o.iter_mut().zip(cols) {
            *o = (a0 - a2) + 2.0 * (b0 - b2) + (c0 - c2);
        }
    }
    Ok(())
}

/// Extracts and selects edge pixels of `image` into `out` (up to `min(N, out.len())`).
///
/// `valid`, when given, must have the image's shape: only pixels holding a point are candidates.
/// `scratch` needs `H x W` values and ends up holding the candidate responses (0 elsewhere).
pub fn edge_pixels(
    image: Grey<'_>,
    valid: Option<&IndexMap<'_>>,
    cfg: &EdgeConfig,
    scratch: &mut [f32],
    out: &mut [EdgePixel],
) -> Result<EdgeStats, FrontendError> {
    extract(image, valid, None, cfg, scratch, out)
}

/// [`edge_pixels`] with candidates only in the columns of `window` (the azimuth window the
/// camera sees, [`super::window`]); the window's map width must be the image's.
pub fn edge_pixels_in_window(
    image: Grey<'_>,
    valid: Option<&IndexMap<'_>>,
    window: &AzimuthWindow,
    cfg: &EdgeConfig,
    scratch: &mut [f32],
    out: &mut [EdgePixel],
) -> Result<EdgeStats, FrontendError> {
    if window.map_width != image.width() {
        return Err(FrontendError::ShapeMismatch);
    }
    extract(image, valid, Some(window), cfg, scratch, out)
}

fn extract(
    image: Grey<'_>,
    valid: Option<&IndexMap<'_>>,
    window: Option<&AzimuthWindow>,
    cfg: &EdgeConfig,
    scratch: &mut [f32],
    out: &mut [EdgePixel],
) -> Result<EdgeStats, FrontendError> {
    check(image, valid, cfg)?;
    sobel_left(image, scratch)?;
    let width = image.width();
    let resp = &mut scratch[..image.height() * width];
    let t = cfg.threshold;
    let keep = |r: &mut f32, has_point: bool| {
        let fired = libm::fabsf(*r) > t && has_point;
        if !fired {
            *r = 0.0;
        }
        usize::from(fired)
    };
    let in_window = |k: usize| match window {
        Some(w) => w.contains(k % width),
        None => true,
    };
    let candidates = match (valid, window) {
        (Some(m), None) => resp
            .iter_mut()
            .zip(m.indices())
            .map(|(r, &i)| keep(r, i != IndexMap::EMPTY))
            .sum(),
        (None, None) => resp.iter_mut().map(|r| keep(r, true)).sum(),
        (Some(m), Some(_)) => resp
            .iter_mut()
            .zip(m.indices())
            .enumerate()
            .map(|(k, (r, &i))| keep(r, i != IndexMap::EMPTY && in_window(k)))
            .sum(),
        (None, Some(_)) => resp
            .iter_mut()
            .enumerate()
            .map(|(k, r)| keep(r, in_window(k)))
            .sum(),
    };
    let budget = cfg.max_pixels.min(out.len());
    let grid = Grid::new(image, cfg);
    let selected = select(resp, &grid, budget, out);
    Ok(EdgeStats {
        candidates,
        selected,
    })
}

fn check(
    image: Grey<'_>,
    valid: Option<&IndexMap<'_>>,
    cfg: &EdgeConfig,
) -> Result<(), FrontendError> {
    let cell = cfg.cell_width.saturating_mul(cfg.cell_height);
    if cell == 0 || cell > MAX_CELL_PIXELS || !cfg.threshold.is_finite() {
        return Err(FrontendError::InvalidConfig);
    }
    if image.width() > usize::from(u16::MAX) || image.height() > usize::from(u16::MAX) {
        return Err(FrontendError::InvalidConfig);
    }
    match valid {
        Some(m) if m.height() != image.height() || m.width() != image.width() => {
            Err(FrontendError::ShapeMismatch)
        }
        _ => Ok(()),
    }
}

/// The selection cells over an image.
struct Grid {
    width: usize,
    height: usize,
    cw: usize,
    ch: usize,
}

impl Grid {
    fn new(image: Grey<'_>, cfg: &EdgeConfig) -> Self {
        Self {
            width: image.width(),
            height: image.height(),
            cw: cfg.cell_width,
            ch: cfg.cell_height,
        }
    }

    /// Calls `f` with each cell's candidate count.
    fn count_cells(&self, resp: &[f32], mut f: impl FnMut(usize)) {
        for y0 in (0..self.height).step_by(self.ch) {
            let rows = y0..(y0 + self.ch).min(self.height);
            for x0 in (0..self.width).step_by(self.cw) {
                let x1 = (x0 + self.cw).min(self.width);
                let n = rows.clone().map(|y| {
                    let row = &resp[y * self.width + x0..y * self.width + x1];
                    row.iter().filter(|&&r| r != 0.0).count()
                });
                f(n.sum());
            }
        }
    }

    /// Calls `f` with the first `top` of each cell's candidate keys ([`key`]), best
    /// first (a partial insertion sort, [`best_first`]), or with all of them in raster order when
    /// the cell has fewer than `top`.
    fn for_each_cell(&self, resp: &[f32], top: usize, mut f: impl FnMut(&[u64])) {
        let mut cell = [0u64; MAX_CELL_PIXELS];
        for y0 in (0..self.height).step_by(self.ch) {
            for x0 in (0..self.width).step_by(self.cw) {
                let n = self.gather(resp, x0, y0, &mut cell);
                let c = &mut cell[..n];
                // With fewer than `top` candidates all are taken whole: no order needed.
                if top <= n {
                    best_first(c, top);
                }
                f(&c[..top.min(n)]);
            }
        }
    }

    fn gather(&self, resp: &[f32], x0: usize, y0: usize, cell: &mut [u64]) -> usize {
        let mut n = 0;
        let x1 = (x0 + self.cw).min(self.width);
        for y in y0..(y0 + self.ch).min(self.height) {
            let row = &resp[y * self.width + x0..y * self.width + x1];
            for (dx, &r) in row.iter().enumerate() {
                // Branch-free compaction: always write, advance only for a candidate (a cell
                // has at most MAX_CELL_PIXELS pixels, so `n` stays in bounds).
                if let Some(slot) = cell.get_mut(n) {
                    *slot = key(libm::fabsf(r), (y * self.width + x0 + dx) as u32);
                }
                n += usize::from(r != 0.0);
            }
        }
        n
    }
}

/// Puts the `top` largest of the distinct keys `c` into `c[..top]`, largest first (`top <=
/// c.len()`; the rest of `c` is left unspecified). By insertion: a key that does not beat the
/// `top`-th best so far costs one compare, so a cell of `n` costs about `n` compares rather
/// than the `top n` of a selection sort.
fn best_first(c: &mut [u64], top: usize) {
    if top == 0 {
        return;
    }
    for k in 0..c.len() {
        let v = c[k];
        let filled = k.min(top);
        if filled == top && v <= c[top - 1] {
            continue;
        }
        let mut p = filled.min(top - 1);
        while p > 0 && c[p - 1] < v {
            c[p] = c[p - 1];
            p -= 1;
        }
        c[p] = v;
    }
}

/// Selection key of a candidate: larger is better. The strength's bits (a non-negative finite
/// `f32` orders like its bits) above the complemented pixel index (lower index wins ties).
#[inline]
fn key(strength: f32, index: u32) -> u64 {
    (u64::from(strength.to_bits()) << 32) | u64::from(!index)
}

#[inline]
fn index_of(key: u64) -> u32 {
    !(key as u32)
}

/// Rank-by-rank selection (module doc) of up to `budget` candidates into `out`.
fn select(resp: &[f32], grid: &Grid, budget: usize, out: &mut [EdgePixel]) -> usize {
    // hist[k] = number of cells with more than k candidates = candidates of rank k.
    let mut hist = [0usize; MAX_CELL_PIXELS];
    grid.count_cells(resp, |n| hist[..n].iter_mut().for_each(|h| *h += 1));
    let total: usize = hist.iter().sum();
    let take = total.min(budget);
    // Ranks below `full` are taken whole; rank `full` shares what is left.
    let (mut full, mut before) = (0usize, 0usize);
    while full < MAX_CELL_PIXELS && before + hist[full] <= take {
        before += hist[full];
        full += 1;
    }
    let rest = take - before;
    let (whole, partial) = out[..take].split_at_mut(before);
    let mut heap = Heap {
        items: partial,
        len: 0,
    };
    let mut n = 0usize;
    grid.for_each_cell(resp, full + 1, |c| {
        for &cand in c.iter().take(full) {
            whole[n] = pixel(resp, grid.width, cand);
            n += 1;
        }
        if rest > 0 {
            if let Some(&cand) = c.get(full) {
                heap.offer(cand, resp, grid.width);
            }
        }
    });
    take
}

fn pixel(resp: &[f32], width: usize, k: u64) -> EdgePixel {
    let i = index_of(k) as usize;
    EdgePixel {
        u: (i % width) as u16,
        v: (i / width) as u16,
        response: resp.get(i).copied().unwrap_or(0.0),
    }
}

/// A bounded min-heap (worst candidate at the root) over the tail of the output.
struct Heap<'a> {
    items: &'a mut [EdgePixel],
    len: usize,
}

impl Heap<'_> {
    fn key(p: &EdgePixel, width: usize) -> u64 {
        key(p.strength(), u32::from(p.v) * width as u32 + u32::from(p.u))
    }

    fn offer(&mut self, cand: u64, resp: &[f32], width: usize) {
        let cap = self.items.len();
        if self.len < cap {
            self.items[self.len] = pixel(resp, width, cand);
            self.len += 1;
            self.sift_up(self.len - 1, width);
        } else if cap > 0 && cand > Self::key(&self.items[0], width) {
            self.items[0] = pixel(resp, width, cand);
            self.sift_down(0, width);
        }
    }

    /// True when `i` should sit above `j` (it is the worse of the two).
    fn worse(&self, i: usize, j: usize, width: usize) -> bool {
        Self::key(&self.items[i], width) < Self::key(&self.items[j], width)
    }

    fn sift_up(&mut self, mut i: usize, width: usize) {
        while i > 0 {
            let parent = (i - 1) / 2;
            if !self.worse(i, parent, width) {
                break;
            }
            self.items.swap(i, parent);
            i = parent;
        }
    }

    fn sift_down(&mut self, mut i: usize, width: usize) {
        loop {
            let (l, r) = (2 * i + 1, 2 * i + 2);
            let mut m = i;
            if l < self.len && self.worse(l, m, width) {
                m = l;
            }
            if r < self.len && self.worse(r, m, width) {
                m = r;
            }
            if m == i {
                break;
            }
            self.items.swap(i, m);
            i = m;
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    #[test]
    fn sobel_by_hand() {
        // A vertical step 0 | 100 between columns 1 and 2 of a 3 x 4 image.
        let px = [
            0.0, 0.0, 100.0, 100.0, 0.0, 0.0, 100.0, 100.0, 0.0, 0.0, 100.0, 100.0,
        ];
        let img = Grey::new(&px, 3, 4).unwrap();
        let mut r = [9.0f32; 12];
        sobel_left(img, &mut r).unwrap();
        // L = left - right: dark left, bright right -> negative (the right operator fires).
        assert_eq!(&r[4..8], &[0.0, -400.0, -400.0, 0.0]);
        assert!(r[..4].iter().chain(&r[8..]).all(|&v| v == 0.0));
    }

    fn stripes(px: &mut [f32; 16 * 32]) {
        // Bright stripes in u < 12 (response 800), one weak step 0 -> 30 at u = 20/21 (120).
        for v in 0..16 {
            for u in 0..32 {
                let on = u < 12 && (u / 2) % 2 == 1;
                px[v * 32 + u] = if on {
                    200.0
                } else if u > 20 {
                    30.0
                } else {
                    0.0
                };
            }
        }
    }

    #[test]
    fn a_window_keeps_only_its_columns_and_wraps() {
        let mut px = [0.0f32; 16 * 32];
        stripes(&mut px);
        let img = Grey::new(&px, 16, 32).unwrap();
        let cfg = EdgeConfig {
            max_pixels: 10_000,
            ..EdgeConfig::REFLECTANCE
        };
        let (mut scratch, mut out) = ([0.0f32; 16 * 32], [EdgePixel::default(); 512]);
        let all = edge_pixels(img, None, &cfg, &mut scratch, &mut out).unwrap();
        let full: std::vec::Vec<EdgePixel> = out[..all.selected].to_vec();
        // Columns 28..32 and 0..6 (wrapping): the candidates of the whole image in them, no more.
        let win = AzimuthWindow::new(28, 10, 32).unwrap();
        let st = edge_pixels_in_window(img, None, &win, &cfg, &mut scratch, &mut out).unwrap();
        let want = full
            .iter()
            .filter(|p| win.contains(usize::from(p.u)))
            .count();
        assert!(want > 0 && want < all.selected);
        assert_eq!((st.candidates, st.selected), (want, want));
        assert!(out[..st.selected]
            .iter()
            .all(|p| win.contains(usize::from(p.u))));
        let narrow = AzimuthWindow::new(0, 4, 16).unwrap();
        let e = edge_pixels_in_window(img, None, &narrow, &cfg, &mut scratch, &mut out);
        assert_eq!(e, Err(FrontendError::ShapeMismatch));
    }

    #[test]
    fn best_first_is_a_partial_sort() {
        let mut rng = crate::rng::SplitMix64::new(4);
        for n in [1usize, 2, 5, 64, 256] {
            for top in [0usize, 1, 2, 3, n / 2, n] {
                let top = top.min(n);
                let keys: std::vec::Vec<u64> = (0..n as u64)
                    .map(|i| (rng.next_u64() >> 40 << 32) | (i ^ 0xffff_ffff))
                    .collect();
                let mut c = keys.clone();
                best_first(&mut c, top);
                let mut want = keys;
                want.sort_unstable_by(|a, b| b.cmp(a));
                assert_eq!(c[..top], want[..top], "n {n} top {top}");
            }
        }
    }

    #[test]
    fn selection_spreads_over_cells_first() {
        let mut px = [0.0f32; 16 * 32];
        stripes(&mut px);
        let img = Grey::new(&px, 16, 32).unwrap();
        let cfg = EdgeConfig {
            threshold: 50.0,
            max_pixels: 10,
            cell_width: 8,
            cell_height: 8,
        };
        let mut scratch = [0.0f32; 16 * 32];
        let mut out = [EdgePixel::default(); 16];
        let st = edge_pixels(img, None, &cfg, &mut scratch, &mut out).unwrap();
        assert_eq!(st.selected, 10);
        // The weak edge at u = 20/21 (response 120) is in cells (1..2, 2): both rows of cells
        // get their strongest, even though the stripes (800) are far stronger.
        let weak = out[..10].iter().filter(|p| p.u >= 16).count();
        assert_eq!(weak, 2, "{:?}", &out[..10]);
        // Fewer candidates than N: all of them, reported.
        let all = EdgeConfig {
            max_pixels: 10_000,
            ..cfg
        };
        let mut big = [EdgePixel::default(); 1024];
        let st = edge_pixels(img, None, &all, &mut scratch, &mut big).unwrap();
        assert_eq!(st.selected, st.candidates);
        assert!(st.candidates < 1024);
    }

    #[test]
    fn index_map_masks_empty_pixels() {
        let mut px = [0.0f32; 16 * 32];
        stripes(&mut px);
        let img = Grey::new(&px, 16, 32).unwrap();
        let mut idx = [IndexMap::EMPTY; 16 * 32];
        idx[5 * 32 + 1] = 0;
        let valid = IndexMap::new(&mut idx, 16, 32).unwrap();
        let mut scratch = [0.0f32; 16 * 32];
        let mut out = [EdgePixel::default(); 8];
        let st = edge_pixels(
            img,
            Some(&valid),
            &EdgeConfig::REFLECTANCE,
            &mut scratch,
            &mut out,
        );
        assert_eq!(
            st,
            Ok(EdgeStats {
                candidates: 1,
                selected: 1
            })
        );
        assert_eq!((out[0].u, out[0].v), (1, 5));
        assert!(out[0].response < 0.0);
    }
}

//! The azimuth window of the map that the camera sees (beyond the paper).
//!
//! The reflectance map is the sensor-centred sweep over 360 deg; the camera sees about 70 deg
//! of it (the 512-pixel crop at f = 721 px of the half-resolution image), so of the `N_r` edge
//! pixels spread over the whole map only about one in ten can have a partner, and the matcher
//! hunts needles among them. The window stage finds the `width` map columns (circular) that the
//! camera looks into and lets the front end spend its LiDAR edge budget inside them:
//!
//! 1. the *view head* (`w . d_r + b`, trained with the network to say "this edge pixel's point
//!    lies in the camera's crop"; the CNN has fused the camera's global vector into `d_r`)
//!    scores each edge pixel of the whole map: `p_i = sigmoid(w . d_r,i + b)`;
//! 2. the column mass `m[u] = sum_{i : u_i = u} p_i`;
//! 3. the window is the start `s` of greatest `M(s) = sum_{u in [s, s + width)} m[u mod W]`;
//!    its confidence is the share of the mass inside it, `M(s) / sum_u m[u]` (`width / W` for
//!    a head that says nothing).
//!
//! The caller decides what to do with a low confidence (the registrar's caller falls back to
//! the whole map). With the ground truth at hand an *oracle window* is centred on the circular
//! mean column of the edge pixels whose points project into the crop ([`centred_on`]).

use super::azimuth_window::AzimuthWindow;
use super::edges::EdgePixel;
use super::error::FrontendError;

/// Settings of the window stage.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct WindowConfig {
    /// Columns of the window (256 of 1024: 90 deg, the crop's 70 deg and a margin).
    pub width: usize,
    /// Most LiDAR edge pixels selected inside the window (at most `N_r`).
    pub max_edges: usize,
    /// Least confidence ([`WindowEstimate::confidence`]) at which a caller should use the
    /// window rather than the whole map.
    pub min_confidence: f32,
}

impl WindowConfig {
    /// For a 64 x 1024 KITTI map.
    pub const KITTI: Self = Self {
        width: 256,
        max_edges: 1000,
        min_confidence: 0.5,
    };
}

/// The `width`-column window centred on column `centre` (fractional, any real; taken mod `W`).
pub fn centred_on(
    centre: f32,
    width: usize,
    map_width: usize,
) -> Result<AzimuthWindow, FrontendError> {
    if !centre.is_finite() || map_width == 0 {
        return Err(FrontendError::InvalidConfig);
    }
    let w = map_width as f32;
    let start = libm::roundf(centre - (width as f32 - 1.0) * 0.5);
    let start = ((start % w) + w) % w;
    AzimuthWindow::new(start as usize, width, map_width)
}

/// The circular mean column of `columns` (each in `0..map_width`), or `None` when they are
/// empty or cancel out (spread evenly round the map).
pub fn circular_mean_column(columns: impl Iterator<Item = usize>, map_width: usize) -> Option<f32> {
    if map_width == 0 {
        return None;
    }
    let k = 2.0 * core::f64::consts::PI / map_width as f64;
    let (mut s, mut c, mut n) = (0.0f64, 0.0f64, 0usize);
    for u in columns {
        let a = (u % map_width) as f64 * k;
        s += libm::sin(a);
        c += libm::cos(a);
        n += 1;
    }
    if n == 0 || libm::hypot(s, c) < 1e-9 * n as f64 {
        return None;
    }
    let a = libm::atan2(s, c);
    let a = if a < 0.0 {
        a + 2.0 * core::f64::consts::PI
    } else {
        a
    };
    Some((a / k) as f32)
}

/// The view head: `C` weights then a bias, the logit that an edge pixel's point is in view.
#[derive(Debug, Clone, Copy)]
pub struct ViewHead<'a> {
    weights: &'a [f32],
}

impl<'a> ViewHead<'a> {
    /// Floats a head of descriptor width `dim` holds: `dim + 1`.
    pub const fn weights_len(dim: usize) -> usize {
        dim + 1
    }

    /// A head over `weights` (`dim + 1` finite floats).
    pub fn new(dim: usize, weights: &'a [f32]) -> Result<Self, FrontendError> {
        if dim == 0 || weights.len() != Self::weights_len(dim) {
            return Err(FrontendError::InvalidConfig);
        }
        if let Some(index) = weights.iter().position(|w| !w.is_finite()) {
            return Err(FrontendError::NonFinite { index });
        }
        Ok(Self { weights })
    }

    /// Descriptor width `C`.
    pub fn dim(&self) -> usize {
        self.weights.len() - 1
    }

    /// `sigmoid(w . d + b)` of one descriptor (`C` floats).
    pub fn probability(&self, d: &[f32]) -> f32 {
        let (w, b) = self.weights.split_at(self.dim());
        let z: f32 = w.iter().zip(d).map(|(w, d)| w * d).sum::<f32>() + b[0];
        1.0 / (1.0 + libm::expf(-z.clamp(-80.0, 80.0)))
    }
}

/// The window the head picks, with its confidence (module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct WindowEstimate {
    /// The window of greatest view mass.
    pub window: AzimuthWindow,
    /// Share of the view mass inside it, `0..=1` (`width / W` for an uninformative head).
    pub confidence: f32,
}

/// Steps 1-3 of the module doc over the edge pixels `edges` and their descriptors
/// `descriptors` (row-major `N x C`), into a window of `width` columns of a `map_width`-column
/// map. `column_mass` is caller scratch of at least `map_width` floats.
pub fn estimate_window(
    head: &ViewHead<'_>,
    edges: &[EdgePixel],
    descriptors: &[f32],
    width: usize,
    map_width: usize,
    column_mass: &mut [f32],
) -> Result<WindowEstimate, FrontendError> {
    let c = head.dim();
    if width == 0 || map_width == 0 {
        return Err(FrontendError::InvalidConfig);
    }
    if edges.is_empty() {
        return Err(FrontendError::EmptyInput);
    }
    let needed = edges.len().saturating_mul(c);
    if descriptors.len() < needed {
        return Err(FrontendError::BufferTooSmall {
            needed,
            got: descriptors.len(),
        });
    }
    let got = column_mass.len();
    let mass = column_mass
        .get_mut(..map_width)
        .ok_or(FrontendError::BufferTooSmall {
            needed: map_width,
            got,
        })?;
    mass.fill(0.0);
    for (index, (e, d)) in edges.iter().zip(descriptors.chunks_exact(c)).enumerate() {
        let slot = mass
            .get_mut(usize::from(e.u))
            .ok_or(FrontendError::PixelOutOfBounds { index })?;
        *slot += head.probability(d);
    }
    Ok(best_window(mass, width.min(map_width)))
}

/// The start of greatest circular window sum over `mass` (lowest start on ties).
fn best_window(mass: &[f32], width: usize) -> WindowEstimate {
    let w = mass.len();
    let total: f32 = mass.iter().sum();
    let mut sum: f32 = mass[..width].iter().sum();
    let (mut best, mut best_start) = (sum, 0usize);
    for s in 1..w {
        sum += mass[(s + width - 1) % w] - mass[s - 1];
        if sum > best {
            (best, best_start) = (sum, s);
        }
    }
    let confidence = if total > 0.0 {
        (best / total).clamp(0.0, 1.0)
    } else {
        0.0
    };
    WindowEstimate {
        window: AzimuthWindow {
            start: best_start,
            width,
            map_width: w,
        },
        confidence,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn px(u: u16) -> EdgePixel {
        EdgePixel {
            u,
            v: 0,
            response: 60.0,
        }
    }

    #[test]
    fn windows_wrap_at_the_seam() {
        let w = AzimuthWindow::new(1000, 64, 1024).unwrap();
        assert!(w.contains(1000) && w.contains(1023) && w.contains(0) && w.contains(39));
        assert!(!w.contains(40) && !w.contains(999) && !w.contains(500));
        assert_eq!(
            AzimuthWindow::new(0, 0, 1024),
            Err(FrontendError::InvalidConfig)
        );
        let c = centred_on(5.0, 11, 1024).unwrap();
        assert_eq!((c.start, c.width), (0, 11));
        let c = centred_on(2.0, 11, 1024).unwrap();
        assert_eq!(c.start, 1021);
        assert!(c.contains(7) && !c.contains(8) && c.contains(1021) && !c.contains(1020));
        assert!((c.centre() - 2.0).abs() < 1e-6);
    }

    #[test]
    fn circular_mean_crosses_the_seam() {
        let m = circular_mean_column([1020usize, 1022, 2, 4].into_iter(), 1024).unwrap();
        assert!((m - 0.0).abs() < 1e-3 || (m - 1024.0).abs() < 1e-3, "{m}");
        let m = circular_mean_column([100usize, 110].into_iter(), 1024).unwrap();
        assert!((m - 105.0).abs() < 1e-3, "{m}");
        assert_eq!(circular_mean_column(core::iter::empty(), 1024), None);
        assert_eq!(circular_mean_column([0usize, 512].into_iter(), 1024), None);
    }

    #[test]
    fn the_head_finds_the_window_of_most_mass() {
        // dim 1: weight 10, bias -5; descriptor 1 -> p ~ 1, descriptor 0 -> p ~ 0.
        let w = [10.0f32, -5.0];
        let head = ViewHead::new(1, &w).unwrap();
        let mut edges = [px(0); 40];
        let mut desc = [0.0f32; 40];
        for (k, (e, d)) in edges.iter_mut().zip(&mut desc).enumerate() {
            *e = px((k * 26) as u16);
            // Columns 1000.. and 0..50 are "in view".
            *d = if e.u >= 1000 || e.u < 50 { 1.0 } else { 0.0 };
        }
        let mut mass = [0.0f32; 1024];
        let est = estimate_window(&head, &edges, &desc, 64, 1024, &mut mass).unwrap();
        assert!(est.window.contains(1014) && est.window.contains(0) && est.window.contains(26));
        assert!(est.confidence > 0.8, "{}", est.confidence);
        // An uninformative head: every p equal, confidence the window's share of edges (the
        // best 256 columns hold 11 of the 40, 1014 and 0..=234).
        let flat = [0.0f32; 40];
        let est = estimate_window(&head, &edges, &flat, 256, 1024, &mut mass).unwrap();
        assert!(
            (est.confidence - 11.0 / 40.0).abs() < 1e-4,
            "{}",
            est.confidence
        );
    }

    #[test]
    fn contains_is_total_over_hand_built_fields() {
        // `new` reduces `start`; a window built from the public fields need not be.
        let far = AzimuthWindow {
            start: 2 * 1024 + 10,
            width: 4,
            map_width: 1024,
        };
        assert!(far.contains(10) && far.contains(13) && !far.contains(14) && !far.contains(9));
        assert!(far.contains(1024 + 11));
        let empty_map = AzimuthWindow {
            start: 5,
            width: 3,
            map_width: 0,
        };
        assert!(!empty_map.contains(5));
        let huge = AzimuthWindow {
            start: usize::MAX - 1,
            width: 2,
            map_width: usize::MAX,
        };
        assert!(huge.contains(usize::MAX - 1) && huge.contains(0) && !huge.contains(1));
        let wrap = AzimuthWindow::new(1022, 4, 1024).unwrap();
        assert!(wrap.contains(1023) && wrap.contains(0) && wrap.contains(1) && !wrap.contains(2));
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let w = [1.0f32, 0.0];
        let head = ViewHead::new(1, &w).unwrap();
        let mut mass = [0.0f32; 16];
        let e = estimate_window(&head, &[], &[], 4, 16, &mut mass);
        assert_eq!(e, Err(FrontendError::EmptyInput));
        let e = estimate_window(&head, &[px(20)], &[1.0], 4, 16, &mut mass);
        assert_eq!(e, Err(FrontendError::PixelOutOfBounds { index: 0 }));
        let e = estimate_window(&head, &[px(1)], &[1.0], 4, 32, &mut mass);
        assert!(matches!(e, Err(FrontendError::BufferTooSmall { .. })));
        let nan = [f32::NAN, 0.0];
        assert_eq!(
            ViewHead::new(1, &nan).err(),
            Some(FrontendError::NonFinite { index: 0 })
        );
        assert_eq!(
            ViewHead::new(2, &w).err(),
            Some(FrontendError::InvalidConfig)
        );
    }
}

//! The cumulative distribution of an evaluation's errors as a PNG: `eepnet eval --json FILE`
//! writes `FILE` with the extension `cdf.png` beside it.
//!
//! Two panels, RRE (degrees, 0 to [`RRE_MAX_DEG`]) and RTE (metres, 0 to [`RTE_MAX_M`]): the
//! share of all cases whose error is at most `x`, a step curve. A case without a pose counts as an
//! infinite error (the curve never reaches it), as in every figure of the evaluation. The Acc
//! thresholds (5 deg, 2 m) are vertical lines. The axes, grid and curves are drawn by `plotters`
//! (bitmap backend, no font or system dependency); the numbers and titles by the embedded bitmap
//! font ([`crate::report::font`]), since plotters without a font backend cannot draw text.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use eepnet_core::protocol::metrics::{ACC_RRE_DEG, ACC_RTE_M};
use image::RgbImage;
use plotters::prelude::*;

use crate::report::eval::CaseResult;
use crate::report::font::{draw_text, text_width, GLYPH_H};

/// Right end of the RRE axis, degrees.
pub const RRE_MAX_DEG: f64 = 30.0;
/// Right end of the RTE axis, metres.
pub const RTE_MAX_M: f64 = 10.0;
/// Picture size, pixels.
pub const SIZE: (u32, u32) = (1000, 420);

const MARGIN_L: u32 = 50;
const MARGIN_R: u32 = 20;
const MARGIN_T: u32 = 40;
const MARGIN_B: u32 = 40;

/// The empirical CDF of `errors` as step points `(x, share)` over `[0, max]`, with `n` cases in
/// the denominator (so that failures, left out of `errors`, keep the curve below 1).
pub fn steps(errors: &[f64], n: usize, max: f64) -> Vec<(f64, f64)> {
    let mut e: Vec<f64> = errors.iter().copied().filter(|v| v.is_finite()).collect();
    e.sort_by(f64::total_cmp);
    let n = n.max(1) as f64;
    let mut out = vec![(0.0, 0.0)];
    for (i, &v) in e.iter().enumerate() {
        if v > max {
            break;
        }
        out.push((v, i as f64 / n));
        out.push((v, (i + 1) as f64 / n));
    }
    let last = out.last().map_or(0.0, |p| p.1);
    out.push((max, last));
    out
}

fn panel(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    curve: &[(f64, f64)],
    max: f64,
    acc: f64,
    ticks: &[f64],
) -> Result<()> {
    let mut chart = ChartBuilder::on(area)
        .margin_left(MARGIN_L)
        .margin_right(MARGIN_R)
        .margin_top(MARGIN_T)
        .margin_bottom(MARGIN_B)
        .build_cartesian_2d(0.0..max, 0.0..1.0)
        .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    let grid = RGBColor(220, 220, 220);
    let draw = |chart: &mut ChartContext<'_, _, _>, pts: Vec<(f64, f64)>, style: ShapeStyle| {
        chart
            .draw_series(LineSeries::new(pts, style))
            .map(|_| ())
            .map_err(|e| anyhow::anyhow!("plot: {e}"))
    };
    for &y in &[0.25, 0.5, 0.75, 1.0] {
        draw(&mut chart, vec![(0.0, y), (max, y)], grid.stroke_width(1))?;
    }
    for &x in ticks {
        draw(&mut chart, vec![(x, 0.0), (x, 1.0)], grid.stroke_width(1))?;
    }
    draw(
        &mut chart,
        vec![(0.0, 0.0), (max, 0.0), (max, 1.0), (0.0, 1.0), (0.0, 0.0)],
        BLACK.stroke_width(1),
    )?;
    draw(
        &mut chart,
        vec![(acc, 0.0), (acc, 1.0)],
        RGBColor(200, 60, 60).stroke_width(2),
    )?;
    draw(
        &mut chart,
        curve.to_vec(),
        RGBColor(30, 90, 200).stroke_width(3),
    )?;
    Ok(())
}

/// Draws the two panels of `cases` (module doc).
pub fn render(cases: &[CaseResult]) -> Result<RgbImage> {
    let (w, h) = SIZE;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let n = cases.len();
    let ok = |f: &dyn Fn(&CaseResult) -> f64| -> Vec<f64> {
        cases.iter().filter(|c| c.ok).map(f).collect()
    };
    let rre = steps(&ok(&|c| c.rre_deg), n, RRE_MAX_DEG);
    let rte = steps(&ok(&|c| c.rte_m), n, RTE_MAX_M);
    let rre_ticks: Vec<f64> = (1..6).map(|i| f64::from(i) * 5.0).collect();
    let rte_ticks: Vec<f64> = (1..5).map(|i| f64::from(i) * 2.0).collect();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let (left, right) = root.split_horizontally(w / 2);
        panel(&left, &rre, RRE_MAX_DEG, ACC_RRE_DEG, &rre_ticks)?;
        panel(&right, &rte, RTE_MAX_M, ACC_RTE_M, &rte_ticks)?;
        root.present().map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    }
    let mut img = RgbImage::from_raw(w, h, buf).context("plot buffer size")?;
    let pw = w / 2;
    let (x0, y0) = (MARGIN_L, MARGIN_T);
    let (iw, ih) = (pw - MARGIN_L - MARGIN_R, h - MARGIN_T - MARGIN_B);
    let grey = [60, 60, 60];
    let acc = cases.iter().filter(|c| c.accurate()).count();
    for (p, (title, max, ticks, unit)) in [
        ("RRE (deg)", RRE_MAX_DEG, &rre_ticks, "deg"),
        ("RTE (m)", RTE_MAX_M, &rte_ticks, "m"),
    ]
    .into_iter()
    .enumerate()
    {
        let ox = p as u32 * pw;
        let t = format!("share of {n} cases with {title} <= x");
        draw_text(&mut img, &t, ox + x0, 12, 2, [0, 0, 0]);
        for &x in [0.0].iter().chain(ticks.iter()) {
            let s = format!("{x:.0}");
            let px = ox + x0 + ((x / max) * f64::from(iw)) as u32;
            let px = px.saturating_sub(text_width(&s, 2) / 2);
            draw_text(&mut img, &s, px, y0 + ih + 8, 2, grey);
        }
        draw_text(
            &mut img,
            unit,
            ox + x0 + iw - text_width(unit, 2),
            y0 + ih + 24,
            2,
            grey,
        );
        for (i, y) in [0.0, 0.25, 0.5, 0.75, 1.0].into_iter().enumerate() {
            let s = format!("{y:.2}");
            let py = y0 + ih - (y * f64::from(ih)) as u32;
            let py = py.saturating_sub(GLYPH_H);
            if i > 0 || p == 0 {
                draw_text(&mut img, &s, ox + 2, py, 2, grey);
            }
        }
    }
    let foot = format!(
        "red: Acc thresholds ({ACC_RRE_DEG} deg, {ACC_RTE_M} m); Acc {:.1} %; no pose: {}",
        100.0 * acc as f64 / n.max(1) as f64,
        cases.iter().filter(|c| !c.ok).count()
    );
    draw_text(&mut img, &foot, x0, h - 14, 1, grey);
    Ok(img)
}

/// The PNG's path for the JSON at `json`: the same name with the extension `cdf.png`.
pub fn png_path(json: &Path) -> PathBuf {
    json.with_extension("cdf.png")
}

/// Renders `cases` and writes the PNG beside `json` ([`png_path`]); returns its path. When the
/// JSON goes to stdout, a device or a FIFO there is no "beside" (`/dev/null.cdf.png` would be
/// a new file in `/dev`): nothing is written, and the returned path says so.
pub fn write_beside(json: &Path, cases: &[CaseResult]) -> Result<PathBuf> {
    use eepnet_io::output::{resolve, Target};
    if matches!(
        resolve(json, "--json"),
        Ok(Target::Stdout | Target::Through(_))
    ) {
        return Ok(PathBuf::from(
            "none (the JSON went to stdout, a device or a FIFO)",
        ));
    }
    let path = png_path(json);
    crate::report::picture::save(&render(cases)?, &path)?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_count_failures_in_the_denominator() {
        let s = steps(&[1.0, 3.0, 50.0], 4, 10.0);
        assert_eq!(
            s,
            vec![
                (0.0, 0.0),
                (1.0, 0.0),
                (1.0, 0.25),
                (3.0, 0.25),
                (3.0, 0.5),
                (10.0, 0.5)
            ]
        );
    }

    fn case(ok: bool, rre: f64, rte: f64) -> CaseResult {
        CaseResult {
            frame: "0".into(),
            seed: 0,
            ok,
            failure: None,
            rre_deg: rre,
            rte_m: rte,
            geodesic_deg: rre,
            rotation_error_camera_deg: None,
            inliers: 0,
            matches: 0,
            correspondences: 0,
            true_correspondences: 0,
            window: None,
            edges_in_view: 0,
            edges_matched: 0,
            timings_ms: Default::default(),
            source: None,
            prior: None,
            corridors: None,
            fallback: eepnet_core::protocol::metrics::RegistrationError {
                rte_m: rte,
                rre_deg: rre,
                geodesic_deg: rre,
            },
        }
    }

    #[test]
    fn the_curve_is_drawn_where_the_cases_put_it() {
        // Half the cases at 1 deg / 0.5 m, a quarter at 20 deg / 8 m, a quarter without a pose.
        let mut cases = vec![case(true, 1.0, 0.5); 2];
        cases.push(case(true, 20.0, 8.0));
        cases.push(case(false, 0.0, 0.0));
        let img = render(&cases).unwrap();
        assert_eq!(img.dimensions(), SIZE);
        let blue = |x: u32, y: u32| {
            let p = img.get_pixel(x, y).0;
            p[2] > 150 && p[0] < 100
        };
        let (iw, ih) = (
            SIZE.0 / 2 - MARGIN_L - MARGIN_R,
            SIZE.1 - MARGIN_T - MARGIN_B,
        );
        // RRE panel at x = 10 deg: the curve is at share 0.5; at x = 25 deg at 0.75.
        let px = |x: f64| MARGIN_L + (x / RRE_MAX_DEG * f64::from(iw)) as u32;
        let py = |y: f64| MARGIN_T + ih - (y * f64::from(ih)) as u32;
        let near = |x: u32, y: u32| (y.saturating_sub(3)..y + 4).any(|yy| blue(x, yy));
        assert!(near(px(10.0), py(0.5)));
        assert!(!near(px(10.0), py(0.75)));
        assert!(near(px(25.0), py(0.75)));
        assert!(!near(px(25.0), py(1.0)));
    }
}

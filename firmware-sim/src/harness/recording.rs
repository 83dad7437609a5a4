//! Reads an `EEPREC05` recording (written by `eepnet record`; format in `host/src/run/record.rs`)
//! into the image's static input buffers.

#[allow(unused_imports)]
use std::prelude::rust_2021::*;
#[allow(unused_imports)]
use std::{format, vec};

use eepnet_core::frontend::AzimuthWindow;
use eepnet_core::protocol::Perturbation;
use eepnet_core::{Intrinsics, Pose};

use crate::frame::FrameInputs;
use crate::{InputStorage, CONFIG, IMAGE_BYTES, MAX_POINTS, WEIGHTS_LEN};

/// The recording's scalars (the arrays went into an [`InputStorage`]).
#[derive(Debug, Clone, Copy)]
pub struct RecordMeta {
    /// Points in the sweep.
    pub n_points: usize,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Full-resolution intrinsics.
    pub intrinsics: Intrinsics,
    /// The paper's perturbation, if the frame was recorded with one.
    pub perturbation: Option<Perturbation>,
    /// True LiDAR (posed sweep) -> camera pose.
    pub gt: Pose,
    /// Whether the host registered the frame.
    pub host_ok: bool,
    /// The host's estimate (3 x 4 row-major; zeros when it failed).
    pub host_pose: [f64; 12],
    /// The host's inliers.
    pub host_inliers: usize,
    /// The host's matches.
    pub host_matches: usize,
    /// The azimuth window the frame hands the image ([`FrameInputs::window`]): none in a
    /// recording, the scenario's where it sets one.
    pub window: Option<AzimuthWindow>,
}

impl RecordMeta {
    /// The inputs of this frame in `inputs`.
    pub fn inputs<'a>(&self, inputs: &'a InputStorage) -> FrameInputs<'a> {
        FrameInputs {
            sweep: &inputs.sweep[..self.n_points],
            posed: &inputs.posed[..self.n_points],
            rgb: &inputs.rgb[..self.width * self.height * 3],
            width: self.width,
            height: self.height,
            intrinsics: self.intrinsics,
            feat_r: &inputs.feat_r,
            feat_c: &inputs.feat_c,
            weights: &inputs.weights,
            window: self.window,
        }
    }
}

struct Cursor<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.b.len());
        let Some(end) = end else {
            return Err(format!(
                "truncated: needs {n} more bytes at offset {}, file has {}",
                self.at,
                self.b.len()
            ));
        };
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u32(&mut self) -> Result<u32, String> {
        let s = self.take(4)?;
        Ok(u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    }
    fn usize(&mut self) -> Result<usize, String> {
        self.u32().map(|v| v as usize)
    }
    fn f32(&mut self) -> Result<f32, String> {
        let s = self.take(4)?;
        Ok(f32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    }
    fn f64(&mut self) -> Result<f64, String> {
        let s = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(s);
        Ok(f64::from_le_bytes(a))
    }
    /// A recorded channel-major map (`C` planes of `out.len() / C` cells, as the recorder
    /// writes them) into `out` pixel-major ([`crate::feature_index`]).
    fn channel_major_f32s(&mut self, out: &mut [f32], channels: usize) -> Result<(), String> {
        let s = self.take(out.len() * 4)?;
        let cells = out.len() / channels.max(1);
        for (i, v) in s.chunks_exact(4).enumerate() {
            let (k, cell) = (i / cells.max(1), i % cells.max(1));
            if let Some(o) = out.get_mut(crate::feature_index(k, cell)) {
                *o = f32::from_le_bytes([v[0], v[1], v[2], v[3]]);
            }
        }
        Ok(())
    }

    fn f32s(&mut self, out: &mut [f32]) -> Result<(), String> {
        let s = self.take(out.len() * 4)?;
        for (o, c) in out.iter_mut().zip(s.chunks_exact(4)) {
            *o = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        Ok(())
    }
}

fn expect(what: &str, got: usize, want: usize) -> Result<(), String> {
    if got == want {
        Ok(())
    } else {
        Err(format!("{what} is {got}, the image is built for {want}"))
    }
}

/// The rig prior's settings the recording was made with, each against the image's
/// ([`CONFIG`]'s): the host's result is replayed bit for bit only under the same pipeline.
fn expect_prior(c: &mut Cursor<'_>) -> Result<(), String> {
    let prior = &CONFIG.prior;
    expect("rig prior (1: on)", c.usize()?, usize::from(prior.enabled))?;
    let corridor = c.f32()?;
    if corridor.to_bits() != prior.corridor_px.to_bits() {
        return Err(format!(
            "corridor radius is {corridor} px, the image is built for {}",
            prior.corridor_px
        ));
    }
    expect(
        "corridor rounds",
        c.usize()?,
        usize::from(prior.corridor_rounds),
    )?;
    expect(
        "dense matching for a weak azimuth (1: on)",
        c.usize()?,
        usize::from(prior.dense_when_weak),
    )?;
    expect(
        "azimuth hypotheses",
        c.usize()?,
        usize::from(prior.hypotheses),
    )?;
    expect(
        "corridor pair budget",
        c.usize()?,
        prior.corridor_pairs as usize,
    )?;
    expect(
        "corridor row budget",
        c.usize()?,
        prior.corridor_rows as usize,
    )?;
    expect(
        "RANSAC cap of the azimuth's runners-up",
        c.usize()?,
        prior.alternative_iterations as usize,
    )?;
    expect(
        "pair budget of the azimuth's runners-up",
        c.usize()?,
        prior.alternative_pairs as usize,
    )?;
    let step = c.f32()?;
    if step.to_bits() != prior.full_circle_step_deg.to_bits() {
        return Err(format!(
            "recorded with a full-circle azimuth step of {step} deg, the image runs {}",
            prior.full_circle_step_deg
        ));
    }
    Ok(())
}

/// Parses `bytes` into `inputs`: the sweep rotated by the perturbation (for the front end),
/// the same rotated and translated (for the back end), the image, both feature maps and the
/// weights. Errors name the field that is wrong; `inputs` may be partly written then.
pub fn load(bytes: &[u8], inputs: &mut InputStorage) -> Result<RecordMeta, String> {
    let mut c = Cursor { b: bytes, at: 0 };
    if c.take(8)? != b"EEPREC05" {
        return Err("not an EEPREC05 recording (bad magic; record it again)".into());
    }
    let n_points = c.usize()?;
    let (width, height) = (c.usize()?, c.usize()?);
    if n_points > MAX_POINTS {
        return Err(format!("{n_points} points, the image holds {MAX_POINTS}"));
    }
    let image_bytes = width.checked_mul(height).and_then(|n| n.checked_mul(3));
    if image_bytes.is_none_or(|n| n > IMAGE_BYTES) {
        return Err(format!(
            "{width} x {height} image, the image buffer holds {IMAGE_BYTES} bytes"
        ));
    }
    let intrinsics = Intrinsics {
        fx: c.f64()?,
        fy: c.f64()?,
        cx: c.f64()?,
        cy: c.f64()?,
    };
    let perturbed = c.u32()? == 1;
    let (yaw_rad, tx_m, ty_m) = (c.f64()?, c.f64()?, c.f64()?);
    let mut gt = [0.0; 12];
    for g in gt.iter_mut() {
        *g = c.f64()?;
    }
    let gt = Pose::from_row_major_3x4(&gt).ok_or("ground-truth pose is not a rigid motion")?;
    expect("descriptor width", c.usize()?, CONFIG.descriptor_dim)?;
    expect("map height", c.usize()?, CONFIG.projection.height)?;
    expect("map width", c.usize()?, CONFIG.projection.width)?;
    expect("crop height", c.usize()?, CONFIG.crop.height)?;
    expect("crop width", c.usize()?, CONFIG.crop.width)?;
    expect("weight count", c.usize()?, WEIGHTS_LEN)?;
    // The host's result is replayed bit for bit: it must come from the image's pipeline.
    expect_prior(&mut c)?;
    let (start, columns) = (c.usize()?, c.usize()?);
    let window = match columns {
        0 => None,
        _ => Some(
            AzimuthWindow::new(start, columns, CONFIG.projection.width)
                .map_err(|e| format!("window at {start}, {columns} columns: {e:?}"))?,
        ),
    };
    let host_ok = c.u32()? == 1;
    let mut host_pose = [0.0; 12];
    for g in host_pose.iter_mut() {
        *g = c.f64()?;
    }
    let (host_inliers, host_matches) = (c.usize()?, c.usize()?);
    for p in inputs.sweep[..n_points].iter_mut() {
        c.f32s(p)?;
    }
    let rgb = c.take(width * height * 3)?;
    inputs.rgb[..rgb.len()].copy_from_slice(rgb);
    c.channel_major_f32s(&mut inputs.feat_r, CONFIG.descriptor_dim)?;
    c.channel_major_f32s(&mut inputs.feat_c, CONFIG.descriptor_dim)?;
    c.f32s(&mut inputs.weights)?;
    if c.at != bytes.len() {
        return Err(format!(
            "{} trailing bytes after the weights",
            bytes.len() - c.at
        ));
    }
    let perturbation = perturbed.then_some(Perturbation {
        yaw_rad,
        tx_m,
        ty_m,
    });
    let sweep = &mut inputs.sweep[..n_points];
    if let Some(p) = &perturbation {
        p.rotate(sweep);
    }
    inputs.posed[..n_points].copy_from_slice(sweep);
    if let Some(p) = &perturbation {
        p.translate(&mut inputs.posed[..n_points]);
    }
    Ok(RecordMeta {
        n_points,
        width,
        height,
        intrinsics,
        perturbation,
        gt,
        host_ok,
        host_pose,
        host_inliers,
        host_matches,
        window,
    })
}

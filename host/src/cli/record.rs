//! `eepnet record`: one frame's inputs for the firmware simulator, in the format documented in
//! [`eepnet_host::run::record`] (`EEPREC01`, little-endian).

use eepnet_io::outln;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use eepnet_host::run::record::record_frame;

/// Arguments of `eepnet record`.
#[derive(Args, Debug)]
pub struct RecordArgs {
    /// A KITTI object-layout directory (velodyne/, image_2/, calib/), real or from `eepnet synth`.
    #[arg(long)]
    pub data: PathBuf,
    /// Frame id, e.g. 000000.
    #[arg(long)]
    pub frame: String,
    /// Seed of the paper's perturbation; without it the frame is recorded as it is.
    #[arg(long)]
    pub perturb_seed: Option<u64>,
    /// Output file.
    #[arg(long)]
    pub out: PathBuf,
}

/// `eepnet record`.
pub fn record(a: &RecordArgs) -> Result<()> {
    eepnet_io::files::check_frame_id(&a.frame, 1)?;
    eepnet_io::files::check_output_file(&a.out, "--out")?;
    let r = record_frame(&a.data, &a.frame, a.perturb_seed)?;
    // Written whole to a temporary name, then renamed (removed on error): never a half-written
    // recording.
    eepnet_io::files::write_atomic(&a.out, &r.bytes)?;
    outln!(
        "recorded frame {} of {} ({} points, {} x {} image, host {}) to {} ({} bytes)",
        a.frame,
        a.data.display(),
        r.points,
        r.image.0,
        r.image.1,
        if r.host_ok { "registered" } else { "failed" },
        a.out.display(),
        r.bytes.len()
    )?;
    Ok(())
}

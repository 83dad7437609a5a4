//! Times ONNX models in tract one inference after the other, interleaved in one process, so
//! that the machine's speed changes (this workplace's VMs run at two speeds from one minute to
//! the next) fall on every model alike:
//!
//! ```sh
//! taskset -c 1 cargo run --release -p eepnet-host --example cnn_interleaved -- 60 A.onnx B.onnx
//! ```
//!
//! One thread; the inputs are the same fixed pseudo-random crop and map for every model (the
//! CNN's cost does not depend on them). Prints each model's median, 25th percentile and minimum,
//! milliseconds, and each one's median over the first's.
use anyhow::{bail, Context, Result};
use eepnet_core::pipeline::Config;
use eepnet_host::run::network::Network;
use std::path::Path;
use std::time::Instant;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((repeats, models)) = args.split_first() else {
        bail!("usage: cnn_interleaved REPEATS MODEL.onnx [MODEL.onnx ...]");
    };
    let repeats: usize = repeats.parse().context("REPEATS: a whole number")?;
    if repeats == 0 || models.is_empty() {
        bail!("usage: cnn_interleaved REPEATS MODEL.onnx [MODEL.onnx ...] (REPEATS at least 1)");
    }
    // The shipped configuration's crop and map.
    let cfg = Config::KITTI;
    let (mh, mw) = (cfg.projection.height, cfg.projection.width);
    let nets = models
        .iter()
        .map(|m| Network::load(Path::new(m), mh, mw).with_context(|| m.clone()))
        .collect::<Result<Vec<_>>>()?;
    let crop = cfg.crop.width * cfg.crop.height;
    let camera: Vec<f32> = (0..crop).map(|i| ((i * 7919) % 255) as f32).collect();
    let map: Vec<f32> = (0..mh * mw).map(|i| ((i * 104_729) % 255) as f32).collect();
    for net in &nets {
        net.run(&camera, &map)?; // warm-up
    }
    let mut times = vec![Vec::with_capacity(repeats); nets.len()];
    for _ in 0..repeats {
        for (net, t) in nets.iter().zip(times.iter_mut()) {
            let start = Instant::now();
            net.run(&camera, &map)?;
            t.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    let mut first = None;
    for (model, t) in models.iter().zip(times.iter_mut()) {
        t.sort_by(f64::total_cmp);
        let median = t[t.len() / 2];
        let base = *first.get_or_insert(median);
        println!(
            "{model:48} median {median:7.2} ms  p25 {:7.2}  min {:7.2}  x{:.3}",
            t[t.len() / 4],
            t[0],
            median / base
        );
    }
    Ok(())
}

//! (being written)
use clap::Args;
#[derive(Args)]
pub struct DemoArgs {}
#[derive(Args)]
pub struct PnpBenchArgs {}
pub fn demo(_: &DemoArgs) -> anyhow::Result<()> { anyhow::bail!("not yet") }
pub fn pnp_bench(_: &PnpBenchArgs) -> anyhow::Result<()> { anyhow::bail!("not yet") }

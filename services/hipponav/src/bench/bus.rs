//! `hipponav bench bus` (not yet implemented).

#[derive(clap::Args)]
pub struct Args {}

pub fn main(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`hipponav bench bus` is not implemented yet")
}

//! `hipponav bench core` (not yet implemented).

#[derive(clap::Args)]
pub struct Args {}

pub fn main(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`hipponav bench core` is not implemented yet")
}

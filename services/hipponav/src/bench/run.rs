//! `hipponav bench run` (not yet implemented).

#[derive(clap::Args)]
pub struct Args {}

pub fn main(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`hipponav bench run` is not implemented yet")
}

//! `hipponav poc` (not yet implemented).

#[derive(clap::Args)]
pub struct Args {}

pub fn main(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`hipponav poc` is not implemented yet")
}

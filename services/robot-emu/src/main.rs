//! robot-emu service (not yet implemented).
fn main() -> anyhow::Result<()> {
    runtime::logging::init("robot-emu");
    anyhow::bail!("robot-emu: not implemented yet")
}

//! robot-sim service (not yet implemented).
fn main() -> anyhow::Result<()> {
    runtime::logging::init("robot-sim");
    anyhow::bail!("robot-sim: not implemented yet")
}

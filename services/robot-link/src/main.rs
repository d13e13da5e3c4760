//! robot-link service (not yet implemented).
fn main() -> anyhow::Result<()> {
    runtime::logging::init("robot-link");
    anyhow::bail!("robot-link: not implemented yet")
}

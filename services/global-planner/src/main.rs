//! global-planner service (not yet implemented).
fn main() -> anyhow::Result<()> {
    runtime::logging::init("global-planner");
    anyhow::bail!("global-planner: not implemented yet")
}

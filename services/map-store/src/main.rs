//! map-store service (not yet implemented).
fn main() -> anyhow::Result<()> {
    runtime::logging::init("map-store");
    anyhow::bail!("map-store: not implemented yet")
}

//! zenoh-bridge service (not yet implemented).
fn main() -> anyhow::Result<()> {
    runtime::logging::init("zenoh-bridge");
    anyhow::bail!("zenoh-bridge: not implemented yet")
}

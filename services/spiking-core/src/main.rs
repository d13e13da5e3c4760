//! spiking-core service (not yet implemented).
fn main() -> anyhow::Result<()> {
    runtime::logging::init("spiking-core");
    anyhow::bail!("spiking-core: not implemented yet")
}

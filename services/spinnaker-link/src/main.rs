//! spinnaker-link service (not yet implemented).
fn main() -> anyhow::Result<()> {
    runtime::logging::init("spinnaker-link");
    anyhow::bail!("spinnaker-link: not implemented yet")
}

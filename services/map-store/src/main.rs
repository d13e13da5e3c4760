fn main() -> anyhow::Result<()> {
    runtime::logging::init("map-store");
    Ok(())
}

//! Prints every Zenoh sample under a key expression as one JSON line: a minimal
//! remote viewer for the bridge.
//!
//! `cargo run -p hipponav-bus --example zenoh_watch -- [ENDPOINT] [KEYEXPR] [COUNT]`
//! (defaults: tcp/127.0.0.1:7447, hipponav/**, unlimited).
use bus::zenoh::{Wait, ZenohConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let ep = args
        .next()
        .unwrap_or_else(|| bus::zenoh::DEFAULT_ENDPOINT.into());
    let key = args.next().unwrap_or_else(|| "hipponav/**".into());
    let count: usize = args
        .next()
        .map(|c| c.parse())
        .transpose()?
        .unwrap_or(usize::MAX);
    let session = ZenohConfig::client_of(&ep).open()?;
    let sub = session
        .declare_subscriber(key.clone())
        .wait()
        .map_err(|e| e.to_string())?;
    eprintln!("watching {key} via {ep}");
    for _ in 0..count {
        let s = sub.recv().map_err(|e| e.to_string())?;
        println!(
            "{} {}",
            s.key_expr(),
            String::from_utf8_lossy(&s.payload().to_bytes())
        );
    }
    Ok(())
}

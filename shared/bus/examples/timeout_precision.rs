//! `cargo run --release -p hipponav-bus --example timeout_precision [-- --precise]`:
//! measures how long `recv_timeout` / `wait_any` take on empty topics for short timeouts.
use bus::{Bus, BusConfig};
use protocol::topics;
use std::time::{Duration, Instant};
fn main() {
    if std::env::args().any(|a| a == "--precise") {
        bus::precise_timeouts();
    }
    let bus = Bus::iceoryx2_with(
        &format!("tp{}", std::process::id()),
        "timeout-precision",
        BusConfig::default(),
    )
    .unwrap();
    let a = bus.subscriber(topics::CORE_GRANT).unwrap();
    let b = bus.subscriber(topics::CORE_SPIKES).unwrap();
    for us in [100u64, 300, 700, 1500] {
        let d = Duration::from_micros(us);
        let mut one = Vec::new();
        let mut two = Vec::new();
        for _ in 0..50 {
            let t = Instant::now();
            a.recv_timeout(d).unwrap();
            one.push(t.elapsed().as_micros());
            let t = Instant::now();
            bus::wait_any(&[&a, &b], d).unwrap();
            two.push(t.elapsed().as_micros());
        }
        one.sort();
        two.sort();
        println!(
            "timeout {us} µs: recv_timeout p50 {} max {} | wait_any(2) p50 {} max {}",
            one[25], one[49], two[25], two[49]
        );
    }
}

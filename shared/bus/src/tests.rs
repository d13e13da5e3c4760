use super::*;
use protocol::{topics, Population, SpikeBatch};

#[test]
fn in_memory_pub_sub() {
    let hub = MemHub::new();
    let a = Bus::in_memory("r1", &hub);
    let s = a.subscriber(topics::CORE_SPIKES).unwrap();
    let p = a.publisher(topics::CORE_SPIKES).unwrap();
    let mut b = SpikeBatch::new(5, Population::Ol);
    b.neurons.extend_from_slice(&[1, 2]).unwrap();
    p.send(&b).unwrap();
    assert_eq!(s.try_recv().unwrap(), Some(b));
    assert_eq!(s.try_recv().unwrap(), None);
}

//! Parser fuzzing: random bytes and mutated valid packets never panic, and
//! valid packets round-trip.
use eieio::data::{DataBuilder, DataHeader, DataMessage, EieioType, PrefixType};
use eieio::sdp::{IpTagSet, ScpRequest, ScpResponse, SdpDatagram};
use eieio::{Command, Message};
use proptest::prelude::*;

fn parse_all(b: &[u8]) {
    let _ = Message::parse(b);
    let _ = DataMessage::parse(b).map(|m| m.iter().count());
    let _ = Command::parse(b);
    if let Ok(d) = SdpDatagram::parse(b) {
        let _ = Message::parse(d.payload);
    }
    if let Ok(r) = ScpRequest::parse(b) {
        let _ = IpTagSet::from_request(&r);
        let _ = r.reply(0x80, 0);
    }
    let _ = ScpResponse::parse(b);
}

fn ty() -> impl Strategy<Value = EieioType> {
    prop_oneof![
        Just(EieioType::Key16),
        Just(EieioType::KeyPayload16),
        Just(EieioType::Key32),
        Just(EieioType::KeyPayload32)
    ]
}

prop_compose! {
    fn valid_data()(t in ty(), tag in 0u8..4, prefix in proptest::option::of(any::<u16>()), upper in any::<bool>(),
                    base in proptest::option::of(any::<u32>()), is_time in any::<bool>(),
                    elems in proptest::collection::vec((any::<u32>(), any::<u32>()), 0..40)) -> (DataHeader, Vec<(u32, u32)>) {
        let mask = t.max_value();
        let h = DataHeader {
            eieio_type: t, tag, prefix,
            prefix_type: if upper && prefix.is_some() { PrefixType::UpperHalfWord } else { PrefixType::LowerHalfWord },
            payload_base: base.map(|b| b & mask), is_time, count: 0,
        };
        (h, elems.into_iter().map(|(k, p)| (k & mask, p & mask)).collect())
    }
}

fn encode(h: &DataHeader, e: &[(u32, u32)]) -> Vec<u8> {
    let mut b = DataBuilder::new(*h);
    for &(k, p) in e {
        if h.eieio_type.has_payload() {
            b.add_key_payload(k, p).unwrap();
        } else {
            b.add_key(k).unwrap();
        }
    }
    b.finish().unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(b in proptest::collection::vec(any::<u8>(), 0..300)) {
        parse_all(&b);
    }

    #[test]
    fn valid_data_round_trips((h, e) in valid_data()) {
        let v = encode(&h, &e);
        let m = DataMessage::parse(&v).unwrap();
        prop_assert_eq!(m.len(), e.len());
        for (i, &(k, p)) in e.iter().enumerate() {
            let raw = m.raw(i).unwrap();
            prop_assert_eq!(raw.0, k);
            if h.eieio_type.has_payload() { prop_assert_eq!(raw.1, Some(p)); }
        }
        prop_assert_eq!(DataHeader { count: 0, ..m.header }, h);
    }

    #[test]
    fn mutated_valid_packets_never_panic((h, e) in valid_data(), flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6),
                                         cut in any::<usize>(), sdp in any::<bool>()) {
        let mut v = encode(&h, &e);
        if sdp { v = SdpDatagram::encode(&eieio::sdp::SdpHeader::injection(0, 0, 1), &v); }
        for (i, x) in flips { let n = v.len(); v[i % n] ^= x; }
        let n = v.len();
        parse_all(&v);
        parse_all(&v[..cut % (n + 1)]);
    }

    #[test]
    fn mutated_commands_and_scp_never_panic(path in "[ -~]{0,60}", flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6), tag in 0u8..8) {
        for mut v in [Command::Database { path: Some(&path) }.encode(), IpTagSet::to_sender(0, 0, tag).encode()] {
            for &(i, x) in &flips { let n = v.len(); v[i % n] ^= x; }
            parse_all(&v);
            for cut in 0..v.len() { parse_all(&v[..cut]); }
        }
    }
}

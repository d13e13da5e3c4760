//! The host link against the emulated board on loopback: handshake, IP tag,
//! injection, live output, granted lockstep.
use board::{BoardConfig, EchoNetwork, Pacing};
use eieio::notify::Listener;
use spinnaker_link::link::{self, Clock, LinkConfig};
use std::net::{Ipv4Addr, SocketAddr};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

const IL: u32 = vocab::Population::Il as u32;
const OL: u32 = vocab::Population::Ol as u32;

use spinnaker_link::chan::{channel_io, LinkEvent as Ev};

/// A loopback address of its own per test process, so the fixed SCAMP port does not collide.
fn board_ip(n: u8) -> Ipv4Addr {
    let pid = std::process::id();
    Ipv4Addr::new(127, 10 + (pid % 200) as u8, (pid / 200 % 250) as u8, n)
}

#[test]
fn granted_lockstep_injection_and_output() {
    let dir = tempfile::tempdir().unwrap();
    let mut listener = Listener::bind("127.0.0.1:0".parse().unwrap()).unwrap();
    let host: SocketAddr = listener.local_addr().unwrap();
    let mut cfg = BoardConfig::new(
        board_ip(1),
        host,
        dir.path().join("input_output_database.sqlite3"),
    );
    cfg.pacing = Pacing::Granted;
    cfg.runtime_ticks = Some(101);
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let b = std::thread::spawn(move || {
        let mut net = EchoNetwork::new(13, 3);
        board::run(&mut net, &cfg, &s2)
    });
    let (mut io, ends) = channel_io();
    let (it, gt, or) = (ends.inject, ends.grant, ends.events);
    let lstop = std::sync::Arc::new(AtomicBool::new(false));
    let l2 = lstop.clone();
    let l = std::thread::spawn(move || {
        let cfg = LinkConfig {
            clock: Clock::Granted,
            once: true,
            notify_timeout: Some(Duration::from_secs(30)),
            ..Default::default()
        };
        link::run_with(&cfg, &mut listener, &mut io, &l2)
    });
    it.send((5, vec![1, 2])).unwrap();
    it.send((7, vec![12])).unwrap();
    gt.send((1, 20)).unwrap();
    let mut evs = Vec::new();
    loop {
        let e = or
            .recv_timeout(Duration::from_secs(30))
            .expect("link output");
        let done = e == Ev::Reached(1, 20);
        evs.push(e);
        if done {
            break;
        }
    }
    assert_eq!(
        evs,
        vec![
            Ev::Spikes(5, IL, vec![1, 2]),
            Ev::Spikes(7, IL, vec![12]),
            Ev::Spikes(8, OL, vec![1, 2]),
            Ev::Spikes(10, OL, vec![12]),
            Ev::Reached(1, 20),
        ]
    );
    // Run to the end: the board sends pause/stop and the link (once) returns.
    gt.send((2, 100)).unwrap();
    let stats = b.join().unwrap().unwrap();
    assert_eq!(stats.injected, 3);
    assert_eq!(stats.tag_sets, 1);
    assert_eq!(stats.bad_datagrams, 0);
    let ls = l.join().unwrap().unwrap();
    assert_eq!(ls.runs, 1);
    assert_eq!(ls.injected_spikes, 3);
    assert_eq!(ls.received_spikes, 6);
    assert_eq!(or.try_iter().collect::<Vec<_>>(), vec![Ev::Reached(2, 100)]);
    let _ = lstop;
}

#[test]
fn realtime_board_and_realtime_link() {
    let dir = tempfile::tempdir().unwrap();
    let mut listener = Listener::bind("127.0.0.1:0".parse().unwrap()).unwrap();
    let host: SocketAddr = listener.local_addr().unwrap();
    let mut cfg = BoardConfig::new(board_ip(2), host, dir.path().join("db.sqlite3"));
    cfg.runtime_ticks = Some(400);
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let b = std::thread::spawn(move || board::run(&mut EchoNetwork::new(13, 3), &cfg, &s2));
    let (mut io, ends) = channel_io();
    let (it, gt, or) = (ends.inject, ends.grant, ends.events);
    let l2 = std::sync::Arc::new(AtomicBool::new(false));
    let l = std::thread::spawn(move || {
        let cfg = LinkConfig {
            clock: Clock::RealTime { slack_ticks: 2 },
            once: true,
            notify_timeout: Some(Duration::from_secs(30)),
            ..Default::default()
        };
        link::run_with(&cfg, &mut listener, &mut io, &l2)
    });
    // A real-time board injects on arrival: the stamp is only a wish.
    it.send((0, vec![4, 7])).unwrap();
    gt.send((1, 150)).unwrap();
    let mut evs = Vec::new();
    loop {
        let e = or
            .recv_timeout(Duration::from_secs(30))
            .expect("link output");
        let done = matches!(e, Ev::Reached(1, t) if t >= 150);
        evs.push(e);
        if done {
            break;
        }
    }
    let il: Vec<&Ev> = evs
        .iter()
        .filter(|e| matches!(e, Ev::Spikes(_, p, _) if *p == IL))
        .collect();
    let ol: Vec<&Ev> = evs
        .iter()
        .filter(|e| matches!(e, Ev::Spikes(_, p, _) if *p == OL))
        .collect();
    assert_eq!(il.len(), 1, "{evs:?}");
    assert_eq!(ol.len(), 1, "{evs:?}");
    let (Ev::Spikes(ti, _, ni), Ev::Spikes(to, _, no)) = (il[0], ol[0]) else {
        unreachable!()
    };
    assert_eq!((ni, no), (&vec![4, 7], &vec![4, 7]));
    assert_eq!(
        *to,
        ti + 3,
        "OL echo 3 ticks after IL, by the packets' timestamps"
    );
    b.join().unwrap().unwrap();
    let st = l.join().unwrap().unwrap();
    assert_eq!(st.received_spikes, 4);
}

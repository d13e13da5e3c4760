//! Zenoh bridge on loopback (a free port per test).
//!
//! Zenoh declarations propagate asynchronously, so the tests repeat a put or a
//! query until the far side has seen it, then check the content.
use bus::zenoh::{self as bz, Bridge, BridgeConfig, ZenohConfig};
use bus::{Bus, MemHub};
use protocol::{topics, CmdKind, Population, ReplyKind, RobotCmd, RobotReply, SpikeBatch};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use zenoh::Wait;

const LONG: Duration = Duration::from_secs(20);

fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port())
}

fn bridge_cfg(endpoint: &str) -> BridgeConfig {
    BridgeConfig {
        zenoh: ZenohConfig {
            listen: vec![endpoint.to_string()],
            ..ZenohConfig::default()
        },
        ..BridgeConfig::new(ZenohConfig::default())
    }
}

fn until<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let t0 = Instant::now();
    loop {
        if let Some(x) = f() {
            return x;
        }
        assert!(t0.elapsed() < LONG, "gave up waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn default_session_is_loopback_only_without_scouting() {
    let c = ZenohConfig::default();
    assert_eq!(c.listen, vec!["tcp/127.0.0.1:7447".to_string()]);
    assert!(c.connect.is_empty());
    assert!(!c.multicast_scouting);
    assert_eq!(c.mode, "peer");
}

#[test]
fn envelope_round_trip_and_errors() {
    let mut b = SpikeBatch::new(3, Population::PpcOut);
    b.neurons.push(2).unwrap();
    let bytes = bz::encode("core/spikes", &b).unwrap();
    assert_eq!(
        String::from_utf8(bytes.clone()).unwrap(),
        r#"{"v":1,"topic":"core/spikes","msg":{"tick":3,"population":2,"neurons":[2]}}"#
    );
    assert_eq!(bz::decode::<SpikeBatch>("core/spikes", &bytes).unwrap(), b);
    let e = bz::decode::<SpikeBatch>("core/inject", &bytes)
        .unwrap_err()
        .to_string();
    assert!(e.contains("envelope says topic \"core/spikes\""), "{e}");
    let v2 = br#"{"v":2,"topic":"core/spikes","msg":{}}"#;
    let e = bz::decode::<SpikeBatch>("core/spikes", v2)
        .unwrap_err()
        .to_string();
    assert!(e.contains("protocol version 2"), "{e}");
    let e = bz::decode::<SpikeBatch>("core/spikes", b"\xff garbage")
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a hipponav envelope"), "{e}");
}

#[test]
fn local_topics_go_out_as_json() {
    let ep = free_endpoint();
    let hub = MemHub::new();
    let bus = Bus::in_memory("rz1", &hub);
    let bridge = Bridge::start(&bus, bridge_cfg(&ep)).unwrap();
    let remote = ZenohConfig::client_of(&ep).open().unwrap();
    let sub = remote
        .declare_subscriber("hipponav/rz1/core/spikes")
        .wait()
        .unwrap();
    let spikes = bus.publisher(topics::CORE_SPIKES).unwrap();
    let mut b = SpikeBatch::new(10, Population::Ol);
    b.neurons.extend_from_slice(&[4, 5]).unwrap();
    let sample = until("a spike batch on zenoh", || {
        spikes.send(&b).unwrap();
        sub.recv_timeout(Duration::from_millis(50)).ok().flatten()
    });
    assert_eq!(sample.key_expr().as_str(), "hipponav/rz1/core/spikes");
    assert_eq!(sample.encoding(), &zenoh::bytes::Encoding::APPLICATION_JSON);
    let v: serde_json::Value = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
    assert_eq!(
        v,
        serde_json::json!({"v": 1, "topic": "core/spikes", "msg": {"tick": 10, "population": 1, "neurons": [4, 5]}})
    );
    assert!(bridge.stats().out_msgs.load(Ordering::Relaxed) >= 1);
    bridge.stop();
}

#[test]
fn allowed_topic_comes_in_refused_and_garbage_do_not() {
    let ep = free_endpoint();
    let hub = MemHub::new();
    let bus = Bus::in_memory("rz2", &hub);
    let cfg = bridge_cfg(&ep).with_in(&["robot/reply"]);
    let bridge = Bridge::start(&bus, cfg).unwrap();
    let replies = bus.subscriber(topics::ROBOT_REPLY).unwrap();
    let cmds = bus.subscriber(topics::ROBOT_CMD).unwrap();
    let remote = ZenohConfig::client_of(&ep).open().unwrap();

    let reply = RobotReply {
        seq: 7,
        kind: ReplyKind::MoveDone.code(),
        ..Default::default()
    };
    let payload = bz::encode("robot/reply", &reply).unwrap();
    let got = until("the reply locally", || {
        remote
            .put("hipponav/rz2/robot/reply", payload.clone())
            .wait()
            .unwrap();
        replies.recv_timeout(Duration::from_millis(50)).unwrap()
    });
    assert_eq!(got, reply);

    // A remote robot command is refused: counted, never published locally.
    let cmd = RobotCmd {
        seq: 1,
        kind: CmdKind::Move.code(),
        ..Default::default()
    };
    let payload = bz::encode("robot/cmd", &cmd).unwrap();
    until("the refusal", || {
        remote
            .put("hipponav/rz2/robot/cmd", payload.clone())
            .wait()
            .unwrap();
        (bridge.stats().refused.load(Ordering::Relaxed) > 0).then_some(())
    });
    assert_eq!(cmds.try_recv().unwrap(), None);

    // Garbage on an allowed topic: counted, nothing published, bridge alive.
    until("the bad payload", || {
        remote
            .put(
                "hipponav/rz2/robot/reply",
                b"{\"v\":1,\"topic\":\"robot/reply\",\"msg\":{\"seq\":\"x\"}}".to_vec(),
            )
            .wait()
            .unwrap();
        (bridge.stats().bad_payloads.load(Ordering::Relaxed) > 0).then_some(())
    });
    while let Some(r) = replies.try_recv().unwrap() {
        assert_eq!(r, reply, "only the good reply (repeated puts) may arrive");
    }
    bridge.stop();
}

#[test]
fn robot_cmd_needs_explicit_permission() {
    let hub = MemHub::new();
    let bus = Bus::in_memory("rz3", &hub);
    let cfg = bridge_cfg(&free_endpoint()).with_in(&["robot/cmd"]);
    let e = Bridge::start(&bus, cfg.clone()).err().unwrap().to_string();
    assert!(e.contains("allow_robot_cmd"), "{e}");
    // Enabled: a remote command reaches the local topic.
    let ep = free_endpoint();
    let cfg = BridgeConfig {
        allow_robot_cmd: true,
        ..bridge_cfg(&ep).with_in(&["robot/cmd"])
    };
    let _bridge = Bridge::start(&bus, cfg).unwrap();
    let cmds = bus.subscriber(topics::ROBOT_CMD).unwrap();
    let remote = ZenohConfig::client_of(&ep).open().unwrap();
    let cmd = RobotCmd {
        seq: 2,
        kind: CmdKind::Scan.code(),
        ..Default::default()
    };
    let payload = bz::encode("robot/cmd", &cmd).unwrap();
    let got = until("the command locally", || {
        remote
            .put("hipponav/rz3/robot/cmd", payload.clone())
            .wait()
            .unwrap();
        cmds.recv_timeout(Duration::from_millis(50)).unwrap()
    });
    assert_eq!(got.kind(), Ok(CmdKind::Scan));
    // Unknown topics and loops are configuration errors.
    let bad = BridgeConfig {
        in_topics: vec!["core/nonsense".into()],
        ..bridge_cfg(&free_endpoint())
    };
    assert!(Bridge::start(&bus, bad)
        .err()
        .unwrap()
        .to_string()
        .contains("unknown topic"));
    let looped = BridgeConfig {
        in_topics: vec!["core/spikes".into()],
        ..bridge_cfg(&free_endpoint())
    };
    assert!(Bridge::start(&bus, looped)
        .err()
        .unwrap()
        .to_string()
        .contains("loop"));
}

#[test]
fn queryable_served_by_a_client_of_the_bridge() {
    let ep = free_endpoint();
    let hub = MemHub::new();
    let bus = Bus::in_memory("rz4", &hub);
    let bridge = Bridge::start(&bus, bridge_cfg(&ep)).unwrap();
    // The map-store: its own client session to the bridge.
    let store = ZenohConfig::client_of(&ep).open().unwrap();
    let _q = bz::declare_json_queryable(&store, "hipponav/rz4/map/current", |params| {
        if params.contains("fail") {
            Err("no such map".into())
        } else {
            Ok(serde_json::json!({"cells": [1, 2, 3], "params": params}))
        }
    })
    .unwrap();
    // A laptop: another client of the bridge.
    let laptop = ZenohConfig::client_of(&ep).open().unwrap();
    let replies = until("a reply", || {
        let r = bz::get_json(
            &laptop,
            "hipponav/rz4/map/current?x=1",
            Duration::from_millis(500),
        )
        .unwrap();
        (!r.is_empty()).then_some(r)
    });
    assert_eq!(
        replies,
        vec![Ok(serde_json::json!({"cells": [1, 2, 3], "params": "x=1"}))]
    );
    let replies = bz::get_json(
        &laptop,
        "hipponav/rz4/map/current?fail",
        Duration::from_secs(5),
    )
    .unwrap();
    assert_eq!(replies, vec![Err("no such map".to_string())]);
    // Also on the bridge's own session.
    let _q2 = bz::declare_json_queryable(bridge.session(), "hipponav/rz4/bridge/ping", |_| {
        Ok(serde_json::json!("pong"))
    })
    .unwrap();
    let r = until("ping", || {
        let r = bz::get_json(
            &laptop,
            "hipponav/rz4/bridge/ping",
            Duration::from_millis(500),
        )
        .unwrap();
        (!r.is_empty()).then_some(r)
    });
    assert_eq!(r, vec![Ok(serde_json::json!("pong"))]);
}

/// Zenoh keeps no history, so a view that connects after the first map updates
/// asks the bridge's `map/latest`: every cell forwarded so far, newest seq only.
#[test]
fn a_late_client_gets_the_map_so_far_newest_per_cell() {
    use protocol::MapUpdate;
    let ep = free_endpoint();
    let hub = MemHub::new();
    let bus = Bus::in_memory("rzl", &hub);
    let bridge = Bridge::start(&bus, bridge_cfg(&ep)).unwrap();
    let tx = bus.publisher(topics::MAP_UPDATE).unwrap();
    let up = |seq, position, state| MapUpdate {
        seq,
        tick: seq * 10,
        position,
        state,
        _pad: [0; 3],
    };
    // Cell 4 learned twice: only seq 3 counts. Sent before anyone listens remotely.
    for u in [up(1, 4, 1), up(2, 7, 2), up(3, 4, 5)] {
        tx.send(&u).unwrap();
    }
    until("the bridge to forward 3 updates", || {
        (bridge.stats().out_msgs.load(Ordering::Relaxed) >= 3).then_some(())
    });
    let late = ZenohConfig::client_of(&ep).open().unwrap();
    let key = bz::latest_map_key("rzl");
    let answer = until("a map/latest answer", || {
        let r = bz::get_json(&late, &key, Duration::from_secs(2)).unwrap();
        r.into_iter().next().map(|r| r.unwrap())
    });
    assert_eq!(answer["topic"], "map/update");
    let cells: Vec<MapUpdate> = answer["messages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| bz::decode::<MapUpdate>("map/update", e.to_string().as_bytes()).unwrap())
        .collect();
    assert_eq!(cells, vec![up(3, 4, 5), up(2, 7, 2)]);
}

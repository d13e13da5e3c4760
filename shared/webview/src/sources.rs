//! Where the view's inputs come from: the local bus (the `viewer` service) or
//! Zenoh (`hipponav view --connect`, through the zenoh-bridge's JSON envelopes).
//! Both only read; neither can publish anything but the viewer's own status.
use crate::hub::Hub;
use crate::model::Input;
use bus::zenoh::{api as z, decode, Session, Wait};
use bus::{wait_any, Bus, BusError, Subscriber, Waitable};
use protocol::{topics, Checkpoint, MapUpdate, Pose, Reached, RobotCmd, SpikeBatch, Status};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The topics the page is made of, subscribed on the local bus.
pub struct BusSource {
    map: Subscriber<MapUpdate>,
    pose: Subscriber<Pose>,
    cmd: Subscriber<RobotCmd>,
    spikes: Subscriber<SpikeBatch>,
    reached: Subscriber<Reached>,
    checkpoints: Subscriber<Checkpoint>,
    status: Subscriber<Status>,
}

impl BusSource {
    /// Subscribes every topic (before the run starts: the bus has no history).
    pub fn open(bus: &Bus) -> Result<BusSource, BusError> {
        Ok(BusSource {
            map: bus.subscriber(topics::MAP_UPDATE)?,
            pose: bus.subscriber(topics::ROBOT_POSE)?,
            cmd: bus.subscriber(topics::ROBOT_CMD)?,
            spikes: bus.subscriber(topics::CORE_SPIKES)?,
            reached: bus.subscriber(topics::CORE_REACHED)?,
            checkpoints: bus.subscriber(topics::MAP_CHECKPOINT)?,
            status: bus.subscriber(topics::STATUS)?,
        })
    }

    /// Moves everything waiting into the hub. The bus publishers block on a full
    /// queue (docs/architecture.md), so this must be called often: it never waits
    /// on a page.
    pub fn pump(&self, hub: &Hub) -> Result<usize, BusError> {
        let mut n = 0;
        fn each<T: bus::Message>(
            s: &Subscriber<T>,
            hub: &Hub,
            n: &mut usize,
            f: impl Fn(T) -> Input,
        ) -> Result<(), BusError> {
            while let Some(m) = s.try_recv()? {
                *n += 1;
                hub.apply(f(m));
            }
            Ok(())
        }
        each(&self.map, hub, &mut n, Input::Map)?;
        each(&self.pose, hub, &mut n, Input::Pose)?;
        each(&self.cmd, hub, &mut n, Input::Cmd)?;
        each(&self.spikes, hub, &mut n, Input::Spikes)?;
        each(&self.reached, hub, &mut n, Input::Reached)?;
        while let Some(j) = self
            .checkpoints
            .try_recv_with(|c| c.json.as_str().into_owned())?
        {
            n += 1;
            hub.apply(Input::Checkpoint(j));
        }
        each(&self.status, hub, &mut n, Input::Status)?;
        Ok(n)
    }

    /// Pumps until `stop` (wakes on data, and every 100 ms for the flag).
    pub fn run(&self, hub: &Hub, stop: &AtomicBool) -> Result<(), BusError> {
        let w: [&dyn Waitable; 7] = [
            &self.map,
            &self.pose,
            &self.cmd,
            &self.spikes,
            &self.reached,
            &self.checkpoints,
            &self.status,
        ];
        while !stop.load(Ordering::Relaxed) {
            wait_any(&w, Duration::from_millis(100))?;
            self.pump(hub)?;
        }
        Ok(())
    }
}

/// Parses one Zenoh sample of `hipponav/<robot>/<suffix>` into an input;
/// anything malformed becomes [`Input::Bad`] naming the topic and the problem.
pub fn decode_sample(suffix: &str, payload: &[u8]) -> Option<Input> {
    to_input(suffix, payload, false)
}

/// One message of a recording (`hipponav launch --record`): the message's own
/// JSON, without the Zenoh envelope.
pub fn decode_recorded(suffix: &str, payload: &[u8]) -> Option<Input> {
    to_input(suffix, payload, true)
}

fn to_input(suffix: &str, payload: &[u8], plain: bool) -> Option<Input> {
    fn d<T: for<'de> serde::Deserialize<'de>>(
        suffix: &str,
        payload: &[u8],
        plain: bool,
        f: impl FnOnce(T) -> Input,
    ) -> Input {
        let m = if plain {
            serde_json::from_slice(payload).map_err(|e| format!("{suffix}: {e}"))
        } else {
            decode::<T>(suffix, payload).map_err(|e| e.to_string())
        };
        match m {
            Ok(m) => f(m),
            Err(error) => Input::Bad {
                topic: suffix.to_string(),
                error,
            },
        }
    }
    Some(match suffix {
        s if s == topics::MAP_UPDATE.suffix => d(s, payload, plain, Input::Map),
        s if s == topics::ROBOT_POSE.suffix => d(s, payload, plain, Input::Pose),
        s if s == topics::ROBOT_CMD.suffix => d(s, payload, plain, Input::Cmd),
        s if s == topics::CORE_SPIKES.suffix => d(s, payload, plain, Input::Spikes),
        s if s == topics::CORE_REACHED.suffix => d(s, payload, plain, Input::Reached),
        s if s == topics::STATUS.suffix => d(s, payload, plain, Input::Status),
        s if s == topics::MAP_CHECKPOINT.suffix => d(s, payload, plain, |c: Checkpoint| {
            Input::Checkpoint(c.json.as_str().into_owned())
        }),
        _ => return None,
    })
}

/// A Zenoh subscription feeding the hub; keep it alive while viewing.
pub struct ZenohSource {
    pub session: Session,
    _sub: z::pubsub::Subscriber<()>,
}

impl ZenohSource {
    /// Subscribes `hipponav/<robot>/**` on `session`.
    pub fn start(session: Session, robot: &str, hub: Hub) -> Result<ZenohSource, BusError> {
        let prefix = format!("hipponav/{robot}/");
        let late_hub = hub.clone();
        let sub = session
            .declare_subscriber(format!("hipponav/{robot}/**"))
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                let suffix = key.strip_prefix(&prefix).unwrap_or(key);
                if let Some(input) = decode_sample(suffix, &sample.payload().to_bytes()) {
                    hub.apply(input);
                }
            })
            .wait()
            .map_err(|e| BusError::Zenoh(format!("subscribing hipponav/{robot}/**: {e}")))?;
        // Zenoh keeps no history: what the bridge forwarded before this view
        // joined comes from its `map/latest` answer (a few tries: the bridge's
        // queryable may be declared to this session a moment after it connects).
        // Live updates already received are newer and win by seq in the model.
        let (s2, key) = (session.clone(), bus::zenoh::latest_map_key(robot));
        let spawned = std::thread::Builder::new()
            .name("view-late-join".into())
            .spawn(move || {
                for wait_ms in [0u64, 50, 200, 1000] {
                    std::thread::sleep(Duration::from_millis(wait_ms));
                    match bus::zenoh::get_json(&s2, &key, Duration::from_secs(2)) {
                        Ok(replies) if !replies.is_empty() => {
                            let n = apply_latest(&late_hub, &replies);
                            tracing::info!(cells = n, "map so far from the bridge");
                            return;
                        }
                        Ok(_) => {}
                        Err(e) => tracing::debug!("{key}: {e}"),
                    }
                }
                tracing::info!("{key}: no answer (a bridge without late-join support?)");
            });
        if let Err(e) = spawned {
            tracing::warn!("no late-join query: {e}");
        }
        Ok(ZenohSource { session, _sub: sub })
    }
}

/// Applies the envelopes of `map/latest` answers; returns how many were cells.
fn apply_latest(hub: &Hub, replies: &[Result<serde_json::Value, String>]) -> usize {
    let mut n = 0;
    for r in replies {
        let v = match r {
            Ok(v) => v,
            Err(e) => {
                tracing::warn!("map/latest: {e}");
                continue;
            }
        };
        let topic = v["topic"].as_str().unwrap_or_default();
        for env in v["messages"].as_array().into_iter().flatten() {
            let bytes = env.to_string();
            if let Some(input) = decode_sample(topic, bytes.as_bytes()) {
                n += matches!(input, Input::Map(_)) as usize;
                hub.apply(input);
            }
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn malformed_samples_name_the_topic() {
        match decode_sample("map/update", b"{not json") {
            Some(Input::Bad { topic, error }) => {
                assert_eq!(topic, "map/update");
                assert!(error.contains("not a hipponav envelope"), "{error}");
            }
            other => panic!("{other:?}"),
        }
        let wrong = br#"{"v":1,"topic":"map/update","msg":{"seq":"x"}}"#;
        assert!(matches!(
            decode_sample("map/update", wrong),
            Some(Input::Bad { .. })
        ));
        let ok = bus::zenoh::encode(
            "map/update",
            &MapUpdate {
                seq: 3,
                tick: 9,
                position: 2,
                state: 5,
                _pad: [0; 3],
            },
        )
        .unwrap();
        assert!(matches!(decode_sample("map/update", &ok), Some(Input::Map(u)) if u.seq == 3));
        assert!(decode_sample("core/weights", b"{}").is_none());
    }

    #[test]
    fn recorded_messages_are_plain_json_and_bad_ones_name_the_topic() {
        let u = MapUpdate {
            seq: 4,
            tick: 9,
            position: 2,
            state: 5,
            _pad: [0; 3],
        };
        let plain = serde_json::to_vec(&u).unwrap();
        assert!(matches!(decode_recorded("map/update", &plain), Some(Input::Map(m)) if m == u));
        // An envelope is not what a recording holds.
        let env = bus::zenoh::encode("map/update", &u).unwrap();
        match decode_recorded("map/update", &env) {
            Some(Input::Bad { topic, error }) => {
                assert_eq!(topic, "map/update");
                assert!(error.starts_with("map/update: "), "{error}");
            }
            other => panic!("{other:?}"),
        }
        assert!(decode_recorded("core/weights", b"{}").is_none());
    }
}

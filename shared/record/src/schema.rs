//! One JSON Schema per message type, stored in every recording (schema encoding
//! `jsonschema`, message encoding `json`: the serde JSON of the protocol type, the
//! same text the Zenoh bridge carries inside its envelope). Padding fields are not
//! serialized; fixed-capacity vectors and strings carry only their used part, so a
//! reader needs nothing but the schema to decode a message.
use serde_json::{json, Value};

/// One topic: its suffix under `hipponav/<robot>/`, the schema name (the iceoryx2
/// type name, which carries the protocol version) and the schema.
#[derive(Debug, Clone)]
pub struct TopicSchema {
    pub suffix: &'static str,
    pub type_name: String,
    pub schema: Value,
}

fn int(bits: u32, what: &str) -> Value {
    let max: u64 = if bits == 64 {
        u64::MAX
    } else {
        (1u64 << bits) - 1
    };
    json!({ "type": "integer", "minimum": 0, "maximum": max, "description": what })
}
fn u64_(what: &str) -> Value {
    int(64, what)
}
fn u32_(what: &str) -> Value {
    int(32, what)
}
fn u8_(what: &str) -> Value {
    int(8, what)
}
fn i32_(what: &str) -> Value {
    json!({ "type": "integer", "minimum": i32::MIN, "maximum": i32::MAX, "description": what })
}
fn f64_(what: &str) -> Value {
    json!({ "type": "number", "description": what })
}
fn array(items: Value, max: usize, what: &str) -> Value {
    json!({ "type": "array", "items": items, "maxItems": max, "description": what })
}
/// A `FixedStr<N>`: at most `max_bytes` bytes of UTF-8.
fn text(max_bytes: usize, what: &str) -> Value {
    json!({ "type": "string", "description": format!("{what} (at most {max_bytes} bytes of UTF-8)") })
}

fn object(type_name: &str, doc: &str, fields: &[(&str, Value)]) -> Value {
    let mut props = serde_json::Map::new();
    for (k, v) in fields {
        props.insert((*k).to_string(), v.clone());
    }
    let required: Vec<&str> = fields.iter().map(|(k, _)| *k).collect();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": type_name,
        "description": doc,
        "type": "object",
        "properties": Value::Object(props),
        "required": required,
        "additionalProperties": false,
    })
}

/// Every topic of `protocol::topics` with its schema.
pub fn topic_schemas() -> Vec<TopicSchema> {
    use protocol::{topics as t, *};
    let v = PROTOCOL_VERSION;
    let name = |ty: &str| format!("hipponav.v{v}.{ty}");
    let spike_batch = |doc: &str| {
        object(
            &name("SpikeBatch"),
            doc,
            &[
                ("tick", u64_("1 ms tick")),
                ("population", u32_("0=Il 1=Ol 2=PpcOut 3=Ca3Cue 4=Ca3Cont")),
                ("neurons", array(u32_("neuron index"), MAX_SPIKES, "")),
            ],
        )
    };
    let mut out = vec![
        (
            t::CORE_INJECT.suffix,
            "SpikeBatch",
            spike_batch("IL spikes injected by the planner"),
        ),
        (
            t::CORE_SPIKES.suffix,
            "SpikeBatch",
            spike_batch("output spikes of one population in one tick"),
        ),
        (
            t::CORE_GRANT.suffix,
            "Grant",
            object(
                &name("Grant"),
                "lockstep clock: simulate up to and including tick `until`",
                &[
                    ("seq", u64_("")),
                    ("until", u64_("")),
                    ("flags", u32_("1=SNAPSHOT 2=FINISH 4=CHECKPOINT 8=RESTORE")),
                ],
            ),
        ),
        (
            t::CORE_REACHED.suffix,
            "Reached",
            object(
                &name("Reached"),
                "the core simulated up to `tick`",
                &[
                    ("seq", u64_("the grant answered")),
                    ("tick", u64_("")),
                    ("batches", u64_("output batches published so far")),
                    ("max_late_us", u64_("")),
                ],
            ),
        ),
        (
            t::CORE_WEIGHTS.suffix,
            "WeightChunk",
            object(
                &name("WeightChunk"),
                "a chunk of a CA3cue -> CA3cont weight snapshot, row-major [cue][content]",
                &[
                    ("snapshot", u64_("")),
                    ("tick", u64_("")),
                    ("cues", u32_("")),
                    ("contents", u32_("")),
                    (
                        "offset",
                        u32_("index of the first weight in the flattened matrix"),
                    ),
                    ("chunks", u32_("chunks in the snapshot")),
                    ("weights", array(f64_("f32 weight"), WEIGHT_CHUNK, "")),
                ],
            ),
        ),
        (
            t::ROBOT_CMD.suffix,
            "RobotCmd",
            object(
                &name("RobotCmd"),
                "a command to the robot",
                &[
                    ("seq", u64_("")),
                    ("kind", u8_("1=Move 2=Scan 3=Reset")),
                    ("direction", u8_("0=Up 1=Left 2=Down 3=Right")),
                    ("x", i32_("Reset only")),
                    ("y", i32_("Reset only")),
                    ("scans", u32_("Reset only: scans made at that pose")),
                ],
            ),
        ),
        (
            t::ROBOT_REPLY.suffix,
            "RobotReply",
            object(
                &name("RobotReply"),
                "the robot's answer to the command with the same seq",
                &[
                    ("seq", u64_("")),
                    ("kind", u8_("1=MoveDone 2=Scan 3=Error")),
                    (
                        "readings",
                        json!({ "type": "array", "items": u8_("5=Free 6=Obstacle 254=Wall 255=Missing"), "minItems": 3, "maxItems": 3, "description": "right, front, left" }),
                    ),
                    ("detail", text(120, "error text")),
                ],
            ),
        ),
        (
            t::ROBOT_POSE.suffix,
            "Pose",
            object(
                &name("Pose"),
                "grid cell + heading, and the metric pose (30 cm cells)",
                &[
                    ("seq", u64_("")),
                    ("cell_x", i32_("")),
                    ("cell_y", i32_("")),
                    ("heading", u8_("0=Up 1=Left 2=Down 3=Right")),
                    ("x", f64_("m")),
                    ("y", f64_("m")),
                    ("theta", f64_("rad")),
                ],
            ),
        ),
        (
            t::ROBOT_HEALTH.suffix,
            "LinkHealth",
            object(
                &name("LinkHealth"),
                "robot-link counters",
                &[
                    ("seq", u64_("")),
                    ("last_rtt_us", u64_("")),
                    ("max_rtt_us", u64_("")),
                    ("requests", u64_("")),
                    ("timeouts", u64_("")),
                    ("retries", u64_("")),
                    ("bad_datagrams", u64_("")),
                ],
            ),
        ),
        (
            t::MAP_UPDATE.suffix,
            "MapUpdate",
            object(
                &name("MapUpdate"),
                "state learned at position (1-based) at tick",
                &[
                    ("seq", u64_("")),
                    ("tick", u64_("")),
                    ("position", u32_("1-based")),
                    ("state", u8_("cell state code")),
                ],
            ),
        ),
        (
            t::MAP_CHECKPOINT.suffix,
            "Checkpoint",
            object(
                &name("Checkpoint"),
                "controller state at an iteration boundary",
                &[
                    ("seq", u64_("")),
                    ("iteration", u64_("")),
                    ("tick", u64_("")),
                    ("last_update", u64_("")),
                    ("json", text(CHECKPOINT_BYTES, "nav::Checkpoint as JSON")),
                ],
            ),
        ),
        (
            t::MAP_ACK.suffix,
            "MapAck",
            object(
                &name("MapAck"),
                "the map-store committed this seq",
                &[("seq", u64_("")), ("kind", u8_("1=MapUpdate 2=Checkpoint"))],
            ),
        ),
        (
            t::STATUS.suffix,
            "Status",
            object(
                &name("Status"),
                "service lifecycle",
                &[
                    ("service", text(32, "")),
                    ("pid", u32_("")),
                    (
                        "state",
                        u8_("0=Starting 1=Ready 2=Running 3=Done 4=Failed 5=Stopping"),
                    ),
                    ("detail", text(200, "")),
                ],
            ),
        ),
    ];
    out.sort_by_key(|(s, _, _)| *s);
    out.into_iter()
        .map(|(suffix, ty, schema)| TopicSchema {
            suffix,
            type_name: name(ty),
            schema,
        })
        .collect()
}

/// The schema of topic `suffix`.
pub fn schema_of(suffix: &str) -> Option<TopicSchema> {
    topic_schemas().into_iter().find(|t| t.suffix == suffix)
}

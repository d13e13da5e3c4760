//! hipponav message types.
//!
//! One definition per message. Every message is plain `#[repr(C)]` data of a fixed
//! size, so iceoryx2 can move it through shared memory without copying, and every
//! message is serde-serializable (the used part only) for Zenoh and files.
//!
//! Enumerations travel as raw integers: a peer writing shared memory can put any
//! bit pattern there, so decoding goes through `TryFrom`, which fails with a
//! [`DecodeError`] naming the field instead of producing an invalid Rust enum.
//!
//! Versioning: [`PROTOCOL_VERSION`] is part of every iceoryx2 type name
//! (`hipponav.v1.SpikeBatch`), so a service built against another layout cannot
//! connect to the topic (iceoryx2 compares type name, size and alignment), and the
//! Zenoh bridge wraps payloads in an envelope carrying the version.
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};
use std::marker::PhantomData;

pub mod fixed;
pub use fixed::{CapacityError, FixedStr, FixedVec};
/// The shared vocabulary the messages carry as raw codes.
pub use vocab::{state, validate_robot_id, CellState, Heading, Population, Reading};

/// Bumped whenever any message layout or meaning changes.
pub const PROTOCOL_VERSION: u16 = 1;

/// A raw integer field held a value the receiver does not know.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}.{field}: unknown value {value} (expected {expected})")]
pub struct DecodeError {
    pub message: &'static str,
    pub field: &'static str,
    pub value: u64,
    pub expected: &'static str,
}

macro_rules! code_enum {
    ($(#[$m:meta])* $name:ident : $repr:ty, $msg:literal . $field:literal { $($(#[$vm:meta])* $v:ident = $n:literal),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
        #[serde(rename_all = "snake_case")]
        #[repr($repr)]
        pub enum $name { $($(#[$vm])* $v = $n),+ }
        impl $name {
            pub const ALL: &'static [$name] = &[$($name::$v),+];
            pub fn code(self) -> $repr { self as $repr }
        }
        impl TryFrom<$repr> for $name {
            type Error = DecodeError;
            fn try_from(x: $repr) -> Result<Self, DecodeError> {
                match x {
                    $($n => Ok($name::$v),)+
                    _ => Err(DecodeError {
                        message: $msg,
                        field: $field,
                        value: x as u64,
                        expected: concat!($(stringify!($n), "=", stringify!($v), " "),+),
                    }),
                }
            }
        }
    };
}

code_enum! {
    /// What a robot command asks for.
    CmdKind: u8, "RobotCmd"."kind" {
        Move = 1,
        Scan = 2,
        /// Reset the robot to a pose (simulator / emulator only).
        Reset = 3,
    }
}

code_enum! {
    /// What a robot reply reports.
    ReplyKind: u8, "RobotReply"."kind" {
        MoveDone = 1,
        Scan = 2,
        Error = 3,
    }
}

code_enum! {
    /// Service lifecycle, published on the status topic.
    ServiceState: u8, "Status"."state" {
        Starting = 0,
        Ready = 1,
        Running = 2,
        Done = 3,
        Failed = 4,
        Stopping = 5,
    }
}

/// Most spikes one batch carries; a tick with more spikes in one population is
/// split over several batches with the same tick.
pub const MAX_SPIKES: usize = 64;

/// Spikes of one population in one tick. Used for injection (planner → core,
/// `tick` = the tick the injector emits them) and output (core → everyone).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[type_name("hipponav.v1.SpikeBatch")]
#[repr(C)]
pub struct SpikeBatch {
    pub tick: u64,
    pub population: u32,
    pub neurons: FixedVec<u32, MAX_SPIKES>,
}

impl SpikeBatch {
    pub fn new(tick: u64, population: Population) -> Self {
        Self {
            tick,
            population: population.code(),
            neurons: FixedVec::new(),
        }
    }
    /// Sets every field (a batch built in place in a loaned sample, see
    /// `bus::Publisher::send_in_place`): writes 16 + 4 × n bytes, not the whole batch.
    pub fn fill(
        &mut self,
        tick: u64,
        population: u32,
        neurons: &[u32],
    ) -> Result<(), CapacityError> {
        self.tick = tick;
        self.population = population;
        self.neurons.clear();
        self.neurons.extend_from_slice(neurons)
    }
    /// The end of a replay on `map/replay`: `tick` holds how many batches the
    /// replay sent before it ([`REPLAY_END`]).
    pub fn replay_end(batches: u64) -> Self {
        Self {
            tick: batches,
            population: REPLAY_END,
            neurons: FixedVec::new(),
        }
    }
    pub fn is_replay_end(&self) -> bool {
        self.population == REPLAY_END
    }
    pub fn population(&self) -> Result<Population, DecodeError> {
        Population::from_code(self.population).ok_or(DecodeError {
            message: "SpikeBatch",
            field: "population",
            value: self.population as u64,
            expected: "0=Il 1=Ol 2=PpcOut 3=Ca3Cue 4=Ca3Cont",
        })
    }
}

/// `SpikeBatch::population` of the batch that ends a replay on `map/replay`
/// (planner → a restarted map-store: the core's spike batches it missed, then
/// this marker; docs/architecture.md#durability-and-restarts). Never a population.
pub const REPLAY_END: u32 = u32::MAX;

/// The order in which the core publishes output spikes on `core/spikes`
/// (docs/architecture.md#lockstep): tick by tick and, within a tick, population
/// by population in this order, each split into batches of at most
/// [`MAX_SPIKES`]. `spikes` must be in tick order; `key` gives (tick,
/// population, neuron) of one; `emit` gets every batch (tick, population,
/// neurons). Recorders and replays use the same function, so their batches
/// match the service's exactly.
pub fn output_batches<S, E>(
    spikes: &[S],
    key: impl Fn(&S) -> (u64, Population, u32),
    mut emit: impl FnMut(u64, Population, &[u32]) -> Result<(), E>,
) -> Result<(), E> {
    const ORDER: [Population; 3] = [Population::Il, Population::Ol, Population::PpcOut];
    let mut buf = [0u32; MAX_SPIKES];
    let mut i = 0;
    while i < spikes.len() {
        let tick = key(&spikes[i]).0;
        let mut j = i;
        while j < spikes.len() && key(&spikes[j]).0 == tick {
            j += 1;
        }
        for pop in ORDER {
            let mut n = 0;
            for s in &spikes[i..j] {
                let (_, p, neuron) = key(s);
                if p != pop {
                    continue;
                }
                if n == MAX_SPIKES {
                    emit(tick, pop, &buf)?;
                    n = 0;
                }
                buf[n] = neuron;
                n += 1;
            }
            if n > 0 {
                emit(tick, pop, &buf[..n])?;
            }
        }
        i = j;
    }
    Ok(())
}

/// Lockstep clock: "simulate up to and including tick `until`".
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[type_name("hipponav.v1.Grant")]
#[repr(C)]
pub struct Grant {
    pub seq: u64,
    pub until: u64,
    /// [`grant_flags`] bits.
    pub flags: u32,
    #[serde(skip)]
    pub _pad: u32,
}

/// Bits of [`Grant::flags`].
pub mod grant_flags {
    /// After reaching the tick, publish a full weight snapshot on `core/weights`
    /// (before `reached`).
    pub const SNAPSHOT: u32 = 1;
    /// The run is over: this is the last grant (the core may report done).
    pub const FINISH: u32 = 2;
    /// After reaching the tick, make the core's state durable (a consistent point the
    /// run can rewind to) before answering.
    pub const CHECKPOINT: u32 = 4;
    /// Rewind: put the core back in the state it had when its clock's next tick was
    /// `until` at a durable checkpoint (`until = 0`: the fresh network), dropping
    /// everything after it. Answered with `reached.tick = until − 1`, or, if the core
    /// has no such checkpoint, with its state unchanged and
    /// `reached.max_late_us = RESTORE_FAILED`.
    pub const RESTORE: u32 = 8;
    /// `Reached::max_late_us` of a RESTORE the core could not do.
    pub const RESTORE_FAILED: u64 = u64::MAX;
}

/// The core simulated up to `tick`, and every spike ≤ `tick` has been published.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[type_name("hipponav.v1.Reached")]
#[repr(C)]
pub struct Reached {
    /// The grant this answers (0 in real-time mode).
    pub seq: u64,
    pub tick: u64,
    /// Output spike batches published so far (lets a receiver detect loss).
    pub batches: u64,
    /// Real-time mode: worst lateness of a tick since the previous Reached, µs.
    pub max_late_us: u64,
}

/// Weights per chunk of a snapshot.
pub const WEIGHT_CHUNK: usize = 512;

/// A chunk of a CA3cue → CA3cont weight snapshot, row-major `[cue][content]`.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[type_name("hipponav.v1.WeightChunk")]
#[repr(C)]
pub struct WeightChunk {
    pub snapshot: u64,
    pub tick: u64,
    pub cues: u32,
    pub contents: u32,
    /// Index of the first weight of this chunk in the flattened matrix.
    pub offset: u32,
    /// Number of chunks in the snapshot (the receiver knows when it has them all).
    pub chunks: u32,
    pub weights: FixedVec<f32, WEIGHT_CHUNK>,
}

impl WeightChunk {
    /// Sets every field of chunk `offset / WEIGHT_CHUNK` of snapshot `tick` (built
    /// in place in a loaned sample: writes 36 + 4 × n bytes).
    pub fn fill(
        &mut self,
        tick: u64,
        cues: u32,
        contents: u32,
        offset: u32,
        chunks: u32,
        weights: &[f32],
    ) -> Result<(), CapacityError> {
        self.snapshot = tick;
        self.tick = tick;
        self.cues = cues;
        self.contents = contents;
        self.offset = offset;
        self.chunks = chunks;
        self.weights.clear();
        self.weights.extend_from_slice(weights)
    }
}

/// A command to the robot (robot-link, robot-sim).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[type_name("hipponav.v1.RobotCmd")]
#[repr(C)]
pub struct RobotCmd {
    pub seq: u64,
    /// [`CmdKind`] code.
    pub kind: u8,
    /// [`Heading`] code (moves; for Reset the heading).
    pub direction: u8,
    #[serde(skip)]
    pub _pad: [u8; 2],
    /// Reset only: the cell to put the robot on.
    pub x: i32,
    pub y: i32,
    /// Reset only: scans made before that pose (the checkpoint's count). A
    /// simulator's world events are keyed by scan count, so a rewound simulator
    /// brings its world back to this count; a physical robot ignores it.
    /// Absent in recordings from before it existed: 0.
    #[serde(default)]
    pub scans: u32,
    #[serde(skip)]
    pub _pad2: [u8; 4],
}

impl RobotCmd {
    pub fn kind(&self) -> Result<CmdKind, DecodeError> {
        CmdKind::try_from(self.kind)
    }
    pub fn direction(&self) -> Result<Heading, DecodeError> {
        decode_heading(self.direction, "RobotCmd", "direction")
    }
}

/// The robot's answer to the command with the same `seq`.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[type_name("hipponav.v1.RobotReply")]
#[repr(C)]
pub struct RobotReply {
    pub seq: u64,
    /// [`ReplyKind`] code.
    pub kind: u8,
    /// Scan: [`Reading`] codes for right, front, left of the heading at scan time.
    pub readings: [u8; 3],
    #[serde(skip)]
    pub _pad: [u8; 4],
    /// Error: what went wrong, for logs and the run summary.
    pub detail: FixedStr<120>,
}

impl RobotReply {
    pub fn kind(&self) -> Result<ReplyKind, DecodeError> {
        ReplyKind::try_from(self.kind)
    }
    pub fn readings(&self) -> Result<[Reading; 3], DecodeError> {
        let r = |c: u8| {
            Reading::from_code(c).ok_or(DecodeError {
                message: "RobotReply",
                field: "readings",
                value: c as u64,
                expected: "5=Free 6=Obstacle 254=Wall 255=Missing",
            })
        };
        Ok([
            r(self.readings[0])?,
            r(self.readings[1])?,
            r(self.readings[2])?,
        ])
    }
}

/// Where the robot is: grid cell + heading, and the same as a metric 2-D pose
/// (x, y in metres, θ in radians; 30 cm cells) for continuous-space viewers.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[type_name("hipponav.v1.Pose")]
#[repr(C)]
pub struct Pose {
    pub seq: u64,
    pub cell_x: i32,
    pub cell_y: i32,
    /// [`Heading`] code.
    pub heading: u8,
    #[serde(skip)]
    pub _pad: [u8; 7],
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Pose {
    pub fn heading(&self) -> Result<Heading, DecodeError> {
        decode_heading(self.heading, "Pose", "heading")
    }
}

/// A heading code field.
pub fn decode_heading(
    code: u8,
    message: &'static str,
    field: &'static str,
) -> Result<Heading, DecodeError> {
    Heading::from_code(code as u32).ok_or(DecodeError {
        message,
        field,
        value: code as u64,
        expected: "0=Up 1=Left 2=Down 3=Right",
    })
}

/// The planner stored `state` for `position` (1-based) at `tick` (a reinforced learn).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[type_name("hipponav.v1.MapUpdate")]
#[repr(C)]
pub struct MapUpdate {
    /// Strictly increasing per planner run; receivers drop duplicates by seq.
    pub seq: u64,
    pub tick: u64,
    pub position: u32,
    pub state: u8,
    #[serde(skip)]
    pub _pad: [u8; 3],
}

/// The map-store committed the MapUpdate or Checkpoint with this `seq` (durable):
/// the planner may forget it; until then it resends after a map-store restart.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[type_name("hipponav.v1.MapAck")]
#[repr(C)]
pub struct MapAck {
    pub seq: u64,
    /// 1 = MapUpdate, 2 = Checkpoint.
    pub kind: u8,
    #[serde(skip)]
    pub _pad: [u8; 7],
}

/// Largest serialized controller checkpoint.
pub const CHECKPOINT_BYTES: usize = 60 * 1024;

/// Controller state at an iteration boundary, as JSON text (its schema belongs to
/// the `nav` crate; the transport only carries it).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[type_name("hipponav.v1.Checkpoint")]
#[repr(C)]
pub struct Checkpoint {
    pub seq: u64,
    pub iteration: u64,
    pub tick: u64,
    /// seq of the last MapUpdate issued before this checkpoint.
    pub last_update: u64,
    pub json: FixedStr<CHECKPOINT_BYTES>,
}

/// The map-store's name on `status` (robot services resend it their recent poses
/// when it restarts).
pub const MAP_STORE: &str = "map-store";

/// Lifecycle and health of a service.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[type_name("hipponav.v1.Status")]
#[repr(C)]
pub struct Status {
    pub service: FixedStr<32>,
    pub pid: u32,
    /// [`ServiceState`] code.
    pub state: u8,
    #[serde(skip)]
    pub _pad: [u8; 3],
    pub detail: FixedStr<200>,
}

impl Status {
    pub fn new(service: &str, state: ServiceState, detail: &str) -> Self {
        Self {
            service: FixedStr::truncated(service),
            pid: std::process::id(),
            state: state.code(),
            _pad: [0; 3],
            detail: FixedStr::truncated(detail),
        }
    }
    pub fn state(&self) -> Result<ServiceState, DecodeError> {
        ServiceState::try_from(self.state)
    }
}

/// Health of the physical robot link (robot-link), published periodically.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, ZeroCopySend)]
#[type_name("hipponav.v1.LinkHealth")]
#[repr(C)]
pub struct LinkHealth {
    pub seq: u64,
    pub last_rtt_us: u64,
    pub max_rtt_us: u64,
    pub requests: u64,
    pub timeouts: u64,
    pub retries: u64,
    pub bad_datagrams: u64,
}

/// A typed topic: the name suffix under `hipponav/<robot>/` and its payload type.
pub struct Topic<T> {
    pub suffix: &'static str,
    /// One publisher, and one reader that waits on every message (a lockstep
    /// hand-over): the bus gives that reader a direct lane in shared memory
    /// beside the publish-subscribe queues the observers read (bus crate,
    /// `lane`).
    pub direct: bool,
    _t: PhantomData<fn() -> T>,
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Topic<T> {}

impl<T> Topic<T> {
    pub const fn new(suffix: &'static str) -> Self {
        Self {
            suffix,
            direct: false,
            _t: PhantomData,
        }
    }
    /// A topic with one publisher and one waiting reader ([`Topic::direct`]).
    pub const fn direct(suffix: &'static str) -> Self {
        Self {
            suffix,
            direct: true,
            _t: PhantomData,
        }
    }
    /// Full name for robot `robot`, used both as iceoryx2 service name and Zenoh key.
    pub fn name(&self, robot: &str) -> String {
        format!("hipponav/{robot}/{}", self.suffix)
    }
}

/// The suffix of a full topic name (`core/spikes` of `hipponav/r1/core/spikes`,
/// the inverse of [`Topic::name`]); a name of another form as it is.
pub fn topic_suffix(name: &str) -> &str {
    name.splitn(3, '/').nth(2).unwrap_or(name)
}

/// Every topic of the system (docs/architecture.md).
pub mod topics {
    use super::*;
    pub const CORE_INJECT: Topic<SpikeBatch> = Topic::new("core/inject");
    /// The planner's grants, read by the core (spiking-core or spinnaker-link).
    pub const CORE_GRANT: Topic<Grant> = Topic::direct("core/grant");
    pub const CORE_SPIKES: Topic<SpikeBatch> = Topic::new("core/spikes");
    /// The core's answers to grants, read by the planner.
    pub const CORE_REACHED: Topic<Reached> = Topic::direct("core/reached");
    pub const CORE_WEIGHTS: Topic<WeightChunk> = Topic::new("core/weights");
    pub const ROBOT_CMD: Topic<RobotCmd> = Topic::new("robot/cmd");
    pub const ROBOT_REPLY: Topic<RobotReply> = Topic::new("robot/reply");
    pub const ROBOT_POSE: Topic<Pose> = Topic::new("robot/pose");
    pub const ROBOT_HEALTH: Topic<LinkHealth> = Topic::new("robot/health");
    pub const MAP_UPDATE: Topic<MapUpdate> = Topic::new("map/update");
    pub const MAP_CHECKPOINT: Topic<Checkpoint> = Topic::new("map/checkpoint");
    pub const MAP_ACK: Topic<MapAck> = Topic::new("map/ack");
    /// The planner's copy of the core's spike batches a restarted map-store missed,
    /// ended by [`SpikeBatch::replay_end`].
    pub const MAP_REPLAY: Topic<SpikeBatch> = Topic::new("map/replay");
    pub const STATUS: Topic<Status> = Topic::new("status");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_batches_go_tick_by_tick_in_population_order_split_at_capacity() {
        use Population::*;
        // Tick 5: PPC, OL, IL mixed; 70 OL spikes at tick 6 (two batches); tick 7: IL.
        let mut spikes = vec![(5, PpcOut, 1), (5, Ol, 2), (5, Il, 3), (5, Ol, 4)];
        spikes.extend((0..70).map(|n| (6, Ol, n)));
        spikes.push((7, Il, 9));
        let mut got = Vec::new();
        output_batches(
            &spikes,
            |s| *s,
            |t, p, n| {
                got.push((t, p, n.to_vec()));
                Ok::<(), ()>(())
            },
        )
        .unwrap();
        let want = vec![
            (5, Il, vec![3]),
            (5, Ol, vec![2, 4]),
            (5, PpcOut, vec![1]),
            (6, Ol, (0..64).collect()),
            (6, Ol, (64..70).collect()),
            (7, Il, vec![9]),
        ];
        assert_eq!(got, want);
        // An error from emit stops at once.
        let mut calls = 0;
        let r = output_batches(
            &spikes,
            |s| *s,
            |_, _, _| {
                calls += 1;
                Err("stop")
            },
        );
        assert_eq!((r, calls), (Err("stop"), 1));
    }

    #[test]
    fn spike_batch_json_carries_only_used_neurons() {
        let mut b = SpikeBatch::new(42, Population::Ol);
        b.neurons.extend_from_slice(&[1, 3, 7]).unwrap();
        let j = serde_json::to_string(&b).unwrap();
        assert_eq!(j, r#"{"tick":42,"population":1,"neurons":[1,3,7]}"#);
        let back: SpikeBatch = serde_json::from_str(&j).unwrap();
        assert_eq!(back, b);
    }

    #[test]
    fn too_many_neurons_is_an_error_not_a_truncation() {
        let many: Vec<u32> = (0..(MAX_SPIKES as u32 + 1)).collect();
        let j = format!(r#"{{"tick":1,"population":0,"neurons":{:?}}}"#, many);
        let e = serde_json::from_str::<SpikeBatch>(&j)
            .unwrap_err()
            .to_string();
        assert!(e.contains("at most 64"), "{e}");
    }

    #[test]
    fn unknown_codes_name_the_field() {
        let e = SpikeBatch {
            population: 9,
            ..Default::default()
        }
        .population()
        .unwrap_err();
        assert_eq!(e.field, "population");
        assert!(
            e.to_string()
                .contains("SpikeBatch.population: unknown value 9"),
            "{e}"
        );
        let mut r = RobotReply {
            kind: ReplyKind::Scan.code(),
            ..Default::default()
        };
        r.readings = [5, 6, 7];
        assert!(r.readings().unwrap_err().to_string().contains("value 7"));
    }

    #[test]
    fn corrupt_length_is_clamped() {
        let mut v = FixedVec::<u32, 4>::new();
        v.push(1).unwrap();
        // What a misbehaving peer could write into shared memory.
        unsafe { *(&mut v as *mut FixedVec<u32, 4> as *mut u32) = 1000 };
        assert!(!v.is_valid());
        assert_eq!(v.len(), 4);
    }

    #[test]
    fn fixed_str_truncates_at_char_boundary() {
        let s = FixedStr::<4>::truncated("aé€");
        assert_eq!(s.as_str(), "aé");
        assert!(FixedStr::<4>::try_from_str("abcde").is_err());
    }

    #[test]
    fn topic_names_are_namespaced() {
        assert_eq!(topics::CORE_SPIKES.name("r1"), "hipponav/r1/core/spikes");
        assert!(validate_robot_id("r1-a_b").is_ok());
        assert!(validate_robot_id("a/b").is_err());
    }

    #[test]
    fn a_topic_suffix_is_the_name_without_its_robot() {
        let name = topics::CORE_SPIKES.name("r1");
        assert_eq!(topic_suffix(&name), topics::CORE_SPIKES.suffix);
        assert_eq!(topic_suffix("status"), "status");
    }

    #[test]
    fn type_names_carry_the_version() {
        assert_eq!(
            unsafe { <SpikeBatch as ZeroCopySend>::type_name() },
            "hipponav.v1.SpikeBatch"
        );
        assert_eq!(PROTOCOL_VERSION, 1);
    }
}

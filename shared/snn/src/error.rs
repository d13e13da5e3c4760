//! Build-time and run-time errors. Every variant names the offending item.

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BuildError {
    #[error("population label {0:?} is used twice")]
    DuplicateLabel(String),
    #[error("unknown population label {0:?}")]
    UnknownPopulation(String),
    #[error("population {label:?}: {why}")]
    BadPopulation { label: String, why: String },
    #[error("projection {proj}: one-to-one needs equal sizes, pre has {pre} neurons and post has {post}")]
    SizeMismatch { proj: String, pre: u32, post: u32 },
    #[error("projection {proj}: connection #{entry} uses {side} index {index}, but that population has {size} neurons")]
    IndexOutOfRange {
        proj: String,
        entry: usize,
        side: &'static str,
        index: u32,
        size: u32,
    },
    #[error("projection {proj}: delay {delay} is invalid (delays are integer ticks, 1..={max})")]
    BadDelay { proj: String, delay: u32, max: u32 },
    #[error("projection {proj}: weight {weight} is invalid ({why})")]
    BadWeight {
        proj: String,
        weight: f64,
        why: String,
    },
    #[error("projection {proj}: {why}")]
    BadSynapse { proj: String, why: String },
    #[error("the network has already started running; add populations and projections before the first tick")]
    AlreadyRunning,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RunError {
    #[error(
        "population {pop:?}: spike at tick {tick} is in the past (next tick to simulate is {now})"
    )]
    PastTick { pop: String, tick: u64, now: u64 },
    #[error("population {pop:?}: neuron {neuron} out of range (size {size})")]
    NeuronOutOfRange { pop: String, neuron: u32, size: u32 },
    #[error("population {0:?} is not a live spike injector")]
    NotInjector(String),
    #[error("projection #{proj}: no synapse {pre} -> {post}")]
    NoSuchSynapse { proj: usize, pre: u32, post: u32 },
    #[error("projection #{proj}: weight {weight} for {pre} -> {post} is invalid ({why})")]
    BadWeight {
        proj: usize,
        pre: u32,
        post: u32,
        weight: f64,
        why: String,
    },
    #[error("no projection #{0}")]
    NoSuchProjection(usize),
}

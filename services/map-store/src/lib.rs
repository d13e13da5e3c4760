//! map-store: the durable map of a hipponav run (docs/architecture.md#processes). `store` is the embedded
//! database; `service` the bus glue (subscribe, commit, ack, final outputs).
pub mod service;
pub mod store;

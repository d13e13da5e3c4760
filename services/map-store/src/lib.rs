//! map-store: the durable map of a hipponav run (docs/architecture.md#processes). The database schema is the
//! `store` crate's; `service` is the bus glue (subscribe, commit, ack, final outputs).
pub mod service;

//! Message types: #[repr(C)] fixed-size, zero-copy over iceoryx2, serde for Zenoh/files.

//! Typed publish/subscribe: iceoryx2 (local), in-memory (tests), Zenoh bridge (remote).

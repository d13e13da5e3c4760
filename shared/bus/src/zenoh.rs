//! Zenoh bridge (in progress).

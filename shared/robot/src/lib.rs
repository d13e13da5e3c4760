//! The original robot's UDP protocol (SPEC §7), link client, firmware emulator, pose geometry.

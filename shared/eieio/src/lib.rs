//! SpiNNaker EIEIO codec, SDP/SCP framing, database notification handshake (SPEC §8).

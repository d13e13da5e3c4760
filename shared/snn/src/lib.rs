//! Spiking neural network engine with sPyNNaker semantics (LIF curr-exp, delays, STDP).

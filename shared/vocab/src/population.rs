//! The populations a spike can belong to.
use serde::{Deserialize, Serialize};

/// Numbered as on the wire (`SpikeBatch::population`, the EIEIO key prefix).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[repr(u32)]
pub enum Population {
    /// Input layer (injector): cue bits, content neurons, PPC searching input. Its
    /// output spikes are the echo of the injections.
    #[serde(rename = "il")]
    Il = 0,
    /// Output layer: cue bits and content neurons.
    #[serde(rename = "ol")]
    Ol = 1,
    /// PPC command outputs (neuron = heading code).
    #[serde(rename = "ppc")]
    PpcOut = 2,
    #[serde(rename = "ca3cue")]
    Ca3Cue = 3,
    #[serde(rename = "ca3cont")]
    Ca3Cont = 4,
}

impl Population {
    pub const ALL: [Population; 5] = [
        Population::Il,
        Population::Ol,
        Population::PpcOut,
        Population::Ca3Cue,
        Population::Ca3Cont,
    ];
    pub fn code(self) -> u32 {
        self as u32
    }
    pub fn from_code(c: u32) -> Option<Population> {
        Population::ALL.get(c as usize).copied()
    }
    /// Short name (spike files, serde).
    pub fn name(self) -> &'static str {
        match self {
            Population::Il => "il",
            Population::Ol => "ol",
            Population::PpcOut => "ppc",
            Population::Ca3Cue => "ca3cue",
            Population::Ca3Cont => "ca3cont",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn codes() {
        for p in Population::ALL {
            assert_eq!(Population::from_code(p.code()), Some(p));
        }
        assert_eq!(Population::from_code(5), None);
        assert_eq!(Population::PpcOut.name(), "ppc");
    }
}

//! Network models built on `snn`: sPyBlocks-style gates, the hippocampal memory
//! (DG–CA3–CA1) and the PPC of SPEC §4, and the combined [`Brain`].
//! (API stub: the public signatures are final, the internals are being filled in.)

#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error("grid {width}x{height}: {why}")]
    Grid { width: u32, height: u32, why: String },
    #[error("network: {0}")]
    Net(String),
}

#[derive(Debug, thiserror::Error)]
pub enum BrainError {
    #[error("inject at tick {tick}: tick is in the past (now = {now})")]
    PastTick { tick: u64, now: u64 },
    #[error("inject: IL neuron {neuron} out of range (IL has {size} neurons)")]
    BadNeuron { neuron: u32, size: u32 },
    #[error("CA3 weight entry {index}: {why}")]
    BadWeight { index: usize, why: String },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Decoder {
    #[default]
    GateLevel,
    Compact,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layout {
    pub width: u32,
    pub height: u32,
    pub cue_bits: u32,
}

impl Layout {
    pub fn new(width: u32, height: u32) -> Result<Layout, BuildError> {
        let n = width as u64 * height as u64;
        if width == 0 || height == 0 || n < 2 || n > (1 << 20) {
            return Err(BuildError::Grid {
                width,
                height,
                why: "need 2 <= W*H <= 2^20".into(),
            });
        }
        let mut b = 0u32;
        while (1u64 << b) < n + 1 {
            b += 1;
        }
        Ok(Layout { width, height, cue_bits: b })
    }
    pub fn positions(&self) -> u32 {
        self.width * self.height
    }
    pub fn il_size(&self) -> u32 {
        self.cue_bits + 9
    }
    pub fn il_cue(&self, bit: u32) -> u32 {
        bit
    }
    pub fn il_content(&self, k: u32) -> u32 {
        self.cue_bits + k
    }
    pub fn il_search(&self) -> u32 {
        self.cue_bits + 8
    }
    pub fn ol_size(&self) -> u32 {
        self.cue_bits + 8
    }
    pub fn cue_neurons(&self, p: u32) -> Vec<u32> {
        (0..self.cue_bits).filter(|b| (p >> b) & 1 == 1).collect()
    }
    pub fn decode_cue(&self, ol_neurons: &[u32]) -> u32 {
        ol_neurons
            .iter()
            .filter(|&&i| i < self.cue_bits)
            .fold(0, |acc, &i| acc | (1 << i))
    }
}

#[derive(Clone, Debug)]
pub struct BrainConfig {
    pub width: u32,
    pub height: u32,
    pub decoder: Decoder,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutPop {
    Il,
    Ol,
    PpcOut,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OutSpike {
    pub tick: u64,
    pub pop: OutPop,
    pub neuron: u32,
}

pub struct Brain {
    layout: Layout,
    now: u64,
}

impl Brain {
    pub fn new(cfg: &BrainConfig) -> Result<Brain, BuildError> {
        Ok(Brain { layout: Layout::new(cfg.width, cfg.height)?, now: 0 })
    }
    pub fn layout(&self) -> &Layout {
        &self.layout
    }
    pub fn now(&self) -> u64 {
        self.now
    }
    pub fn inject(&mut self, tick: u64, il_neuron: u32) -> Result<(), BrainError> {
        if tick < self.now {
            return Err(BrainError::PastTick { tick, now: self.now });
        }
        if il_neuron >= self.layout.il_size() {
            return Err(BrainError::BadNeuron { neuron: il_neuron, size: self.layout.il_size() });
        }
        Ok(())
    }
    pub fn run_until(&mut self, tick: u64, _sink: &mut dyn FnMut(OutSpike)) {
        self.now = self.now.max(tick + 1);
    }
    pub fn ca3_weights(&self) -> Vec<(u32, u32, f64)> {
        let mut v = Vec::new();
        for c in 0..self.layout.positions() {
            for k in 0..8 {
                v.push((c, k, 0.0));
            }
        }
        v
    }
    pub fn set_ca3_weights(&mut self, _w: &[(u32, u32, f64)]) -> Result<(), BrainError> {
        Ok(())
    }
}

/// Host-side memory operations (SPEC §4.2): lists of (tick, il_neuron) to inject.
pub mod ops {
    use super::Layout;
    pub const OP_TICKS: u64 = 30;
    pub fn learn(l: &Layout, t: u64, p: u32, k: u32) -> Vec<(u64, u32)> {
        let mut v = Vec::new();
        for dt in 0..3 {
            for b in l.cue_neurons(p) {
                v.push((t + dt, l.il_cue(b)));
            }
            v.push((t + dt, l.il_content(k)));
        }
        v
    }
    pub fn recall(l: &Layout, t: u64, p: u32) -> Vec<(u64, u32)> {
        l.cue_neurons(p).into_iter().map(|b| (t, l.il_cue(b))).collect()
    }
    pub fn reinforced_learn(l: &Layout, t: u64, p: u32, k: u32) -> (Vec<(u64, u32)>, u64) {
        let mut v = learn(l, t, p, k);
        v.extend(recall(l, t + 3 + OP_TICKS, p));
        (v, t + 3 + 2 * OP_TICKS)
    }
}

//! A [`LinkIo`] over std channels: drive the link from another thread (in-process
//! tools and tests), without a bus.
use crate::link::LinkIo;
use std::sync::mpsc::{channel, Receiver, Sender};

/// What the link reports back.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LinkEvent {
    /// (tick, population code, neurons)
    Spikes(u64, u32, Vec<u32>),
    /// (grant seq, tick reached)
    Reached(u64, u64),
}

pub struct ChannelIo {
    inject: Receiver<(u64, Vec<u32>)>,
    grant: Receiver<(u64, u64)>,
    out: Sender<LinkEvent>,
}

/// The other ends of a [`ChannelIo`].
pub struct ChannelEnds {
    /// (tick, IL neurons) to inject.
    pub inject: Sender<(u64, Vec<u32>)>,
    /// (seq, run-until tick) grants.
    pub grant: Sender<(u64, u64)>,
    pub events: Receiver<LinkEvent>,
}

pub fn channel_io() -> (ChannelIo, ChannelEnds) {
    let (it, ir) = channel();
    let (gt, gr) = channel();
    let (ot, or) = channel();
    (
        ChannelIo {
            inject: ir,
            grant: gr,
            out: ot,
        },
        ChannelEnds {
            inject: it,
            grant: gt,
            events: or,
        },
    )
}

impl LinkIo for ChannelIo {
    fn poll_inject(&mut self) -> Option<(u64, Vec<u32>)> {
        self.inject.try_recv().ok()
    }
    fn poll_grant(&mut self) -> Option<(u64, u64, u32)> {
        self.grant.try_recv().ok().map(|(s, u)| (s, u, 0))
    }
    // A closed receiver means the driving thread is gone; the link's stop flag ends it.
    fn spikes(&mut self, tick: u64, population: u32, neurons: &[u32]) {
        let _ = self
            .out
            .send(LinkEvent::Spikes(tick, population, neurons.to_vec()));
    }
    fn reached(&mut self, seq: u64, tick: u64, _batches: u64, _late: u64) {
        let _ = self.out.send(LinkEvent::Reached(seq, tick));
    }
}

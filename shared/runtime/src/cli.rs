//! Command-line values shared by `hipponav` and the services, defined once so a
//! flag means the same everywhere (docs/architecture.md#service-skeleton). The
//! decoder is `brain::Decoder` itself (its `clap` feature); the board's clock is
//! `board::cli::BoardClock`.
use serde::Deserialize;

/// The run's clock (`--clock`, `{clock}` in manifests, docs/architecture.md#clock-protocol).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// The planner grants time: as fast as possible, deterministic.
    Lockstep,
    /// 1 tick = 1 ms of wall clock, paced by absolute deadlines.
    Realtime,
}

impl Clock {
    pub fn as_str(self) -> &'static str {
        match self {
            Clock::Lockstep => "lockstep",
            Clock::Realtime => "realtime",
        }
    }
}

/// Sensing rules of the controller (`--sensing`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SensingArg {
    /// Simulator sensing (docs/controller.md#navigation-controller step 1): up,
    /// left, down, right skipping behind.
    World,
    /// Physical-robot host rules: right/front/left replies, known obstacles.
    Scan,
}

impl From<SensingArg> for nav::Sensing {
    fn from(s: SensingArg) -> nav::Sensing {
        match s {
            SensingArg::World => nav::Sensing::World,
            SensingArg::Scan => nav::Sensing::Scan,
        }
    }
}

/// Paper-compatible quirks of the original host, or corrected (`--quirks`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum QuirksArg {
    /// Behave like the original host (default).
    Paper,
    /// Initial m = none; d±1 wrapped modulo 4 in scan sensing.
    Corrected,
}

impl From<QuirksArg> for nav::Quirks {
    fn from(q: QuirksArg) -> nav::Quirks {
        match q {
            QuirksArg::Paper => nav::Quirks::Paper,
            QuirksArg::Corrected => nav::Quirks::Corrected,
        }
    }
}

/// Which planner decides the moves (`--planner`, `{planner}` in manifests;
/// docs/wavefront.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PlannerArg {
    /// The paper's controller: neighbour recalls + PPC (default).
    Paper,
    /// The spiking wavefront planner over the memory's known map.
    Wavefront,
}

impl From<PlannerArg> for nav::Planner {
    fn from(p: PlannerArg) -> nav::Planner {
        match p {
            PlannerArg::Paper => nav::Planner::Paper,
            PlannerArg::Wavefront => nav::Planner::Wavefront,
        }
    }
}

/// Host waits for scans and moves (`--timing`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TimingArg {
    /// Scans and moves take no time (the simulated robot).
    #[value(alias = "sim")]
    Simulator,
    /// Physical-robot waits: 3.8 s per scan, 3.2 s per move.
    Physical,
}

impl From<TimingArg> for nav::Timing {
    fn from(t: TimingArg) -> nav::Timing {
        match t {
            TimingArg::Simulator => nav::Timing::simulator(),
            TimingArg::Physical => nav::Timing::physical(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum;

    #[test]
    fn names_are_the_manifest_spellings() {
        for c in [Clock::Lockstep, Clock::Realtime] {
            assert_eq!(c.to_possible_value().unwrap().get_name(), c.as_str());
            assert_eq!(Clock::from_str(c.as_str(), false), Ok(c));
        }
        assert_eq!(TimingArg::from_str("sim", false), Ok(TimingArg::Simulator));
        assert_eq!(
            nav::Timing::from(TimingArg::Physical),
            nav::Timing::physical()
        );
        assert_eq!(nav::Sensing::from(SensingArg::Scan), nav::Sensing::Scan);
    }
}

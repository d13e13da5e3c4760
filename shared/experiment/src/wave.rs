//! The spiking wavefront network (`brain::wavefront`) as the wavefront planner's
//! [`WaveIo`], and loading a learned memory for `--memory` (docs/wavefront.md).
use brain::wavefront::{WaveParams, Wavefront};
use nav::{Config, Controller, NavError, Planner, Task, Wave, WaveIo};
use std::path::Path;

/// A wave network as the planner's [`WaveIo`].
pub struct BrainWave(pub Wavefront);

impl BrainWave {
    pub fn new(width: u32, height: u32) -> Result<BrainWave, NavError> {
        Wavefront::new(width, height, WaveParams::default())
            .map(BrainWave)
            .map_err(|e| NavError::Core(format!("wave network: {e}")))
    }
}

impl WaveIo for BrainWave {
    fn wave(&mut self, goal: u32, open: &[bool]) -> Result<Wave, NavError> {
        let d = self.0.params().delay;
        let r = self
            .0
            .wave(goal, open)
            .map_err(|e| NavError::Core(format!("wave network: {e}")))?;
        Ok(Wave {
            steps: r.first.iter().map(|f| f.map(|t| t / d)).collect(),
            ticks: r.ticks,
        })
    }
}

/// A controller for `task`, with its wave network when `cfg` asks for the
/// wavefront planner.
pub fn controller(task: Task, cfg: Config) -> Result<Controller, NavError> {
    attach(Controller::new(task, cfg), task)
}

/// Give `ctl` a fresh wave network if its configuration uses the wavefront planner
/// (a resumed controller too: the network keeps no state between plans).
pub fn attach(ctl: Controller, task: Task) -> Result<Controller, NavError> {
    if ctl.config().planner == Planner::Wavefront {
        Ok(ctl.with_wave(Box::new(BrainWave::new(task.width, task.height)?)))
    } else {
        Ok(ctl)
    }
}

/// Load a learned memory (a `final_w.txt`: `[[cue, content, w], ...]`) for a
/// `width`×`height` world. A memory of another grid size is an error naming the file
/// and both sizes.
pub fn load_memory(path: &Path, width: u32, height: u32) -> Result<Vec<(u32, u32, f64)>, String> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{file}: {e}"))?;
    let w = nav::output::parse_weights(&text, &file).map_err(|e| e.to_string())?;
    check_memory(&file, &w, width, height)?;
    Ok(w)
}

/// Check that weights `w` (from `file`) are a whole memory of a `width`×`height` grid.
pub fn check_memory(
    file: &str,
    w: &[(u32, u32, f64)],
    width: u32,
    height: u32,
) -> Result<(), String> {
    let n = width * height;
    let cues = w.iter().map(|x| x.0 + 1).max().unwrap_or(0);
    if cues != n || w.len() != 8 * n as usize {
        return Err(format!(
            "{file}: the memory holds {} weights for {cues} positions; the {width}×{height} world needs {} ({n} positions × 8 states): it was learned on another grid size",
            w.len(),
            8 * n
        ));
    }
    if let Some((i, &(c, k, x))) = w
        .iter()
        .enumerate()
        .find(|(_, x)| x.1 >= 8 || !(0.0..=6.0).contains(&x.2))
    {
        return Err(format!(
            "{file}: entry {i} [{c}, {k}, {x}]: expected a content index 0..8 and a weight in [0, 6]"
        ));
    }
    Ok(())
}

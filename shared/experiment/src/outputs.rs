//! The one writer of a run's output directory, for `hipponav run` (in process) and
//! the map-store service (multi-process): the reference-format text files and
//! summary.json ([`nav::output::write_run`]) plus the PNG figures ([`viz::run_figures`]).
//! Callers differ only in where the data comes from and in the extra summary fields.
use nav::{Population, Spike, Summary};
use std::path::Path;
use vocab::World;

/// Everything a run leaves behind.
pub struct RunRecord<'a> {
    pub world: &'a World,
    pub final_map: &'a [u8],
    pub weights: &'a [(u32, u32, f64)],
    /// Recorded spikes; `None`: not recorded (the spike files are written empty and
    /// not listed, and no rasters are drawn).
    pub spikes: Option<&'a [Spike]>,
    pub summary: &'a Summary,
    /// Every cell the robot stood on, in order (1-based positions), start included.
    pub trajectory: &'a [u32],
    /// Start tick of the first neighbour recall (spike_raster_iter1.png; None: not drawn).
    pub iter1_window: Option<u64>,
    /// Fields merged into summary.json beside the summary (world, options, checks).
    pub extra: serde_json::Value,
}

/// Write the run into `dir`; returns the names of the files written. A figure that
/// cannot be rendered or written is logged and skipped: the pictures are a
/// convenience, the text files are the result.
pub fn write(dir: &Path, r: &RunRecord) -> Result<Vec<String>, nav::NavError> {
    let w = r.world;
    let cue_bits = vocab::layout::cue_bits(w.positions());
    let spikes = r.spikes.unwrap_or(&[]);
    let mut files = nav::output::write_run(
        dir,
        &nav::output::RunOutputs {
            width: w.width,
            height: w.height,
            cue_bits,
            initial_map: &w.initial_map(),
            final_map: r.final_map,
            weights: r.weights,
            spikes,
            summary: r.summary,
            extra: r.extra.clone(),
        },
    )?;
    if r.spikes.is_none() {
        files.retain(|f| !f.contains("spikes"));
    }
    let (ol, ppc) = (
        nav::spikes_of(spikes, Population::Ol),
        nav::spikes_of(spikes, Population::PpcOut),
    );
    let figs = viz::run_figures(&viz::RunPicture {
        name: &w.name,
        width: w.width,
        height: w.height,
        final_map: r.final_map,
        trajectory: r.trajectory,
        start: w.pos(w.start),
        goal: w.pos(w.goal),
        goal_reached: r.summary.goal_reached,
        iterations: r.summary.iterations,
        cue_bits,
        spikes: r.spikes.is_some().then_some((&ol[..], &ppc[..])),
        end_tick: r.summary.ticks,
        iter1_window: r.iter1_window,
    });
    match figs {
        Ok(figs) => {
            for (name, png) in figs {
                match std::fs::write(dir.join(name), png) {
                    Ok(()) => files.push(name.into()),
                    Err(e) => tracing::warn!(error = %e, "{name} not written"),
                }
            }
        }
        Err(e) => tracing::warn!(error = %e, "figures not rendered"),
    }
    Ok(files)
}

/// Spike counts per recorded population, for summary.json.
pub fn spike_counts(spikes: &[Spike]) -> serde_json::Value {
    let n = |p: Population| spikes.iter().filter(|s| s.pop == p).count();
    serde_json::json!({
        "il": n(Population::Il),
        "ol": n(Population::Ol),
        "ppc": n(Population::PpcOut),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_text_files_summary_and_figures() {
        let w = World::parse("grid = \"\"\"\nS.\n.G\n\"\"\"", "t", "t").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let summary = Summary {
            goal_reached: true,
            unachievable: false,
            reason: None,
            iterations: 2,
            path: vec![1, 2, 4],
            ticks: 500,
            wall_s: 0.0,
            final_cell: 4,
            counts: Default::default(),
        };
        let spikes = [Spike {
            tick: 7,
            pop: Population::Ol,
            neuron: 1,
        }];
        let rec = RunRecord {
            world: &w,
            final_map: &[5, 2, 0, 6],
            weights: &[(0, 1, 0.5)],
            spikes: Some(&spikes),
            summary: &summary,
            trajectory: &[1, 2, 4],
            iter1_window: None,
            extra: serde_json::json!({ "world": "t", "spike_counts": spike_counts(&spikes) }),
        };
        let files = write(dir.path(), &rec).unwrap();
        for f in [
            "final_map.txt",
            "final_w.txt",
            "out_mem_spikes.txt",
            "summary.json",
            "final_map.png",
            "spike_raster.png",
        ] {
            assert!(files.iter().any(|g| g == f), "{f} not in {files:?}");
            assert!(dir.path().join(f).exists(), "{f}");
        }
        assert_eq!(
            std::fs::read_to_string(dir.path().join("final_map.txt")).unwrap(),
            "[[5, 2], [0, 6]]"
        );
        let js: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join("summary.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(js["spike_counts"]["ol"], 1);
        assert_eq!(js["iterations"], 2);

        // Not recorded: spike files not listed, no raster.
        let dir2 = tempfile::tempdir().unwrap();
        let files = write(
            dir2.path(),
            &RunRecord {
                spikes: None,
                ..rec
            },
        )
        .unwrap();
        assert!(!files.iter().any(|f| f.contains("spikes")), "{files:?}");
        assert!(!dir2.path().join("spike_raster.png").exists());
    }
}

//! `hipponav bench ...`: benchmarks that print (and optionally write) a table.
//! Never timed asserts in tests: the figures come from here.
use clap::Subcommand;

mod bus;
mod copies;
mod core;
mod crash;
mod floor;
mod run;
mod trace;
mod wave;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    which: Which,
}

#[derive(Subcommand)]
enum Which {
    /// Spiking core speed (memory + PPC under a navigation-like schedule) vs Brian2.
    Core(core::Args),
    /// iceoryx2 and Zenoh publish→receive latency between processes.
    Bus(bus::Args),
    /// Whole-experiment wall time, in-process and multi-process.
    Run(run::Args),
    /// Crash consistency: restart cost per process, checkpoint size / write time,
    /// lockstep wall time with checkpoints on vs off.
    Crash(crash::CrashArgs),
    /// Real-time pacing: tick lateness, late injections, drift (idle and loaded), and
    /// repeated runs against the reference maps.
    Realtime(crash::RealtimeArgs),
    /// The spiking wavefront planner's cost per plan (ticks, wall time) on 16×16,
    /// 64×64, 256×256.
    Wave(wave::Args),
    /// Where a launch's hand-overs go: every message's send → receive latency per
    /// topic, by what the receiver was doing (asleep, waiting, busy) and CPU.
    Trace(trace::Args),
}

/// `hipponav launch MANIFEST --out OUT` as a benchmark runs it: the Zenoh bridge
/// off, its own bus domain `prefix` (removed afterwards), logs at warn and no
/// output; `more` adds arguments or environment. Fails if the launch did; returns
/// how long the command took.
fn quiet_launch(
    manifest: &std::path::Path,
    out: &std::path::Path,
    prefix: &str,
    more: impl FnOnce(&mut std::process::Command),
) -> anyhow::Result<std::time::Duration> {
    use anyhow::Context;
    let exe = std::env::current_exe().context("locating the hipponav executable")?;
    let mut cmd = std::process::Command::new(&exe);
    cmd.arg("launch")
        .arg(manifest)
        .arg("--out")
        .arg(out)
        .args(["--set", "process.zenoh-bridge.disabled=true"])
        .env("HIPPONAV_BUS_PREFIX", prefix)
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    more(&mut cmd);
    let t0 = std::time::Instant::now();
    let st = cmd
        .status()
        .with_context(|| format!("running {} launch {}", exe.display(), manifest.display()))?;
    let took = t0.elapsed();
    let _ = ::bus::remove_domain(prefix);
    anyhow::ensure!(
        st.success(),
        "launch {} failed ({st}); run it by hand to see why",
        manifest.display()
    );
    Ok(took)
}

/// A JSON file a run wrote; errors name the file and whether reading or parsing failed.
fn read_json(p: &std::path::Path) -> anyhow::Result<serde_json::Value> {
    use anyhow::Context;
    let t = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    serde_json::from_str(&t).with_context(|| format!("parsing {}", p.display()))
}

pub fn main(args: Args) -> anyhow::Result<()> {
    match args.which {
        Which::Core(a) => core::main(a),
        Which::Bus(a) => bus::main(a),
        Which::Run(a) => run::main(a),
        Which::Crash(a) => crash::crash(a),
        Which::Realtime(a) => crash::realtime(a),
        Which::Wave(a) => wave::main(a),
        Which::Trace(a) => trace::main(a),
    }
}

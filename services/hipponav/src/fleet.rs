//! `hipponav fleet` and `hipponav merge` (docs/fleet.md): several robots in one
//! world, each a full `hipponav launch` of its own processes (spiking-core,
//! robot-sim, map-store, global-planner, zenoh-bridge) starting from its own cell,
//! then the merge of their memories into one joint spiking memory.
use anyhow::{bail, Context};
use experiment::fleet::{check_own_sweep, known, load_run, merge, Joint, RobotMemory};
use nav::World;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

#[derive(clap::Args, Debug)]
#[command(after_help = "Examples:
  hipponav fleet launch/fleet-16x16.toml --out /tmp/fleet
  hipponav fleet launch/fleet-16x16.toml --robots r1,r2,r3,r4 --domains separate --out /tmp/fleet4

Writes <out>/<robot>/ (each robot's launch: logs, final_map.txt, final_w.txt, ...)
and <out>/joint/ (the merge, as `hipponav merge`). Exit code 0 when every robot ran
(reached or unachievable) and the merge succeeded, 1 otherwise, 78 bad input.")]
pub struct Args {
    /// The fleet manifest (TOML; launch/fleet-16x16.toml).
    pub file: PathBuf,
    /// Robots to run (comma-separated ids; default: the manifest's `robots`).
    #[arg(long, value_delimiter = ',')]
    pub robots: Vec<String>,
    /// World file (default: the manifest's `world`).
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// `shared`: one iceoryx2 namespace, the robots' topics apart by robot id; the
    /// merge reads each robot's output directory. `separate`: one namespace per
    /// robot, joined only through Zenoh: every robot's zenoh-bridge connects to
    /// this process, and the merge uses the weights that arrived over Zenoh.
    #[arg(long, value_enum)]
    pub domains: Option<Domains>,
    /// Output directory (default: the manifest's `out`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Port of this process's Zenoh endpoint on 127.0.0.1 (`separate`); robot k's
    /// bridge listens on PORT + k.
    #[arg(long)]
    pub zenoh_port: Option<u16>,
    /// Also pass `--set KEY=VALUE` to every robot's launch (after the manifest's
    /// `set`), e.g. `--set sim_move_delay_ms=20`. Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Print the result only.
    #[arg(short, long)]
    pub quiet: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Domains {
    Shared,
    Separate,
}

/// The fleet manifest: which world, which robots, what each robot runs.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FleetFile {
    /// World file, relative to the manifest.
    world: PathBuf,
    /// Robot ids; each needs a start in the world (r1: `S`, others: `[starts]`).
    robots: Vec<String>,
    /// The launch manifest every robot runs, relative to the manifest.
    robot_manifest: PathBuf,
    out: Option<PathBuf>,
    domains: Option<Domains>,
    zenoh_port: Option<u16>,
    /// Extra `--set KEY=VALUE` for every robot's launch.
    #[serde(default)]
    set: Vec<String>,
}

#[derive(clap::Args, Debug)]
#[command(after_help = "Example:
  hipponav merge /tmp/fleet/r1 /tmp/fleet/r2 --out /tmp/joint

Each RUN_DIR needs final_map.txt and final_w.txt (hipponav run, a launch, a merge).
Writes <out>/final_map.txt, final_w.txt (the joint memory, so it can be merged
again), final_map.png, merge.json, and robots/<name>/final_map.{txt,png}.")]
pub struct MergeArgs {
    /// Run directories of the robots.
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// World file, for the start and goal marks of the figures (optional).
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// DG decoder of the memory the runs used.
    #[arg(long, value_enum, default_value = "gate")]
    pub decoder: brain::Decoder,
}

/// Tag of a fleet's bus domain ([`bus::fresh_prefix`]).
pub(crate) const DOMAIN_TAG: &str = "fleet";

/// The name of a run directory in outputs: its last component.
fn dir_name(p: &Path) -> String {
    p.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

pub fn merge_main(a: MergeArgs) -> anyhow::Result<i32> {
    let mut robots = Vec::new();
    let mut names = std::collections::HashSet::new();
    for d in &a.runs {
        let mut name = dir_name(d);
        while !names.insert(name.clone()) {
            name.push('\'');
        }
        let r = load_run(d, &d.display().to_string())
            .map_err(|e| runtime::exit::permanent(anyhow::anyhow!(e)))?;
        check_own_sweep(&r, a.decoder).map_err(|e| runtime::exit::permanent(anyhow::anyhow!(e)))?;
        robots.push(RobotMemory { name, ..r });
    }
    let world = a
        .world
        .as_ref()
        .map(|p| World::load(p).map_err(runtime::exit::permanent))
        .transpose()?;
    let joint =
        merge(&robots, a.decoder).map_err(|e| runtime::exit::permanent(anyhow::anyhow!(e)))?;
    let files = write_joint(&a.out, world.as_ref(), &robots, &joint)?;
    println!("{}", coverage_table(&robots, &joint));
    println!("outputs in {}: {}", a.out.display(), files.join(" "));
    Ok(0)
}

/// Per robot and joint: known cells and their share of the grid.
pub fn coverage_table(robots: &[RobotMemory], j: &Joint) -> String {
    let n = (j.width * j.height) as f64;
    let mut s = format!("{:<10} {:>11} {:>9}\n", "memory", "known cells", "coverage");
    for r in robots {
        let k = known(&r.map);
        s.push_str(&format!(
            "{:<10} {:>11} {:>8.1}%\n",
            r.name,
            k,
            100.0 * k as f64 / n
        ));
    }
    let k = known(&j.map);
    s.push_str(&format!(
        "{:<10} {:>11} {:>8.1}%  ({} conflicting cells, resolved by the sweep rule)",
        "joint",
        k,
        100.0 * k as f64 / n,
        j.conflicts.len()
    ));
    s
}

fn map_figure(
    map: &[u8],
    w: u32,
    h: u32,
    world: Option<&World>,
    title: &str,
) -> anyhow::Result<Vec<u8>> {
    // Without a world, mark the first start / goal cells of the map itself.
    let find = |s: u8| map.iter().position(|&x| x == s).map(|i| i as u32 + 1);
    let (start, goal) = match world {
        Some(wd) => (wd.pos(wd.start), wd.pos(wd.goal)),
        None => (find(1).unwrap_or(1), find(2).unwrap_or(w * h)),
    };
    Ok(viz::map_png(map, w, h, &[], start, goal, title)?)
}

/// The merge's outputs; returns the files written (relative to `out`).
pub fn write_joint(
    out: &Path,
    world: Option<&World>,
    robots: &[RobotMemory],
    j: &Joint,
) -> anyhow::Result<Vec<String>> {
    let rdir = out.join("robots");
    std::fs::create_dir_all(&rdir).with_context(|| format!("creating {}", rdir.display()))?;
    let mut files = Vec::new();
    let mut put = |rel: String, bytes: &[u8]| -> anyhow::Result<()> {
        let p = out.join(&rel);
        if let Some(d) = p.parent() {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        std::fs::write(&p, bytes).with_context(|| format!("writing {}", p.display()))?;
        files.push(rel);
        Ok(())
    };
    let (w, h) = (j.width, j.height);
    put(
        "final_map.txt".into(),
        nav::output::format_map(&j.map, w, h).as_bytes(),
    )?;
    put(
        "final_w.txt".into(),
        nav::output::format_weights(&j.weights).as_bytes(),
    )?;
    let names: Vec<&str> = robots.iter().map(|r| r.name.as_str()).collect();
    put(
        "final_map.png".into(),
        &map_figure(
            &j.map,
            w,
            h,
            world,
            &format!("joint memory of {}", names.join(", ")),
        )?,
    )?;
    for r in robots {
        let safe = r.name.replace(['/', '\\'], "_");
        put(
            format!("robots/{safe}/final_map.txt"),
            nav::output::format_map(&r.map, w, h).as_bytes(),
        )?;
        put(
            format!("robots/{safe}/final_map.png"),
            &map_figure(&r.map, w, h, world, &format!("{} alone", r.name))?,
        )?;
    }
    let n = (w * h) as f64;
    let js = serde_json::json!({
        "width": w,
        "height": h,
        "rule": "joint weights = element-wise max of the robots' CA3 weights; a cell reads as the highest state any robot stored, free (5) yielding to step (3) / crossroad (4) (docs/fleet.md)",
        "joint_sweep_equals_merged_map": j.swept == j.map,
        "joint": { "known_cells": known(&j.map), "coverage": known(&j.map) as f64 / n },
        "robots": robots.iter().map(|r| serde_json::json!({
            "name": r.name, "known_cells": known(&r.map), "coverage": known(&r.map) as f64 / n,
        })).collect::<Vec<_>>(),
        "conflicts": j.conflicts.iter().map(|c| {
            let cell = ((c.position - 1) % w, (c.position - 1) / w);
            serde_json::json!({
                "position": c.position, "cell": [cell.0, cell.1],
                "states": c.states.iter().map(|(n, s)| (n.clone(), serde_json::json!(s))).collect::<serde_json::Map<_, _>>(),
                "joint": c.joint,
            })
        }).collect::<Vec<_>>(),
    });
    put(
        "merge.json".into(),
        serde_json::to_string_pretty(&js)?.as_bytes(),
    )?;
    Ok(files)
}

/// Weight snapshots that arrived over Zenoh, per robot, per snapshot id: the
/// chunks by offset.
#[derive(Default)]
struct Snapshots {
    by_robot: BTreeMap<String, BTreeMap<u64, Assembly>>,
    bad: Vec<String>,
}

struct Assembly {
    cues: u32,
    contents: u32,
    chunks: u32,
    parts: BTreeMap<u32, Vec<f32>>,
}

impl Snapshots {
    fn add(&mut self, robot: &str, c: &protocol::WeightChunk) {
        let a = self
            .by_robot
            .entry(robot.to_string())
            .or_default()
            .entry(c.snapshot)
            .or_insert_with(|| Assembly {
                cues: c.cues,
                contents: c.contents,
                chunks: c.chunks,
                parts: BTreeMap::new(),
            });
        a.parts.insert(c.offset, c.weights.as_slice().to_vec());
    }

    /// The robot's latest snapshot as final_w.txt triples; an error if it is
    /// incomplete (an older complete one would be a wrong result).
    fn latest(&self, robot: &str) -> Result<Vec<(u32, u32, f64)>, String> {
        let (id, a) = self
            .by_robot
            .get(robot)
            .and_then(|m| m.iter().next_back())
            .ok_or_else(|| format!("{robot}: no weight snapshot arrived over Zenoh"))?;
        if a.parts.len() != a.chunks as usize {
            return Err(format!(
                "{robot}: the last weight snapshot (tick {id}) arrived incomplete over Zenoh: {} of {} chunks",
                a.parts.len(),
                a.chunks
            ));
        }
        let mut flat = Vec::new();
        for (&off, v) in &a.parts {
            if off as usize != flat.len() {
                return Err(format!(
                    "{robot}: snapshot {id}: chunk at offset {off}, expected {}",
                    flat.len()
                ));
            }
            flat.extend_from_slice(v);
        }
        if flat.len() != (a.cues * a.contents) as usize {
            return Err(format!(
                "{robot}: snapshot {id}: {} weights, expected {}×{}",
                flat.len(),
                a.cues,
                a.contents
            ));
        }
        let w = flat
            .iter()
            .enumerate()
            .map(|(i, &x)| ((i as u32) / a.contents, (i as u32) % a.contents, x as f64))
            .collect();
        Ok(w)
    }
}

/// The base station of `--domains separate`: a Zenoh peer on 127.0.0.1:`port` that
/// collects every robot's weight snapshots (`hipponav/<robot>/core/weights`).
struct Station {
    _session: bus::zenoh::Session,
    _sub: bus::zenoh::api::pubsub::Subscriber<()>,
    snaps: Arc<Mutex<Snapshots>>,
}

impl Station {
    fn open(port: u16) -> anyhow::Result<Station> {
        use bus::zenoh::Wait;
        let cfg = bus::zenoh::ZenohConfig {
            listen: vec![format!("tcp/127.0.0.1:{port}")],
            ..Default::default()
        };
        let session = cfg.open().context("opening the fleet's Zenoh endpoint")?;
        let snaps = Arc::new(Mutex::new(Snapshots::default()));
        let s2 = snaps.clone();
        let sub = session
            .declare_subscriber("hipponav/*/core/weights")
            .callback(move |sample| {
                let key = sample.key_expr().as_str().to_string();
                let robot = key.split('/').nth(1).unwrap_or("").to_string();
                let mut s = s2.lock().unwrap_or_else(|e| e.into_inner());
                match bus::zenoh::decode::<protocol::WeightChunk>(
                    "core/weights",
                    &sample.payload().to_bytes(),
                ) {
                    Ok(c) => s.add(&robot, &c),
                    Err(e) => s.bad.push(format!("{key}: {e}")),
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("subscribing to hipponav/*/core/weights: {e}"))?;
        Ok(Station {
            _session: session,
            _sub: sub,
            snaps,
        })
    }
}

pub fn main(a: Args) -> anyhow::Result<i32> {
    crate::console::set_level(a.quiet, 0);
    let perm = |e: anyhow::Error| runtime::exit::permanent(e);
    let text = std::fs::read_to_string(&a.file)
        .with_context(|| format!("reading {}", a.file.display()))
        .map_err(perm)?;
    let ff: FleetFile = toml::from_str(&text)
        .map_err(|e| anyhow::anyhow!("{}: {}", a.file.display(), e.to_string().trim_end()))
        .map_err(perm)?;
    let base = a.file.parent().unwrap_or(Path::new(".")).to_path_buf();
    let world_path = a.world.clone().unwrap_or_else(|| base.join(&ff.world));
    let robot_manifest = base.join(&ff.robot_manifest);
    let robots = if a.robots.is_empty() {
        ff.robots.clone()
    } else {
        a.robots.clone()
    };
    if robots.is_empty() {
        return Err(perm(anyhow::anyhow!(
            "{}: field `robots`: no robots",
            a.file.display()
        )));
    }
    for (i, r) in robots.iter().enumerate() {
        vocab::validate_robot_id(r).map_err(|e| perm(anyhow::anyhow!("robots[{i}]: {e}")))?;
        if robots[..i].contains(r) {
            return Err(perm(anyhow::anyhow!(
                "robots[{i}]: robot {r} is listed twice"
            )));
        }
    }
    let domains = a.domains.or(ff.domains).unwrap_or(Domains::Shared);
    let out = a
        .out
        .clone()
        .or(ff.out.map(|o| base.join(o)))
        .context("no --out and no `out` in the manifest")
        .map_err(perm)?;
    let zport = a.zenoh_port.or(ff.zenoh_port).unwrap_or(17600);
    let world = World::load(&world_path).map_err(runtime::exit::permanent)?;
    // Every robot's own world: its start on S (pre-flight: a robot without a start
    // fails here, before anything runs).
    let mut per_robot = Vec::new();
    for r in &robots {
        let w = world
            .for_robot(r)
            .map_err(|e| perm(anyhow::anyhow!("{}: {e}", world_path.display())))?;
        per_robot.push(w);
    }
    std::fs::create_dir_all(&out)
        .with_context(|| format!("creating {}", out.display()))
        .map_err(perm)?;
    let exe = std::env::current_exe().context("finding the hipponav binary")?;
    let station = match domains {
        Domains::Separate => Some(Station::open(zport)?),
        Domains::Shared => None,
    };
    let prefix = bus::fresh_prefix(DOMAIN_TAG);
    say!(
        "hipponav fleet {}: {} robots ({}) on {} {}×{}, {} bus domains, out {}",
        a.file.display(),
        robots.len(),
        robots.join(", "),
        world.name,
        world.width,
        world.height,
        match domains {
            Domains::Shared => "one shared",
            Domains::Separate => "separate (joined through Zenoh)",
        },
        out.display()
    );
    let t0 = std::time::Instant::now();
    let mut children = Vec::new();
    for (k, (r, w)) in robots.iter().zip(&per_robot).enumerate() {
        let rdir = out.join(r);
        std::fs::create_dir_all(&rdir).with_context(|| format!("creating {}", rdir.display()))?;
        let wfile = rdir.join("world.toml");
        std::fs::write(&wfile, w.to_toml())
            .with_context(|| format!("writing {}", wfile.display()))?;
        let mut cmd = std::process::Command::new(&exe);
        cmd.arg("launch").arg(&robot_manifest).arg("-q");
        cmd.arg("--out").arg(&rdir);
        let mut sets = vec![
            format!("robot_id={r}"),
            format!("world={}", wfile.display()),
            format!("zenoh.listen=tcp/127.0.0.1:{}", zport as u32 + 1 + k as u32),
        ];
        match domains {
            Domains::Shared => {
                cmd.arg("--bus-prefix").arg(&prefix);
            }
            Domains::Separate => {
                cmd.arg("--bus-prefix").arg(format!("{prefix}{r}"));
                sets.push(format!("zenoh.connect=tcp/127.0.0.1:{zport}"));
            }
        }
        sets.extend(ff.set.iter().cloned());
        sets.extend(a.set.iter().cloned());
        for s in sets {
            cmd.arg("--set").arg(s);
        }
        cmd.env_remove("HIPPONAV_BUS_PREFIX");
        // A robot's launch ends with the fleet (killed or crashed), as the
        // launcher's own children end with it.
        unsafe {
            use std::os::unix::process::CommandExt;
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        cmd.stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped());
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {}", exe.display()))?;
        children.push((r.clone(), child));
    }
    let mut failed = Vec::new();
    let mut outcomes = serde_json::Map::new();
    for (r, child) in children {
        let o = child
            .wait_with_output()
            .with_context(|| format!("waiting for robot {r}"))?;
        let text = String::from_utf8_lossy(&o.stdout).trim().to_string();
        let code = o.status.code().unwrap_or(1);
        let outcome = match code {
            0 => "reached",
            runtime::exit::UNACHIEVABLE => "unachievable",
            _ => "failed",
        };
        outcomes.insert(
            r.clone(),
            serde_json::json!({ "outcome": outcome, "exit": code, "line": text }),
        );
        say!(
            "{r}: {}",
            if text.is_empty() {
                format!("exit {code}")
            } else {
                text.clone()
            }
        );
        if code != 0 && code != runtime::exit::UNACHIEVABLE {
            let err = String::from_utf8_lossy(&o.stderr).trim().to_string();
            failed.push(format!("{r}: exit {code}: {text} {err}"));
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    // Every robot's launch has ended: remove the fleet's domains (`prefix`, or
    // `prefix<robot>` each), as a launch does with its own.
    if let Err(e) = bus::remove_domain(&prefix) {
        tracing::debug!(%prefix, "removing the bus domains: {e}");
    }
    if !failed.is_empty() {
        bail!(
            "robots failed (outputs in {}): {}",
            out.display(),
            failed.join("; ")
        );
    }
    let decoder = brain::Decoder::GateLevel;
    let mut mems = Vec::new();
    match &station {
        None => {
            for r in &robots {
                let m = load_run(&out.join(r), r).map_err(|e| anyhow::anyhow!(e))?;
                mems.push(m);
            }
        }
        Some(st) => {
            // The last chunks may still be on the wire when the launches return.
            let deadline = std::time::Instant::now() + Duration::from_secs(5);
            loop {
                let s = st.snaps.lock().unwrap_or_else(|e| e.into_inner());
                let ready = robots.iter().all(|r| s.latest(r).is_ok());
                if ready || std::time::Instant::now() > deadline {
                    break;
                }
                drop(s);
                std::thread::sleep(Duration::from_millis(50));
            }
            let s = st.snaps.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(b) = s.bad.first() {
                bail!("a weight chunk from Zenoh did not decode: {b}");
            }
            for r in &robots {
                let weights = s.latest(r).map_err(|e| anyhow::anyhow!(e))?;
                let (map, _) =
                    experiment::core::sweep(world.width, world.height, decoder, &weights).map_err(
                        |e| anyhow::anyhow!("{r}: sweeping the weights from Zenoh: {e}"),
                    )?;
                mems.push(RobotMemory {
                    name: r.clone(),
                    width: world.width,
                    height: world.height,
                    map,
                    weights,
                });
            }
        }
    }
    let joint = merge(&mems, decoder).map_err(|e| anyhow::anyhow!(e))?;
    let jdir = out.join("joint");
    let files = write_joint(&jdir, Some(&world), &mems, &joint)?;
    let fleet = serde_json::json!({
        "world": world.name,
        "width": world.width,
        "height": world.height,
        "robots": robots,
        "domains": format!("{domains:?}").to_lowercase(),
        "wall_s": wall,
        "outcomes": outcomes,
        "joint_known_cells": known(&joint.map),
        "coverage": known(&joint.map) as f64 / (world.width * world.height) as f64,
        "robot_known_cells": mems.iter().map(|m| (m.name.clone(), serde_json::json!(known(&m.map)))).collect::<serde_json::Map<_, _>>(),
    });
    std::fs::write(
        out.join("fleet.json"),
        serde_json::to_string_pretty(&fleet)?,
    )?;
    say!("{}", coverage_table(&mems, &joint));
    say!("joint memory in {}: {}", jdir.display(), files.join(" "));
    crate::console::result(&format!(
        "{} robots explored {} of {} cells ({:.1}%) in {wall:.1} s",
        robots.len(),
        known(&joint.map),
        world.width * world.height,
        100.0 * known(&joint.map) as f64 / (world.width * world.height) as f64
    ));
    Ok(0)
}

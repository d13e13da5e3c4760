//! MCAP recordings (docs/recording.md): `hipponav record info FILE`, and the
//! launcher's side of `--record` (enable the manifest's `recorder` process, hand it
//! the resolved manifest and the command line as metadata).
use anyhow::Context;
use record::{meta, Recording};
use runtime::manifest::{Manifest, Plan};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    which: Which,
}

#[derive(clap::Subcommand)]
enum Which {
    /// Topics, message counts, schemas, time span, size and metadata of a recording.
    #[command(after_help = "Example:
  hipponav launch launch/sim-6x6.toml --record /tmp/six.mcap && hipponav record info /tmp/six.mcap")]
    Info {
        /// The MCAP file.
        file: PathBuf,
        /// Also print the metadata values in full (the world, the resolved manifest).
        #[arg(long)]
        full: bool,
        /// Print the counts as JSON (for scripts and tests).
        #[arg(long)]
        json: bool,
    },
}

pub fn main(a: Args) -> anyhow::Result<()> {
    let Which::Info { file, full, json } = a.which;
    let r = Recording::open(&file).map_err(runtime::exit::permanent)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&info_json(&r))?);
        return Ok(());
    }
    print_info(&r, full);
    Ok(())
}

/// What a recording shows of restarts: the ticks of the rewinds (RESTORE
/// grants), the robot Resets, and per service that had more than one process,
/// how many processes (pids on `status`).
struct Restarts {
    rewinds: Vec<u64>,
    resets: usize,
    processes: BTreeMap<String, usize>,
}

fn restarts(r: &Recording) -> Restarts {
    let rewinds = crate::replay_run::restores(r)
        .unwrap_or_default()
        .into_iter()
        .map(|x| x.tick)
        .collect();
    let resets = r
        .decode::<protocol::RobotCmd>("robot/cmd")
        .unwrap_or_default()
        .iter()
        .filter(|c| c.kind == protocol::CmdKind::Reset.code())
        .map(|c| c.seq)
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    let mut pids: BTreeMap<String, std::collections::BTreeSet<u32>> = BTreeMap::new();
    for st in r.decode::<protocol::Status>("status").unwrap_or_default() {
        pids.entry(st.service.as_str().into_owned())
            .or_default()
            .insert(st.pid);
    }
    Restarts {
        rewinds,
        resets,
        processes: pids
            .into_iter()
            .filter(|(_, p)| p.len() > 1)
            .map(|(n, p)| (n, p.len()))
            .collect(),
    }
}

fn info_json(r: &Recording) -> serde_json::Value {
    let counts = r.counts();
    let rs = restarts(r);
    let topics: serde_json::Map<String, serde_json::Value> = r
        .channels
        .values()
        .map(|c| {
            (
                c.topic.clone(),
                serde_json::json!({
                    "messages": counts.get(&c.id).copied().unwrap_or(0),
                    "schema": r.schemas.get(&c.schema_id).map(|s| s.name.clone()),
                }),
            )
        })
        .collect();
    let span = r.span();
    serde_json::json!({
        "file": r.path,
        "size": r.size,
        "messages": r.messages.len(),
        "payload_bytes": r.messages.iter().map(|m| m.data.len()).sum::<usize>(),
        "chunks": r.chunks,
        "complete": r.complete,
        "truncated_at": r.truncated.as_ref().map(|t| t.0),
        "start_ns": span.map(|s| s.0),
        "end_ns": span.map(|s| s.1),
        "topics": topics,
        "attachments": r.attachments.keys().cloned().collect::<Vec<_>>(),
        "rewinds": rs.rewinds,
        "robot_resets": rs.resets,
        "restarted": rs.processes,
        "metadata": r.metadata.iter().map(|(n, m)| (n.clone(), m.keys().cloned().collect::<Vec<_>>())).collect::<BTreeMap<_,_>>(),
    })
}

fn print_info(r: &Recording, full: bool) {
    println!("file     : {}", r.path);
    println!(
        "size     : {} bytes in {} chunks (LZ4){}",
        r.size,
        r.chunks,
        if r.complete { "" } else { ", NOT finished" }
    );
    if let Some((off, why)) = &r.truncated {
        println!("truncated: at byte {off}: {why} (everything before is readable)");
    }
    println!("profile  : {} ({})", r.profile, r.library);
    if let Some((a, b)) = r.span() {
        let t = |ns: u64| {
            let s = ns / 1_000_000_000;
            format!("{s}.{:09} s", ns % 1_000_000_000)
        };
        println!(
            "span     : {} .. {} ({:.3} s wall)",
            t(a),
            t(b),
            (b - a) as f64 / 1e9
        );
    }
    let ticks = biological_ticks(r);
    if let Some(t) = ticks {
        println!(
            "simulated: {t} ticks ({:.1} s biological), {:.0} bytes per biological second",
            t as f64 / 1000.0,
            r.size as f64 / (t.max(1) as f64 / 1000.0)
        );
    }
    let payload: usize = r.messages.iter().map(|m| m.data.len()).sum();
    println!(
        "messages : {} ({payload} bytes of JSON payload before compression)",
        r.messages.len()
    );
    let rs = restarts(r);
    if !rs.processes.is_empty() || !rs.rewinds.is_empty() || rs.resets > 0 {
        let procs: Vec<String> = rs
            .processes
            .iter()
            .map(|(n, k)| format!("{n} ({k} processes)"))
            .collect();
        println!(
            "restarts : {}; {} rewind(s){}, {} robot Reset(s); a replay follows the run's last timeline",
            if procs.is_empty() { "none seen on status".to_string() } else { procs.join(", ") },
            rs.rewinds.len(),
            if rs.rewinds.is_empty() {
                String::new()
            } else {
                format!(
                    " (to tick {})",
                    rs.rewinds.iter().map(u64::to_string).collect::<Vec<_>>().join(", ")
                )
            },
            rs.resets
        );
    }
    let counts = r.counts();
    let w = r
        .channels
        .values()
        .map(|c| c.topic.len())
        .max()
        .unwrap_or(5);
    println!("  {:<w$}  {:>9}  schema", "topic", "messages");
    for c in r.channels.values() {
        let s = r
            .schemas
            .get(&c.schema_id)
            .map(|s| format!("{} ({})", s.name, s.encoding))
            .unwrap_or_else(|| "-".into());
        println!(
            "  {:<w$}  {:>9}  {s}",
            c.topic,
            counts.get(&c.id).copied().unwrap_or(0)
        );
    }
    if !r.attachments.is_empty() {
        let a: Vec<String> = r
            .attachments
            .iter()
            .map(|(n, d)| format!("{n} ({} bytes)", d.len()))
            .collect();
        println!("attached : {}", a.join(", "));
    }
    println!("metadata :");
    for (n, m) in &r.metadata {
        println!("  {n}:");
        for (k, v) in m {
            if full || (v.len() <= 100 && !v.contains('\n')) {
                println!("    {k} = {v}");
            } else {
                println!("    {k} = ({} bytes; --full prints it)", v.len());
            }
        }
    }
}

/// The last tick the core reached (the run's biological time in ms).
pub fn biological_ticks(r: &Recording) -> Option<u64> {
    let reached: Vec<protocol::Reached> = r.decode("core/reached").ok()?;
    reached.iter().map(|x| x.tick).max()
}

/// `--record FILE`: the manifest's recorder process, writing FILE.
pub fn enable_in_manifest(m: &mut Manifest, file: &Path) -> anyhow::Result<()> {
    let abs = record::absolute(file);
    if let Some(d) = abs.parent() {
        if !d.as_os_str().is_empty() && !d.is_dir() {
            anyhow::bail!(
                "--record {}: directory {} does not exist",
                file.display(),
                d.display()
            );
        }
    }
    m.set("process.recorder.disabled=false").map_err(|e| {
        anyhow::anyhow!("--record needs a `recorder` process in the manifest (launch/base/sim.toml has one): {e}")
    })?;
    m.set(&format!("vars.record_file={}", abs.display()))?;
    Ok(())
}

/// The value after `flag` in `args`.
pub fn arg_after<'a>(args: &'a [String], flag: &str) -> Option<&'a str> {
    args.iter()
        .position(|a| a == flag)
        .and_then(|i| args.get(i + 1))
        .map(String::as_str)
}

/// The metadata the recorder stores ({out}/.record_meta.json, read by its --meta).
pub fn write_launch_meta(plan: &Plan) -> anyhow::Result<()> {
    let mut all: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
    let cmdline: Vec<String> = std::env::args().collect();
    all.insert(
        meta::HIPPONAV.into(),
        BTreeMap::from([
            ("version".into(), env!("CARGO_PKG_VERSION").into()),
            ("command_line".into(), cmdline.join(" ")),
            ("mode".into(), "launch".into()),
        ]),
    );
    let procs: Vec<serde_json::Value> = plan
        .processes
        .iter()
        .map(|p| {
            serde_json::json!({
                "name": p.name, "role": p.role, "program": p.program, "args": p.args,
                "env": p.env, "after": p.after, "optional": p.optional,
            })
        })
        .collect();
    let resolved = serde_json::json!({
        "robot_id": plan.robot_id, "clock": plan.clock.as_str(), "out": plan.out,
        "main": plan.main, "roles": plan.roles, "vars": plan.vars, "processes": procs,
    });
    all.insert(
        meta::MANIFEST.into(),
        BTreeMap::from([
            ("path".into(), plan.manifest.display().to_string()),
            ("resolved".into(), serde_json::to_string_pretty(&resolved)?),
        ]),
    );
    // What the replay needs to rebuild the controller and the core.
    let mut run = BTreeMap::new();
    run.insert("clock".into(), plan.clock.as_str().to_string());
    if let Some(w) = plan.vars.get("world") {
        run.insert("world".into(), w.clone());
    }
    for (role, proc_) in &plan.roles {
        run.insert(format!("role.{role}"), proc_.clone());
    }
    if let Some(p) = plan.process("global-planner") {
        for f in ["sensing", "timing", "quirks", "max-iterations"] {
            if let Some(v) = arg_after(&p.args, &format!("--{f}")) {
                run.insert(f.into(), v.into());
            }
        }
    }
    if let Some(core) = plan.roles.get("core").and_then(|c| plan.process(c)) {
        if let Some(v) = arg_after(&core.args, "--decoder") {
            run.insert("decoder".into(), v.into());
        }
    }
    all.insert(meta::RUN.into(), run);
    let path = plan.out.join(".record_meta.json");
    std::fs::write(&path, serde_json::to_string_pretty(&all)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

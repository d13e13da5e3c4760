//! `hipponav bench trace`: where a multi-process run's hand-overs go. Runs launches
//! with the bus traced (`HIPPONAV_BUS_TRACE`, bus::trace) or reads traces written
//! before, pairs every message's send with its receive, and prints the latency of
//! each hop by what the receiver was doing when the message was sent (asleep,
//! waiting, busy) and whether sender and receiver ran on the same CPU. Then it
//! splits each run's lockstep loop by who was working: the core serving a
//! grant, the planner, both, the robot, or nobody (a hand-over in flight).
use anyhow::Context;
use bus::trace::{self, Receiver};
use std::collections::BTreeMap;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Manifest to launch (the Zenoh bridge off), traced.
    #[arg(long, default_value = "launch/sim-6x6.toml")]
    pub manifest: PathBuf,
    /// Launches; the hops of all are pooled, totals are per launch.
    #[arg(long, default_value_t = 5)]
    pub repeat: u32,
    /// Analyse traces written before instead of launching: a directory of
    /// `.bustrace` files (`HIPPONAV_BUS_TRACE=DIR hipponav launch ...`), or one
    /// that `--keep` filled (a run per `*/traces` subdirectory).
    #[arg(long, conflicts_with_all = ["repeat"])]
    pub from: Option<PathBuf>,
    /// Only topics whose name contains one of these (default: all).
    #[arg(long = "topic")]
    pub topics: Vec<String>,
    /// Keep the launches' traces and outputs here (default: removed).
    #[arg(long)]
    pub keep: Option<PathBuf>,
    /// Also write the table as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(serde::Serialize)]
struct Row {
    topic: String,
    from: String,
    to: String,
    receiver: &'static str,
    same_cpu: bool,
    messages: usize,
    p50_us: f64,
    p90_us: f64,
    /// Sum of the latencies, per launch.
    total_ms_per_run: f64,
}

fn receiver_name(r: Receiver) -> &'static str {
    match r {
        Receiver::Asleep => "asleep",
        Receiver::Waiting => "waiting",
        Receiver::Busy => "busy",
    }
}

fn quantile(v: &[u64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v[((v.len() - 1) as f64 * q).round() as usize] as f64 / 1e3
}

/// The runs' traces under `dir`: its own `.bustrace` files as one run, else one
/// run per subdirectory holding them (or holding a `traces` directory that does,
/// as `--keep` leaves them), in name order.
fn read_sets(dir: &std::path::Path) -> anyhow::Result<Vec<Vec<trace::TraceFile>>> {
    let own = trace::read_dir(dir).map_err(anyhow::Error::msg)?;
    if !own.is_empty() {
        return Ok(vec![own]);
    }
    let mut subs: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    subs.sort();
    let mut sets = Vec::new();
    for d in subs {
        let d = if d.join("traces").is_dir() {
            d.join("traces")
        } else {
            d
        };
        let files = trace::read_dir(&d).map_err(anyhow::Error::msg)?;
        if !files.is_empty() {
            sets.push(files);
        }
    }
    anyhow::ensure!(
        !sets.is_empty(),
        "{}: no .bustrace files, neither here nor in its subdirectories (write some with \
         HIPPONAV_BUS_TRACE={} hipponav launch ..., or keep a bench's with --keep)",
        dir.display(),
        dir.display()
    );
    Ok(sets)
}

/// One run's lockstep loop, from the planner's second grant (the first asks the
/// core's clock) to its final snapshot grant (where the planner's own `loop_s`
/// ends), split by who was working at each instant (ms). The core works from taking a
/// grant to sending its Reached; the planner whenever its grant-sending thread
/// is not waiting on the bus; the robot from taking a command to replying.
#[derive(serde::Serialize, Clone, Copy, Debug, Default, PartialEq)]
struct LoopSplit {
    loop_ms: f64,
    /// The core serving a grant while the planner waits: the simulation's share.
    core_ms: f64,
    /// The planner working while the core is idle: decoding, deciding, sending.
    planner_ms: f64,
    /// Both at once (a checkpoint grant overlapping the robot's requests).
    both_ms: f64,
    /// Neither, the robot serving a command.
    robot_ms: f64,
    /// Nobody working: messages in flight, processes being woken or scheduled.
    idle_ms: f64,
}

/// Intervals `[from, to)` of `f`'s events: opened by an event `open`, closed by the
/// next event `close` (each on a topic ending in the given name, `None`: no topic).
fn spans(
    f: &trace::TraceFile,
    tid: Option<u32>,
    open: (u8, Option<&str>),
    close: (u8, Option<&str>),
) -> Vec<(u64, u64)> {
    let is = |e: &trace::Event, (k, t): (u8, Option<&str>)| {
        e.kind == k
            && tid.is_none_or(|x| x == e.tid)
            && t.is_none_or(|t| f.topic_of(e).is_some_and(|n| n.ends_with(t)))
    };
    let mut out = Vec::new();
    let mut start = None;
    for e in &f.events {
        if start.is_none() && is(e, open) {
            start = Some(e.t_ns);
        } else if let Some(s) = start.filter(|_| is(e, close)) {
            out.push((s, e.t_ns));
            start = None;
        }
    }
    out
}

/// `f`'s events of `kind` on a topic ending in `topic`: (time, thread).
fn events_on<'a>(
    f: &'a trace::TraceFile,
    kind: u8,
    topic: &'a str,
) -> impl Iterator<Item = (u64, u32)> + 'a {
    f.events
        .iter()
        .filter(move |e| e.kind == kind && f.topic_of(e).is_some_and(|n| n.ends_with(topic)))
        .map(|e| (e.t_ns, e.tid))
}

/// The file with a `kind` event on a topic ending in `topic` (the first such).
fn who<'a>(files: &'a [trace::TraceFile], kind: u8, topic: &str) -> Option<&'a trace::TraceFile> {
    files
        .iter()
        .find(|f| events_on(f, kind, topic).next().is_some())
}

/// The planner's share of one run's loop (its "working, the core idle" time) by
/// the two events of its grant thread around it: ("took core/spikes → took
/// core/spikes", ns, how many such stretches). Tells what the planner was doing
/// while the core waited for it.
type PlannerShare = BTreeMap<String, (u64, usize)>;

/// What an event was, for [`PlannerShare`]: its kind and short topic.
fn event_label(f: &trace::TraceFile, e: &trace::Event) -> String {
    let what = match e.kind {
        b'S' => "sent",
        b'R' => "took",
        b'C' => "subscribed",
        b'w' => "wait",
        b'e' => "woke",
        b'z' => "sleep",
        b'Z' => "slept",
        _ => "?",
    };
    match f.topic_of(e) {
        Some(t) => format!("{what} {}", protocol::topic_suffix(t)),
        None => what.to_string(),
    }
}

/// [`LoopSplit`] of one run; `None` without a planner granting a core at least
/// three times.
#[cfg(test)]
fn loop_split(files: &[trace::TraceFile]) -> Option<LoopSplit> {
    loop_split_and_share(files).map(|(s, _)| s)
}

/// The [`LoopSplit`] and the [`PlannerShare`] of one run; `None` without a
/// planner granting a core at least three times.
fn loop_split_and_share(files: &[trace::TraceFile]) -> Option<(LoopSplit, PlannerShare)> {
    let (grant, reached) = (
        format!("/{}", protocol::topics::CORE_GRANT.suffix),
        format!("/{}", protocol::topics::CORE_REACHED.suffix),
    );
    let (cmd, reply) = (
        format!("/{}", protocol::topics::ROBOT_CMD.suffix),
        format!("/{}", protocol::topics::ROBOT_REPLY.suffix),
    );
    let planner = who(files, b'S', &grant)?;
    let core = who(files, b'R', &grant)?;
    // The loop proper: the first grant asks the core's clock, the last two are
    // the final snapshot and the core's release after the outputs.
    let sends: Vec<(u64, u32)> = events_on(planner, b'S', &grant).collect();
    let (&(lo, tid), &(hi, _)) = (sends.get(1)?, sends.get(sends.len().checked_sub(2)?)?);
    if hi <= lo {
        return None;
    }
    let core_busy = spans(core, None, (b'R', Some(&grant)), (b'S', Some(&reached)));
    // The planner works between the end of a wait and the start of the next.
    let waits = spans(planner, Some(tid), (b'w', None), (b'e', None));
    let robot_busy = who(files, b'S', &reply)
        .map(|r| spans(r, None, (b'R', Some(&cmd)), (b'S', Some(&reply))))
        .unwrap_or_default();
    // Sweep the boundaries; at each, +1/-1 on one of the three counters.
    let mut edges: Vec<(u64, usize, i32)> = Vec::new();
    for (which, v) in [(0, &core_busy), (1, &waits), (2, &robot_busy)] {
        for &(a, b) in v {
            edges.push((a, which, 1));
            edges.push((b, which, -1));
        }
    }
    edges.sort_unstable();
    let mut level = [0i32; 3];
    let mut split = LoopSplit {
        loop_ms: (hi - lo) as f64 / 1e6,
        ..LoopSplit::default()
    };
    let mut t = lo;
    // The stretches counted as the planner's (sorted, disjoint).
    let mut planner_only: Vec<(u64, u64)> = Vec::new();
    let mut account = |from: u64, to: u64, level: &[i32; 3]| {
        let (a, b) = (from.max(lo), to.min(hi));
        if b <= a {
            return;
        }
        let ms = (b - a) as f64 / 1e6;
        let (core, planner, robot) = (level[0] > 0, level[1] == 0, level[2] > 0);
        if planner && !core {
            planner_only.push((a, b));
        }
        *match (core, planner) {
            (true, true) => &mut split.both_ms,
            (true, false) => &mut split.core_ms,
            (false, true) => &mut split.planner_ms,
            (false, false) if robot => &mut split.robot_ms,
            (false, false) => &mut split.idle_ms,
        } += ms;
    };
    for (at, which, d) in edges {
        account(t, at, &level);
        level[which] += d;
        t = at;
    }
    account(t, hi, &level);
    // Each stretch between two consecutive events of the grant thread gets its
    // overlap with the planner's time (both lists are in time order).
    let mine: Vec<&trace::Event> = planner
        .events
        .iter()
        .filter(|e| e.tid == tid && e.t_ns >= lo && e.t_ns <= hi)
        .collect();
    let mut share = PlannerShare::new();
    let mut k = 0;
    for w in mine.windows(2) {
        let (a, b) = (w[0].t_ns, w[1].t_ns);
        while k < planner_only.len() && planner_only[k].1 <= a {
            k += 1;
        }
        let mut ns = 0;
        let mut j = k;
        while j < planner_only.len() && planner_only[j].0 < b {
            ns += planner_only[j].1.min(b) - planner_only[j].0.max(a);
            j += 1;
        }
        if ns > 0 {
            let key = format!(
                "{} → {}",
                event_label(planner, w[0]),
                event_label(planner, w[1])
            );
            let e = share.entry(key).or_default();
            e.0 += ns;
            e.1 += 1;
        }
    }
    Some((split, share))
}

fn print_splits(splits: &[LoopSplit], runs: usize) {
    if splits.is_empty() {
        println!(
            "\nno lockstep loop in the traces (that takes a process sending core/grant three times or more, and a core taking the grants)"
        );
        return;
    }
    let med = |f: fn(&LoopSplit) -> f64| {
        let mut v: Vec<f64> = splits.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let total = med(|s| s.loop_ms);
    println!(
        "\nwhere the loop's time goes (the planner's second grant to its final snapshot grant; medians of {} of {runs} runs)",
        splits.len()
    );
    for (what, f) in [
        (
            "the loop",
            (|s: &LoopSplit| s.loop_ms) as fn(&LoopSplit) -> f64,
        ),
        ("the core serving a grant, the planner waiting", |s| {
            s.core_ms
        }),
        ("the planner working, the core idle", |s| s.planner_ms),
        ("both working", |s| s.both_ms),
        ("the robot serving a command, neither", |s| s.robot_ms),
        ("nobody working: hand-overs, wake-ups", |s| s.idle_ms),
    ] {
        let v = med(f);
        println!("  {what:<48} {v:>8.2} ms {:>5.1} %", 100.0 * v / total);
    }
}

/// One row of the planner's share, pooled over the runs (per run).
#[derive(serde::Serialize, Debug, PartialEq)]
struct ShareRow {
    between: String,
    ms_per_run: f64,
    stretches_per_run: f64,
    mean_us: f64,
}

/// The runs' [`PlannerShare`]s pooled, largest first.
fn pool_shares(shares: &[PlannerShare]) -> Vec<ShareRow> {
    let runs = shares.len().max(1) as f64;
    let mut all: BTreeMap<&str, (u64, usize)> = BTreeMap::new();
    for s in shares {
        for (k, &(ns, n)) in s {
            let e = all.entry(k).or_default();
            e.0 += ns;
            e.1 += n;
        }
    }
    let mut rows: Vec<ShareRow> = all
        .into_iter()
        .map(|(k, (ns, n))| ShareRow {
            between: k.to_string(),
            ms_per_run: ns as f64 / 1e6 / runs,
            stretches_per_run: n as f64 / runs,
            mean_us: ns as f64 / 1e3 / n.max(1) as f64,
        })
        .collect();
    rows.sort_by(|a, b| b.ms_per_run.total_cmp(&a.ms_per_run));
    rows
}

fn print_share(rows: &[ShareRow], runs: usize) {
    if rows.is_empty() {
        return;
    }
    println!(
        "\nthe planner working while the core idles, by the planner's events around it (means per run over {runs} runs; the 10 largest)"
    );
    println!(
        "  {:<56} {:>8} {:>8} {:>8}",
        "between", "ms", "times", "each µs"
    );
    for r in rows.iter().take(10) {
        println!(
            "  {:<56} {:>8.3} {:>8.1} {:>8.1}",
            r.between, r.ms_per_run, r.stretches_per_run, r.mean_us
        );
    }
}

/// One traced launch into `dir`; returns the planner's loop time (s).
fn launch_traced(manifest: &std::path::Path, dir: &std::path::Path) -> anyhow::Result<f64> {
    let out = dir.join("out");
    let traces = dir.join("traces");
    std::fs::create_dir_all(&traces).with_context(|| format!("creating {}", traces.display()))?;
    super::quiet_launch(manifest, &out, &bus::fresh_prefix("benchtrace"), |c| {
        c.env("HIPPONAV_BUS_TRACE", &traces);
    })?;
    let v = super::read_json(&out.join("planner_summary.json"))?;
    Ok(v["phases"]["loop_s"].as_f64().unwrap_or(f64::NAN))
}

pub fn main(a: Args) -> anyhow::Result<()> {
    let mut sets: Vec<Vec<trace::TraceFile>> = Vec::new();
    let mut loops = Vec::new();
    if let Some(dir) = &a.from {
        sets = read_sets(dir)?;
    } else {
        let root = match &a.keep {
            Some(k) => k.clone(),
            None => {
                std::env::temp_dir().join(format!("hipponav-bench-trace-{}", std::process::id()))
            }
        };
        for i in 0..a.repeat {
            eprint!("\rbench trace: launch {}/{}", i + 1, a.repeat);
            let dir = root.join(format!("run{i}"));
            let _ = std::fs::remove_dir_all(&dir);
            loops.push(launch_traced(&a.manifest, &dir)?);
            sets.push(trace::read_dir(&dir.join("traces")).map_err(anyhow::Error::msg)?);
        }
        eprintln!();
        if a.keep.is_none() {
            let _ = std::fs::remove_dir_all(&root);
        } else {
            println!("traces and outputs kept in {}", root.display());
        }
    }
    for f in sets.iter().flatten().filter(|f| f.dropped > 0) {
        println!(
            "warning: {} kept only the first {} events ({} more not recorded): its later hops are missing",
            f.path.display(),
            trace::MAX_RECORDS,
            f.dropped
        );
    }
    let runs = sets.len().max(1) as f64;
    type Key = (String, String, String, Receiver, bool);
    let mut pooled: BTreeMap<Key, Vec<u64>> = BTreeMap::new();
    let mut unmatched: BTreeMap<(String, String, String), usize> = BTreeMap::new();
    for files in &sets {
        for h in trace::hops(files) {
            let short = protocol::topic_suffix(&h.topic).to_string();
            if !a.topics.is_empty() && !a.topics.iter().any(|t| h.topic.contains(t.as_str())) {
                continue;
            }
            *unmatched
                .entry((short.clone(), h.from.clone(), h.to.clone()))
                .or_default() += h.unmatched;
            for ((r, same), v) in h.latencies {
                pooled
                    .entry((short.clone(), h.from.clone(), h.to.clone(), r, same))
                    .or_default()
                    .extend(v);
            }
        }
    }
    let mut rows = Vec::new();
    for ((topic, from, to, r, same), mut v) in pooled {
        v.sort_unstable();
        rows.push(Row {
            topic,
            from,
            to,
            receiver: receiver_name(r),
            same_cpu: same,
            messages: v.len(),
            p50_us: quantile(&v, 0.5),
            p90_us: quantile(&v, 0.9),
            total_ms_per_run: v.iter().sum::<u64>() as f64 / 1e6 / runs,
        });
    }
    println!(
        "{:<16} {:<34} {:<8} {:<5} {:>6} {:>9} {:>9} {:>13}",
        "topic", "from → to", "receiver", "cpu", "msgs", "p50 µs", "p90 µs", "ms per run"
    );
    for r in &rows {
        println!(
            "{:<16} {:<34} {:<8} {:<5} {:>6} {:>9.1} {:>9.1} {:>13.3}",
            r.topic,
            format!("{} → {}", r.from, r.to),
            r.receiver,
            if r.same_cpu { "same" } else { "other" },
            r.messages,
            r.p50_us,
            r.p90_us,
            r.total_ms_per_run
        );
    }
    let lost: usize = unmatched.values().sum();
    if lost > 0 {
        println!(
            "unmatched sends or receives (sent before a subscriber connected, or dropped): {lost}"
        );
    }
    println!("\n{:<18} {:>8} {:>14}", "process", "sleeps", "asleep ms");
    let mut per: BTreeMap<String, (u64, u64)> = BTreeMap::new();
    for files in &sets {
        for f in files {
            let (n, ns) = trace::sleeps(f);
            let e = per.entry(f.node.clone()).or_default();
            e.0 += n;
            e.1 += ns;
        }
    }
    for (node, (n, ns)) in &per {
        println!(
            "{node:<18} {:>8.0} {:>14.3}",
            *n as f64 / runs,
            *ns as f64 / 1e6 / runs
        );
    }
    let (splits, shares): (Vec<LoopSplit>, Vec<PlannerShare>) =
        sets.iter().filter_map(|f| loop_split_and_share(f)).unzip();
    print_splits(&splits, sets.len());
    let share = pool_shares(&shares);
    print_share(&share, shares.len());
    if !loops.is_empty() {
        loops.sort_by(f64::total_cmp);
        println!(
            "\nloop (planner) median of {}: {:.2} ms, traced",
            loops.len(),
            loops[loops.len() / 2] * 1e3
        );
    }
    if let Some(p) = &a.json {
        let doc = serde_json::json!({
            "bench": "trace", "runs": sets.len(), "rows": rows, "loop_s": loops, "loop_split": splits,
            "planner_share": share,
        });
        std::fs::write(p, serde_json::to_string_pretty(&doc)? + "\n")
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOPICS: [&str; 4] = [
        "hipponav/r1/core/grant",
        "hipponav/r1/core/reached",
        "hipponav/r1/robot/cmd",
        "hipponav/r1/robot/reply",
    ];

    /// A trace of `node` from (µs, kind, topic index or None) triples.
    fn file(node: &str, tid: u32, ev: &[(u64, u8, Option<u16>)]) -> trace::TraceFile {
        trace::TraceFile {
            path: PathBuf::from(format!("{node}.bustrace")),
            node: node.into(),
            pid: tid,
            dropped: 0,
            topics: TOPICS.iter().map(|t| t.to_string()).collect(),
            events: ev
                .iter()
                .map(|&(us, kind, topic)| trace::Event {
                    t_ns: us * 1000,
                    kind,
                    topic,
                    tid,
                    cpu: 0,
                })
                .collect(),
        }
    }

    /// Every instant of the loop lands in exactly one bucket, by who was working:
    /// the sums are the hand-built timeline's.
    #[test]
    fn the_loop_is_split_by_who_was_working() {
        let (g, r, c, y) = (Some(0), Some(1), Some(2), Some(3));
        let planner = file(
            "global-planner",
            1,
            &[
                (0, b'S', g), // asks the core's clock: before the loop
                (1, b'w', None),
                (5, b'e', None),
                (5, b'R', r),
                (100, b'S', g), // the loop starts
                (101, b'w', None),
                (200, b'e', None),
                (200, b'R', r),
                (250, b'S', c),
                (251, b'w', None),
                (300, b'e', None),
                (300, b'R', y),
                (400, b'S', g),
                (401, b'w', None),
                (500, b'e', None),
                (500, b'R', r),
                (600, b'S', g), // the final snapshot: the loop ends
                (601, b'w', None),
                (700, b'e', None),
                (700, b'R', r),
                (800, b'S', g), // the release after the outputs
            ],
        );
        let core = file(
            "spiking-core",
            2,
            &[
                (2, b'R', g),
                (4, b'S', r),
                (110, b'R', g),
                (190, b'S', r),
                (410, b'R', g),
                (490, b'S', r),
                (610, b'R', g),
                (690, b'S', r),
            ],
        );
        // An observer of robot/cmd is not the robot: the robot replies.
        let viewer = file("viewer", 4, &[(255, b'R', c)]);
        let robot = file("robot-sim", 3, &[(260, b'R', c), (290, b'S', y)]);
        let s = loop_split(&[planner.clone(), core.clone(), viewer, robot]).unwrap();
        let ms = |us: f64| us / 1000.0;
        assert_eq!(s.loop_ms, ms(500.0));
        assert_eq!(s.core_ms, ms(160.0), "110-190 and 410-490");
        assert_eq!(
            s.planner_ms,
            ms(253.0),
            "100-101, 200-251, 300-401, 500-600"
        );
        assert_eq!(s.both_ms, 0.0);
        assert_eq!(s.robot_ms, ms(30.0), "260-290, the planner waiting");
        assert!((s.idle_ms - ms(57.0)).abs() < 1e-9, "{}", s.idle_ms);
        // The planner's 253 µs by the events around them; they add up to its share.
        let (_, share) = loop_split_and_share(&[
            planner.clone(),
            core.clone(),
            file("robot-sim", 3, &[(260, b'R', c), (290, b'S', y)]),
        ])
        .unwrap();
        let got: Vec<(&str, u64, usize)> = share
            .iter()
            .map(|(k, &(ns, n))| (k.as_str(), ns, n))
            .collect();
        assert_eq!(
            got,
            vec![
                ("sent core/grant → wait", 2000, 2),
                ("sent robot/cmd → wait", 1000, 1),
                ("took core/reached → sent core/grant", 100_000, 1),
                ("took core/reached → sent robot/cmd", 50_000, 1),
                ("took robot/reply → sent core/grant", 100_000, 1),
            ]
        );
        assert_eq!(share.values().map(|v| v.0).sum::<u64>(), 253_000);
        let rows = pool_shares(&[share.clone(), share]);
        assert_eq!(rows[0].ms_per_run, 0.1);
        assert_eq!(rows[0].stretches_per_run, 1.0);
        // Without a robot its time is nobody's; without a core there is no loop.
        let s = loop_split(&[planner.clone(), core]).unwrap();
        assert!((s.idle_ms - ms(87.0)).abs() < 1e-9, "{}", s.idle_ms);
        assert_eq!(loop_split(&[planner]), None);
    }

    /// `--from` reads a directory of traces as one run, and a `--keep` directory as
    /// one run per `*/traces`; a directory with neither is an error naming it.
    #[test]
    fn traces_are_read_from_a_directory_or_a_kept_bench() {
        let root = std::env::temp_dir().join(format!("hipponav-trace-sets-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let write = |dir: &std::path::Path, node: &str, pid: u32| {
            std::fs::create_dir_all(dir).unwrap();
            std::fs::write(
                dir.join(format!("{node}-{pid}.bustrace")),
                format!(
                    "{}\nprocess {node} {pid}\ndropped 0\ntopic 0 hipponav/r1/core/grant\n10 S 0 {pid} 1\n",
                    trace::MAGIC
                ),
            )
            .unwrap();
        };
        for (i, run) in ["run0", "run1"].iter().enumerate() {
            write(
                &root.join(run).join("traces"),
                "global-planner",
                10 + i as u32,
            );
            write(
                &root.join(run).join("traces"),
                "spiking-core",
                20 + i as u32,
            );
        }
        std::fs::create_dir_all(root.join("run1").join("out")).unwrap();
        let sets = read_sets(&root).unwrap();
        assert_eq!(sets.len(), 2);
        assert_eq!(
            sets.iter()
                .map(|s| s.iter().map(|f| f.pid).collect::<Vec<_>>())
                .collect::<Vec<_>>(),
            [[10, 20], [11, 21]]
        );
        let one = read_sets(&root.join("run1").join("traces")).unwrap();
        assert_eq!(one.len(), 1);
        let empty = root.join("run1").join("out");
        let e = read_sets(&empty).unwrap_err().to_string();
        assert!(
            e.contains(&empty.display().to_string()) && e.contains("no .bustrace"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&root);
    }
}

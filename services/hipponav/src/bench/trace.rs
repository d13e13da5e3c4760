//! `hipponav bench trace`: where a multi-process run's hand-overs go. Runs launches
//! with the bus traced (`HIPPONAV_BUS_TRACE`, bus::trace) or reads traces written
//! before, pairs every message's send with its receive, and prints the latency of
//! each hop by what the receiver was doing when the message was sent (asleep,
//! waiting, busy) and whether sender and receiver ran on the same CPU.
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
    /// Analyse the `.bustrace` files in this directory instead of launching (e.g.
    /// from `HIPPONAV_BUS_TRACE=DIR hipponav launch ...`).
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
        sets.push(trace::read_dir(dir).map_err(anyhow::Error::msg)?);
        anyhow::ensure!(
            !sets[0].is_empty(),
            "{}: no .bustrace files (write some with HIPPONAV_BUS_TRACE={} hipponav launch ...)",
            dir.display(),
            dir.display()
        );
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
            let short = h
                .topic
                .splitn(3, '/')
                .nth(2)
                .unwrap_or(&h.topic)
                .to_string();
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
    if !loops.is_empty() {
        loops.sort_by(f64::total_cmp);
        println!(
            "\nloop (planner) median of {}: {:.2} ms, traced",
            loops.len(),
            loops[loops.len() / 2] * 1e3
        );
    }
    if let Some(p) = &a.json {
        let doc = serde_json::json!({ "bench": "trace", "runs": sets.len(), "rows": rows, "loop_s": loops });
        std::fs::write(p, serde_json::to_string_pretty(&doc)? + "\n")
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

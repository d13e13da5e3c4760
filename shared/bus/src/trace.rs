//! Opt-in stamps of every send, receive and sleep on the bus, for finding where a
//! multi-process loop loses its time (`hipponav bench trace`, docs/architecture.md
//! "Tracing the bus").
//!
//! With `HIPPONAV_BUS_TRACE=DIR` in a process's environment (a launch passes it on
//! to every child), the process records, in memory, one 16-byte record per event:
//! CLOCK_MONOTONIC nanoseconds, thread, CPU, topic and what happened:
//!
//! | kind | event |
//! |---|---|
//! | `C` | a subscriber was created on the topic |
//! | `S` | a message was handed to the bus (before it is written) |
//! | `R` | a message was taken from a queue or lane |
//! | `w` | a wait starts: on the topic (`recv_timeout`) or on several (`wait_any`, no topic) |
//! | `e` | a wait on several topics ends (no topic) |
//! | `z` / `Z` | the thread starts / ends a blocking sleep on doorbells (no topic) |
//!
//! At exit it writes them as text to `DIR/<node>-<pid>.bustrace` (a process killed
//! by SIGKILL writes nothing). Without the variable each stamp is one load and a
//! branch. Everything lives in memory until exit, at most [`MAX_RECORDS`] per
//! process (later events are counted, not kept), so tracing changes the timing a
//! little (30–50 ns per event, measured with `hipponav bench bus`) and not at
//! all the outputs.
use std::sync::{Mutex, OnceLock};

/// Records kept per process (32 MiB).
pub const MAX_RECORDS: usize = 1 << 21;

/// The first line of a trace file.
pub const MAGIC: &str = "# hipponav bus trace 1";

/// Topic id of the sleep events (no topic).
pub(crate) const NO_TOPIC: u16 = u16::MAX;

#[derive(Clone, Copy)]
struct Rec {
    t_ns: u64,
    tid: u32,
    topic: u16,
    kind: u8,
    cpu: u8,
}

struct Tracer {
    dir: std::path::PathBuf,
    state: Mutex<State>,
}

#[derive(Default)]
struct State {
    node: String,
    topics: Vec<String>,
    recs: Vec<Rec>,
    dropped: u64,
}

static TRACER: OnceLock<Option<Tracer>> = OnceLock::new();

fn tracer() -> Option<&'static Tracer> {
    TRACER
        .get_or_init(|| {
            let dir = std::env::var_os("HIPPONAV_BUS_TRACE").filter(|d| !d.is_empty())?;
            // SAFETY: `write_at_exit` is a plain extern "C" fn that never unwinds.
            unsafe { libc::atexit(write_at_exit) };
            Some(Tracer {
                dir: dir.into(),
                state: Mutex::new(State::default()),
            })
        })
        .as_ref()
}

/// Names the process in its trace file (the bus node's name).
pub(crate) fn set_node(name: &str) {
    if let Some(t) = tracer() {
        let mut s = t.state.lock().unwrap_or_else(|e| e.into_inner());
        if s.node.is_empty() {
            s.node = name.to_string();
        }
    }
}

/// A topic's handle for stamping; `None` when tracing is off.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Tap(Option<u16>);

impl Tap {
    pub(crate) fn new(topic: &str) -> Tap {
        let Some(t) = tracer() else {
            return Tap(None);
        };
        let mut s = t.state.lock().unwrap_or_else(|e| e.into_inner());
        let id = match s.topics.iter().position(|n| n == topic) {
            Some(i) => i,
            None => {
                s.topics.push(topic.to_string());
                s.topics.len() - 1
            }
        };
        Tap(u16::try_from(id).ok().filter(|&i| i != NO_TOPIC))
    }

    #[inline]
    pub(crate) fn stamp(self, kind: u8) {
        if let Some(id) = self.0 {
            record(id, kind);
        }
    }
}

/// An event of no topic: a blocking sleep starts (`b'z'`) or ends (`b'Z'`), a
/// wait on several topics starts (`b'w'`) or ends (`b'e'`).
#[inline]
pub(crate) fn mark(kind: u8) {
    if tracer().is_some() {
        record(NO_TOPIC, kind);
    }
}

#[cold]
fn record(topic: u16, kind: u8) {
    let Some(t) = tracer() else { return };
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    thread_local! {
        // gettid is a real syscall: once per thread.
        // SAFETY: gettid has no preconditions.
        static TID: u32 = unsafe { libc::gettid() } as u32;
    }
    let tid = TID.with(|t| *t);
    // SAFETY: vDSO calls writing into a local.
    let cpu = unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
        libc::sched_getcpu()
    };
    let rec = Rec {
        t_ns: ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64,
        tid,
        topic,
        kind,
        cpu: cpu.clamp(0, 255) as u8,
    };
    let mut s = t.state.lock().unwrap_or_else(|e| e.into_inner());
    if s.recs.len() < MAX_RECORDS {
        if s.recs.capacity() == 0 {
            s.recs.reserve(1 << 16);
        }
        s.recs.push(rec);
    } else {
        s.dropped += 1;
    }
}

extern "C" fn write_at_exit() {
    // Never unwind out of an atexit handler.
    let _ = std::panic::catch_unwind(write_now);
}

/// Writes this process's trace now (also done at exit); returns the file.
pub fn write_now() -> Option<std::path::PathBuf> {
    let t = tracer()?;
    let s = t.state.lock().unwrap_or_else(|e| e.into_inner());
    let node = if s.node.is_empty() {
        "process"
    } else {
        &s.node
    };
    let pid = std::process::id();
    let mut out = String::with_capacity(64 + s.recs.len() * 24);
    use std::fmt::Write as _;
    let _ = writeln!(out, "{MAGIC}");
    let _ = writeln!(out, "process {node} {pid}");
    let _ = writeln!(out, "dropped {}", s.dropped);
    for (i, n) in s.topics.iter().enumerate() {
        let _ = writeln!(out, "topic {i} {n}");
    }
    for r in &s.recs {
        let topic = if r.topic == NO_TOPIC {
            "-".to_string()
        } else {
            r.topic.to_string()
        };
        let _ = writeln!(
            out,
            "{} {} {} {} {}",
            r.t_ns, r.kind as char, topic, r.tid, r.cpu
        );
    }
    let path = t.dir.join(format!("{node}-{pid}.bustrace"));
    let _ = std::fs::create_dir_all(&t.dir);
    match std::fs::write(&path, out) {
        Ok(()) => Some(path),
        Err(e) => {
            eprintln!("bus trace: writing {}: {e}", path.display());
            None
        }
    }
}

/// One event of a trace file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Event {
    pub t_ns: u64,
    pub kind: u8,
    /// Index into [`TraceFile::topics`]; `None` for sleeps and multi-topic waits.
    pub topic: Option<u16>,
    pub tid: u32,
    pub cpu: u8,
}

/// A process's trace, as written at its exit.
#[derive(Clone, Debug)]
pub struct TraceFile {
    pub path: std::path::PathBuf,
    pub node: String,
    pub pid: u32,
    /// Events past [`MAX_RECORDS`], not kept.
    pub dropped: u64,
    pub topics: Vec<String>,
    pub events: Vec<Event>,
}

impl TraceFile {
    /// The full name of `e`'s topic (`None`: a sleep or a multi-topic wait).
    pub fn topic_of(&self, e: &Event) -> Option<&str> {
        e.topic.map(|i| self.topics[usize::from(i)].as_str())
    }
}

/// Reads one `.bustrace` file; errors name the file, the line and what was expected.
pub fn read_file(path: &std::path::Path) -> Result<TraceFile, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let err = |n: usize, what: &str, line: &str| {
        format!(
            "{}:{}: expected {what}, found {line:?}",
            path.display(),
            n + 1
        )
    };
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, l)) if l == MAGIC => {}
        Some((n, l)) => return Err(err(n, &format!("the header {MAGIC:?}"), l)),
        None => {
            return Err(format!(
                "{}: empty, expected the header {MAGIC:?}",
                path.display()
            ))
        }
    }
    let mut f = TraceFile {
        path: path.to_path_buf(),
        node: String::new(),
        pid: 0,
        dropped: 0,
        topics: Vec::new(),
        events: Vec::new(),
    };
    for (n, l) in lines {
        let mut w = l.split_ascii_whitespace();
        match w.next() {
            Some("process") => {
                let (Some(node), Some(Ok(pid))) = (w.next(), w.next().map(str::parse)) else {
                    return Err(err(n, "`process NODE PID`", l));
                };
                f.node = node.to_string();
                f.pid = pid;
            }
            Some("dropped") => {
                f.dropped = w
                    .next()
                    .and_then(|v| v.parse().ok())
                    .ok_or_else(|| err(n, "`dropped COUNT`", l))?;
            }
            Some("topic") => {
                let (Some(Ok(i)), Some(name)) = (w.next().map(str::parse::<usize>), w.next())
                else {
                    return Err(err(n, "`topic INDEX NAME`", l));
                };
                if i != f.topics.len() {
                    return Err(err(n, &format!("topic index {}", f.topics.len()), l));
                }
                f.topics.push(name.to_string());
            }
            Some(t) => {
                let fields: Vec<&str> = std::iter::once(t).chain(w).collect();
                let bad = || err(n, "`T_NS KIND TOPIC|- TID CPU`", l);
                let [t, k, topic, tid, cpu] = fields[..] else {
                    return Err(bad());
                };
                let kind = match k.as_bytes() {
                    [c @ (b'C' | b'S' | b'R' | b'w' | b'e' | b'z' | b'Z')] => *c,
                    _ => return Err(err(n, "a kind among C S R w e z Z", l)),
                };
                let topic = match topic {
                    "-" => None,
                    v => {
                        let i: u16 = v.parse().map_err(|_| bad())?;
                        if usize::from(i) >= f.topics.len() {
                            return Err(err(n, "a topic index listed above", l));
                        }
                        Some(i)
                    }
                };
                f.events.push(Event {
                    t_ns: t.parse().map_err(|_| bad())?,
                    kind,
                    topic,
                    tid: tid.parse().map_err(|_| bad())?,
                    cpu: cpu.parse().map_err(|_| bad())?,
                });
            }
            None => {}
        }
    }
    Ok(f)
}

/// Every `.bustrace` file in `dir`, sorted by pid.
pub fn read_dir(dir: &std::path::Path) -> Result<Vec<TraceFile>, String> {
    let rd = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut out = Vec::new();
    for e in rd {
        let p = e.map_err(|e| format!("{}: {e}", dir.display()))?.path();
        if p.extension().is_some_and(|x| x == "bustrace") {
            out.push(read_file(&p)?);
        }
    }
    out.sort_by_key(|f| f.pid);
    Ok(out)
}

/// What the receiving thread was doing when a message was sent to it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Receiver {
    /// Asleep on the doorbells: the send had to wake it.
    Asleep,
    /// In a wait, not asleep: spinning (or between looks).
    Waiting,
    /// Not waiting: doing something else; the message waited for it.
    Busy,
}

/// Deliveries of one topic from one process to another, by what the receiver
/// was doing and whether both ran on the same CPU.
#[derive(Clone, Debug)]
pub struct Hop {
    pub topic: String,
    pub from: String,
    pub to: String,
    /// Receives matched to sends (in order, after the subscriber was created).
    pub matched: usize,
    /// Receives without a send to match (a message sent before the trace began,
    /// or lost), or sends never received.
    pub unmatched: usize,
    /// (what the receiver did, same CPU) → latencies send → receive, ns.
    pub latencies: std::collections::BTreeMap<(Receiver, bool), Vec<u64>>,
}

fn state_at(thread: &[Event], t: u64) -> Receiver {
    // The last wait-related event of the thread at or before `t`.
    let i = thread.partition_point(|e| e.t_ns <= t);
    for e in thread[..i].iter().rev() {
        match e.kind {
            b'z' => return Receiver::Asleep,
            b'Z' | b'w' => return Receiver::Waiting,
            b'e' | b'R' => return Receiver::Busy,
            _ => {}
        }
    }
    Receiver::Busy
}

/// Pairs every topic's sends with its receives, for topics with one publishing
/// process: a subscriber gets the messages sent after it was created, in order
/// (what the bus promises without drops).
pub fn hops(files: &[TraceFile]) -> Vec<Hop> {
    use std::collections::BTreeMap;
    // topic → publishing files
    let mut publishers: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
    for (fi, f) in files.iter().enumerate() {
        for e in f.events.iter().filter(|e| e.kind == b'S') {
            if let Some(n) = f.topic_of(e) {
                let v = publishers.entry(n).or_default();
                if !v.contains(&fi) {
                    v.push(fi);
                }
            }
        }
    }
    // Each file's events per thread, for what a receiving thread was doing.
    let by_thread: Vec<BTreeMap<u32, Vec<Event>>> = files
        .iter()
        .map(|f| {
            let mut m: BTreeMap<u32, Vec<Event>> = BTreeMap::new();
            for e in &f.events {
                m.entry(e.tid).or_default().push(*e);
            }
            m
        })
        .collect();
    let mut out = Vec::new();
    for (topic, pubs) in publishers {
        let [pi] = pubs[..] else { continue };
        let sends: Vec<&Event> = files[pi]
            .events
            .iter()
            .filter(|e| e.kind == b'S' && files[pi].topic_of(e) == Some(topic))
            .collect();
        for (ri, rf) in files.iter().enumerate() {
            if ri == pi {
                continue;
            }
            let of_topic = |k: u8| {
                rf.events
                    .iter()
                    .filter(move |e| e.kind == k && rf.topic_of(e) == Some(topic))
            };
            let Some(created) = of_topic(b'C').map(|e| e.t_ns).next() else {
                continue;
            };
            let recvs: Vec<&Event> = of_topic(b'R').collect();
            let after: Vec<&&Event> = sends.iter().filter(|s| s.t_ns >= created).collect();
            let threads = &by_thread[ri];
            let mut latencies: BTreeMap<(Receiver, bool), Vec<u64>> = BTreeMap::new();
            let matched = after.len().min(recvs.len());
            for (s, r) in after.iter().zip(&recvs) {
                let state = state_at(&threads[&r.tid], s.t_ns);
                latencies
                    .entry((state, s.cpu == r.cpu))
                    .or_default()
                    .push(r.t_ns.saturating_sub(s.t_ns));
            }
            out.push(Hop {
                topic: topic.to_string(),
                from: files[pi].node.clone(),
                to: rf.node.clone(),
                matched,
                unmatched: after.len().max(recvs.len()) - matched,
                latencies,
            });
        }
    }
    out
}

/// Time each thread of a process spent asleep on doorbells, and how often.
pub fn sleeps(f: &TraceFile) -> (u64, u64) {
    let mut open: std::collections::BTreeMap<u32, u64> = Default::default();
    let (mut n, mut ns) = (0, 0);
    for e in &f.events {
        match e.kind {
            b'z' => {
                open.insert(e.tid, e.t_ns);
            }
            b'Z' => {
                if let Some(t) = open.remove(&e.tid) {
                    n += 1;
                    ns += e.t_ns.saturating_sub(t);
                }
            }
            _ => {}
        }
    }
    (n, ns)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &std::path::Path, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    /// A planner sends three grants; the core was asleep at the first (on the
    /// other CPU), spinning at the second (same CPU), simulating at the third.
    #[test]
    fn sends_pair_with_receives_by_what_the_receiver_was_doing() {
        let d = tempfile::tempdir().unwrap();
        write(
            d.path(),
            "global-planner-10.bustrace",
            &format!(
                "{MAGIC}\nprocess global-planner 10\ndropped 0\ntopic 0 hipponav/r1/core/grant\n\
                 1000 S 0 10 0\n5000 S 0 10 1\n9000 S 0 10 1\n"
            ),
        );
        write(
            d.path(),
            "spiking-core-11.bustrace",
            &format!(
                "{MAGIC}\nprocess spiking-core 11\ndropped 0\ntopic 0 hipponav/r1/core/grant\n\
                 100 C 0 11 1\n200 w 0 11 1\n300 z - 11 1\n1500 Z - 11 1\n1600 R 0 11 1\n\
                 4000 w 0 11 1\n5100 R 0 11 1\n9900 R 0 11 1\n"
            ),
        );
        let files = read_dir(d.path()).unwrap();
        assert_eq!(files.len(), 2);
        let hops = hops(&files);
        assert_eq!(hops.len(), 1);
        let h = &hops[0];
        assert_eq!(
            (h.from.as_str(), h.to.as_str()),
            ("global-planner", "spiking-core")
        );
        assert_eq!((h.matched, h.unmatched), (3, 0));
        let l = &h.latencies;
        assert_eq!(l[&(Receiver::Asleep, false)], vec![600]);
        assert_eq!(l[&(Receiver::Waiting, true)], vec![100]);
        // After its R at 5100 the core was busy (no wait began) when the third came.
        assert_eq!(l[&(Receiver::Busy, true)], vec![900]);
        assert_eq!(sleeps(&files[1]), (1, 1200));
    }

    #[test]
    fn bad_lines_are_named_by_file_and_line() {
        let d = tempfile::tempdir().unwrap();
        let body = |last: &str| format!("{MAGIC}\nprocess p 1\ntopic 0 t\n{last}\n");
        for (name, text, at, what) in [
            ("a", "something else\n".to_string(), 1, MAGIC),
            ("b", body("10 X 0 1 0"), 4, "a kind among"),
            ("c", body("10 S 3 1 0"), 4, "topic index"),
        ] {
            let p = write(d.path(), &format!("{name}.bustrace"), &text);
            let e = read_file(&p).unwrap_err();
            assert!(
                e.contains(&format!("{name}.bustrace:{at}")) && e.contains(what),
                "{e}"
            );
        }
    }
}

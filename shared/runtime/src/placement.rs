//! Where and how a launched process runs: the CPUs it may use (`cpus`) and its
//! scheduling policy (`sched`), from its `[process.NAME]` table. Both are set in
//! the child before `exec`, so every thread it starts inherits them, restarts
//! included.
//!
//! The case they are for: the spiking core in real time on a machine that does
//! other work too. At normal policy it shares its CPU fairly with whatever else
//! is runnable, and its 1 ms ticks start late by as much as the scheduler's
//! time slices (docs/NOTES.md "Seventeenth round" has the figures); at `fifo`
//! it preempts every normal process the moment its tick timer fires.
use std::fmt;

/// A scheduling policy for the whole process (`sched = "..."`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sched {
    /// SCHED_OTHER: the normal time-sharing policy (what a process gets anyway).
    Other,
    /// SCHED_BATCH: time-sharing, never preempts others at a wake-up.
    Batch,
    /// SCHED_FIFO at a real-time priority (1–99): preempts every normal process
    /// and runs until it blocks.
    Fifo(u8),
    /// SCHED_RR at a real-time priority (1–99): as FIFO, with round-robin slices
    /// among processes of the same priority.
    Rr(u8),
}

impl Sched {
    /// Parses `other`, `batch`, `fifo:N`, `rr:N` (N a real-time priority 1–99).
    pub fn parse(s: &str) -> Result<Sched, String> {
        let s = s.trim();
        let (name, prio) = match s.split_once(':') {
            Some((n, p)) => (n.trim(), Some(p.trim())),
            None => (s, None),
        };
        let level = |p: Option<&str>| -> Result<u8, String> {
            let p = p.ok_or_else(|| {
                format!("{name:?} needs a real-time priority: \"{name}:N\" with N from 1 to 99")
            })?;
            match p.parse::<u8>() {
                Ok(n) if (1..=99).contains(&n) => Ok(n),
                _ => Err(format!(
                    "real-time priority {p:?}: expected a whole number from 1 to 99"
                )),
            }
        };
        match (name, prio) {
            ("other", None) => Ok(Sched::Other),
            ("batch", None) => Ok(Sched::Batch),
            ("fifo", p) => level(p).map(Sched::Fifo),
            ("rr", p) => level(p).map(Sched::Rr),
            ("other" | "batch", Some(_)) => Err(format!(
                "{name:?} takes no priority (only fifo:N and rr:N do)"
            )),
            _ => Err(format!(
                "unknown policy {s:?}: expected other, batch, fifo:N or rr:N (N from 1 to 99); \
                 for SCHED_IDLE use `background = true`"
            )),
        }
    }

    fn raw(self) -> (libc::c_int, libc::c_int) {
        match self {
            Sched::Other => (libc::SCHED_OTHER, 0),
            Sched::Batch => (libc::SCHED_BATCH, 0),
            Sched::Fifo(p) => (libc::SCHED_FIFO, p as libc::c_int),
            Sched::Rr(p) => (libc::SCHED_RR, p as libc::c_int),
        }
    }

    /// The real-time priority, if this is a real-time policy.
    pub fn rt_priority(self) -> Option<u8> {
        match self {
            Sched::Fifo(p) | Sched::Rr(p) => Some(p),
            Sched::Other | Sched::Batch => None,
        }
    }
}

impl fmt::Display for Sched {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Sched::Other => write!(f, "other"),
            Sched::Batch => write!(f, "batch"),
            Sched::Fifo(p) => write!(f, "fifo:{p}"),
            Sched::Rr(p) => write!(f, "rr:{p}"),
        }
    }
}

/// Parses a CPU list as `taskset -c` takes it: `1`, `0,2`, `2-3`, `0,2-3`.
/// Sorted, without repeats.
pub fn parse_cpus(s: &str) -> Result<Vec<usize>, String> {
    let mut cpus = Vec::new();
    for part in s.split(',') {
        let part = part.trim();
        let num = |t: &str| {
            t.trim().parse::<usize>().map_err(|_| {
                format!("{t:?} in {s:?} is not a CPU number (expected a list such as \"1\", \"0,2\" or \"2-3\")")
            })
        };
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                if a > b {
                    return Err(format!("range {part:?} in {s:?} runs backwards"));
                }
                cpus.extend(a..=b);
            }
            None => cpus.push(num(part)?),
        }
    }
    cpus.sort_unstable();
    cpus.dedup();
    Ok(cpus)
}

/// Writes a CPU list back in the short form (`0,2-3`).
pub fn format_cpus(cpus: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < cpus.len() {
        let mut j = i;
        while j + 1 < cpus.len() && cpus[j + 1] == cpus[j] + 1 {
            j += 1;
        }
        out.push(if i == j {
            cpus[i].to_string()
        } else {
            format!("{}-{}", cpus[i], cpus[j])
        });
        i = j + 1;
    }
    out.join(",")
}

/// The CPUs this process may run on (what a child can be given).
pub fn allowed_cpus() -> std::io::Result<Vec<usize>> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; the call fills it.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if r != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok((0..libc::CPU_SETSIZE as usize)
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect())
}

/// Set by the launcher in the environment of a process whose manifest gives it a
/// `sched`: the policy it was started with. A program that would pick its own
/// policy (spiking-core's real-time tick thread) leaves it alone then.
pub const SCHED_ENV: &str = "HIPPONAV_SCHED";

/// Puts the calling thread (only it; Linux policies are per thread) under `s`.
pub fn set_this_thread(s: Sched) -> std::io::Result<()> {
    let (policy, prio) = s.raw();
    let param = libc::sched_param {
        sched_priority: prio,
    };
    // SAFETY: tid 0 is the calling thread; param outlives the call.
    if unsafe { libc::sched_setscheduler(0, policy, &param) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// A real-time thread's policy as asked on a command line (`--rt-sched`): a
/// policy, or `none` (leave it alone).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RtSched(pub Option<Sched>);

impl RtSched {
    /// The clap value parser.
    pub fn parse(s: &str) -> Result<RtSched, String> {
        if s.trim() == "none" {
            return Ok(RtSched(None));
        }
        Sched::parse(s).map(|p| RtSched(Some(p)))
    }

    /// Puts the calling thread, the one that keeps a real-time clock, under the
    /// policy asked for, unless the launcher placed the process
    /// ([`SCHED_ENV`]); returns the policy it runs under (for the run's report).
    /// A policy this user may not give is a warning, not an error: the run goes
    /// on at the normal policy, whose ticks start late on a busy machine.
    pub fn apply_here(self) -> String {
        if let Ok(given) = std::env::var(SCHED_ENV) {
            tracing::info!(policy = %given, "real time: the policy the launcher gave this process");
            return given;
        }
        let Some(s) = self.0 else {
            return "other".into();
        };
        match set_this_thread(s) {
            Ok(()) => {
                tracing::info!(policy = %s, "real time: the clock's thread runs at a real-time policy");
                s.to_string()
            }
            Err(e) => {
                tracing::warn!(
                    policy = %s,
                    "real time: the clock's thread stays at the normal policy ({e}); on a busy \
                     machine its ticks start late. Run as root, with CAP_SYS_NICE or an rtprio \
                     limit, or pass --rt-sched none to silence this"
                );
                "other".into()
            }
        }
    }
}

/// A process's placement, checked: what the launcher applies before `exec`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Placement {
    /// CPUs it may run on (`None`: as the launcher).
    pub cpus: Option<Vec<usize>>,
    /// Its policy (`None`: as the launcher, normally SCHED_OTHER).
    pub sched: Option<Sched>,
}

impl Placement {
    pub fn is_default(&self) -> bool {
        self.cpus.is_none() && self.sched.is_none()
    }

    /// Can this launcher give a child this placement? See [`check_cpus`] and
    /// [`check_sched`].
    pub fn check(&self) -> Result<(), String> {
        if let Some(cpus) = &self.cpus {
            check_cpus(cpus)?;
        }
        if let Some(s) = self.sched {
            check_sched(s)?;
        }
        Ok(())
    }

    /// What a child must do before `exec`, precomputed: the closure it runs
    /// must not allocate (it runs between fork and exec).
    pub fn pre_exec(&self) -> impl Fn() -> std::io::Result<()> + Send + Sync + 'static {
        let set = self.cpus.as_ref().map(|cpus| {
            // SAFETY: a zeroed cpu_set_t is a valid empty set.
            let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
            for &c in cpus {
                unsafe { libc::CPU_SET(c, &mut set) };
            }
            set
        });
        let sched = self.sched.map(Sched::raw);
        move || {
            if let Some(set) = &set {
                // SAFETY: plain syscalls on the calling (child) process.
                if unsafe {
                    libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), set)
                } != 0
                {
                    return Err(std::io::Error::last_os_error());
                }
            }
            if let Some((policy, prio)) = sched {
                let param = libc::sched_param {
                    sched_priority: prio,
                };
                if unsafe { libc::sched_setscheduler(0, policy, &param) } != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        }
    }
}

impl fmt::Display for Placement {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut parts = Vec::new();
        if let Some(c) = &self.cpus {
            parts.push(format!("cpus {}", format_cpus(c)));
        }
        if let Some(s) = self.sched {
            parts.push(format!("sched {s}"));
        }
        write!(f, "{}", parts.join(", "))
    }
}

/// Every CPU must be one the launcher may use (it cannot give a child more).
pub fn check_cpus(cpus: &[usize]) -> Result<(), String> {
    if cpus.is_empty() {
        return Err("an empty CPU list".into());
    }
    let allowed = allowed_cpus().map_err(|e| format!("reading this launcher's CPUs: {e}"))?;
    match cpus.iter().find(|c| !allowed.contains(c)) {
        Some(c) => Err(format!(
            "CPU {c} is not available here (the launcher may use CPUs {})",
            format_cpus(&allowed)
        )),
        None => Ok(()),
    }
}

/// The policy must be permitted to this user; the error says what to change.
pub fn check_sched(s: Sched) -> Result<(), String> {
    probe(s).map_err(|e| {
        let hint = match s.rt_priority() {
            Some(p) if e.raw_os_error() == Some(libc::EPERM) => format!(
                ": this user may not use real-time priority {p}. Run the launcher as root, \
                 give it CAP_SYS_NICE (`setcap cap_sys_nice+ep $(which hipponav)`), or raise \
                 its rtprio limit to {p} (`ulimit -r {p}`; `rtprio` in /etc/security/limits.conf)"
            ),
            _ => String::new(),
        };
        format!("cannot use {s}: {e}{hint}")
    })
}

/// Tries `s` on a thread of its own that ends right after: the same permission
/// check the child's `sched_setscheduler` will meet, without touching the
/// launcher's own threads.
fn probe(s: Sched) -> std::io::Result<()> {
    std::thread::spawn(move || set_this_thread(s))
        .join()
        .unwrap_or_else(|_| Err(std::io::Error::other("the probe thread panicked")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policies_parse_and_print_back() {
        for s in ["other", "batch", "fifo:50", "rr:1", "fifo:99"] {
            assert_eq!(Sched::parse(s).unwrap().to_string(), s);
        }
        assert_eq!(Sched::parse(" fifo : 7 ").unwrap(), Sched::Fifo(7));
        let bad = [
            ("fifo", "needs a real-time priority"),
            ("fifo:0", "from 1 to 99"),
            ("rr:100", "from 1 to 99"),
            ("fifo:high", "from 1 to 99"),
            ("batch:3", "takes no priority"),
            ("idle", "background = true"),
            ("deadline", "expected other, batch, fifo:N or rr:N"),
        ];
        for (s, want) in bad {
            let e = Sched::parse(s).unwrap_err();
            assert!(e.contains(want), "{s}: {e}");
        }
    }

    #[test]
    fn cpu_lists_parse_like_taskset_and_print_short() {
        assert_eq!(parse_cpus("1").unwrap(), vec![1]);
        assert_eq!(parse_cpus("0, 2-4,3").unwrap(), vec![0, 2, 3, 4]);
        assert_eq!(format_cpus(&[0, 2, 3, 4, 7]), "0,2-4,7");
        assert!(parse_cpus("3-1").unwrap_err().contains("backwards"));
        assert!(parse_cpus("1,x").unwrap_err().contains("\"x\""));
        assert!(parse_cpus("").unwrap_err().contains("not a CPU number"));
    }

    #[test]
    fn a_cpu_the_launcher_cannot_use_is_refused_by_name() {
        let allowed = allowed_cpus().unwrap();
        assert!(!allowed.is_empty());
        let ok = Placement {
            cpus: Some(vec![allowed[0]]),
            sched: Some(Sched::Other),
        };
        ok.check().unwrap();
        let missing = allowed.last().unwrap() + 1;
        let e = Placement {
            cpus: Some(vec![missing]),
            sched: None,
        }
        .check()
        .unwrap_err();
        assert!(
            e.contains(&format!("CPU {missing} is not available")),
            "{e}"
        );
        assert!(e.contains(&format_cpus(&allowed)), "{e}");
    }
}

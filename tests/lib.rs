//! Helpers for the system tests in `tests/tests/`: locating the workspace, the
//! reference kit and the built binaries, guarding child processes, running the
//! Python peers, unique bus names and loopback addresses, and running
//! `hipponav launch` with a time limit.
use std::io::{BufRead, BufReader, Read};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Root of the repository (the workspace).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// Alias of [`repo_root`] used by the launch tests.
pub fn repo() -> PathBuf {
    repo_root()
}

/// Result files of the original runs, vendored in `tests/data/reference/<experiment>/`
/// (provenance in tests/data/README.md).
pub fn reference_file(experiment: &str, file: &str) -> PathBuf {
    repo_root()
        .join("tests/data/reference")
        .join(experiment)
        .join(file)
}

/// The cargo target profile dir holding the binaries (`target/debug`): the test
/// executable lives in `<profile>/deps/`.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current_exe");
    let deps = exe.parent().expect("test exe has a parent dir");
    let dir = if deps.file_name().is_some_and(|n| n == "deps") {
        deps.parent().unwrap()
    } else {
        deps
    };
    dir.to_path_buf()
}

/// Path of a workspace binary; a clear failure if it was not built (CI builds
/// every binary before `cargo test`).
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.is_file(),
        "binary {name} not found at {}: build the binaries first (`cargo build --bins`)",
        p.display()
    );
    p
}

/// A child process killed (and reaped) when dropped, so a failing test leaves
/// nothing running.
pub struct Proc(pub Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Proc {
    /// Wait up to `limit` for the child to exit; its exit code (None: still
    /// running, or killed by a signal).
    pub fn wait(&mut self, limit: Duration) -> Option<i32> {
        let t0 = Instant::now();
        while t0.elapsed() < limit {
            if let Ok(Some(s)) = self.0.try_wait() {
                return s.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    /// SIGTERM, then [`Proc::wait`] up to `limit`.
    pub fn terminate(&mut self, limit: Duration) -> Option<i32> {
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        self.wait(limit)
    }
}

/// Spawn `cmd` with stdout piped and read its first line, `listening ADDR` (how
/// robot-emu reports its ephemeral port); the guarded process and the address.
pub fn spawn_listening(cmd: &mut Command) -> (Proc, SocketAddr) {
    let mut child = cmd
        .stdout(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("spawning {cmd:?}: {e}"));
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let child = Proc(child);
    let addr = line
        .trim()
        .strip_prefix("listening ")
        .unwrap_or_else(|| panic!("{cmd:?} said {line:?}"));
    let addr = addr
        .parse()
        .unwrap_or_else(|e| panic!("{cmd:?} said {line:?}: {e}"));
    (child, addr)
}

/// A name unique to this test process and moment (`{tag}{pid}x{nanos}`): iceoryx2
/// robot names and prefixes of concurrent tests must not collide.
pub fn unique(tag: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos();
    format!("{tag}{}x{nanos}", std::process::id())
}

/// A loopback address of this test process's own (`127.a.b.host`, a and b from
/// the pid), for peers whose port is fixed (the SCAMP port 17893).
pub fn loopback_ip(host: u8) -> String {
    let pid = std::process::id();
    format!("127.{}.{}.{host}", 10 + pid % 200, pid / 200 % 250)
}

/// A free UDP address on 127.0.0.1 (bound and released).
pub fn free_udp_addr() -> SocketAddr {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
}

/// A free TCP port on 127.0.0.1 (bound and released), e.g. for a Zenoh endpoint.
pub fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The Python interpreter (`$PYTHON`, default python3) with `modules` importable
/// (comma-separated, as in `import zenoh, rosbags`); fails naming `pip` otherwise.
pub fn python_with(modules: &str, pip: &str) -> String {
    let py = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let o = Command::new(&py)
        .args(["-c", &format!("import {modules}")])
        .output()
        .unwrap_or_else(|e| panic!("cannot run {py}: {e} (set PYTHON=... to the interpreter)"));
    assert!(
        o.status.success(),
        "Python modules {modules} missing for {py}: run `{pip}`\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    py
}

/// A peer a test needs (python3, a Python package, a sibling binary) is missing. In CI
/// (environment variable `CI` set) that fails the test with the install line; outside
/// CI it prints one `SKIP:` line naming what is missing, and the caller returns.
pub fn skip_missing(what: &str, install: &str) {
    if std::env::var_os("CI").is_some() {
        panic!("{what} is missing (required in CI): {install}");
    }
    eprintln!("SKIP: {what} is missing; install it with: {install}");
}

/// A Python script printed `SKIP: ...` (its peer package could not be installed):
/// [`skip_missing`] with that line. True if the caller should return.
pub fn script_skipped(stdout: &str, install: &str) -> bool {
    match stdout.lines().find(|l| l.trim_start().starts_with("SKIP")) {
        Some(line) => {
            skip_missing(line.trim(), install);
            true
        }
        None => false,
    }
}

/// Run `python3 tests/python/SCRIPT ARGS...`; None (see [`skip_missing`]) when there
/// is no python3. Prints the script's stdout; stdout and stderr as text.
pub fn run_python<I, S>(script: &str, args: I) -> Option<(Output, String, String)>
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    if Command::new("python3").arg("--version").output().is_err() {
        skip_missing("python3", "apt-get install python3 python3-pip");
        return None;
    }
    let path = repo_root().join("tests/python").join(script);
    let out = Command::new("python3")
        .arg(&path)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("running python3 {}: {e}", path.display()));
    let (stdout, stderr) = text(&out);
    println!("{stdout}");
    Some((out, stdout, stderr))
}

/// Run a peer script that checks us against an independent implementation
/// ([`run_python`]): it must exit 0 and print "N passed, 0 failed". None when it
/// was skipped (no python3, or its package `install` is missing outside CI).
pub fn run_peer_check<I, S>(script: &str, args: I, install: &str) -> Option<String>
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    let (out, stdout, stderr) = run_python(script, args)?;
    assert!(out.status.success(), "{script} failed:\n{stdout}\n{stderr}");
    if script_skipped(&stdout, install) {
        return None;
    }
    assert!(stdout.contains(" passed, 0 failed"), "{stdout}");
    Some(stdout)
}

/// `hipponav launch ARGS` in the repo root, killed if it outlives `limit`.
pub fn launch(args: &[&str], limit: Duration) -> Output {
    let child = spawn_launch(args);
    wait_output(child, limit)
}

/// `hipponav launch launch/sim-6x6.toml --out OUT` in its own bus namespace
/// (prefix from `tag`), no colour, stdin closed, stdout and stderr piped; the
/// caller adds its `--set`s and starts it.
pub fn sim6x6_launch(out: &Path, tag: &str) -> Command {
    let mut c = Command::new(bin("hipponav"));
    c.args(["launch", "launch/sim-6x6.toml", "--out"])
        .arg(out)
        .env("HIPPONAV_BUS_PREFIX", unique(tag))
        .env("NO_COLOR", "1")
        .current_dir(repo())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

/// `hipponav run --world WORLD --out OUT EXTRA...` (the in-process run; WORLD
/// relative to the repository) in the repository; panics with its stderr if it fails.
pub fn run_in_process(world: &str, out: &Path, extra: &[&std::ffi::OsStr]) {
    let o = Command::new(bin("hipponav"))
        .arg("run")
        .arg("--world")
        .arg(world)
        .arg("--out")
        .arg(out)
        .args(extra)
        .current_dir(repo())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "hipponav run {world}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// `hipponav launch -v ARGS` (verbose: the children's lines are streamed, which
/// the supervisor tests read), stdout and stderr piped.
pub fn spawn_launch(args: &[&str]) -> Child {
    Command::new(bin("hipponav"))
        .args(["launch", "-v"])
        .args(args)
        .current_dir(repo())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawning hipponav launch")
}

/// Collect a child's output, killing it (and failing) past `limit`.
pub fn wait_output(mut child: Child, limit: Duration) -> Output {
    // A pipe the caller took (to watch it live) is simply not collected.
    let out = child.stdout.take();
    let err = child.stderr.take();
    let t_out = std::thread::spawn(move || {
        let mut v = Vec::new();
        if let Some(mut o) = out {
            let _ = o.read_to_end(&mut v);
        }
        v
    });
    let t_err = std::thread::spawn(move || {
        let mut v = Vec::new();
        if let Some(mut e) = err {
            let _ = e.read_to_end(&mut v);
        }
        v
    });
    let t0 = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            let stdout = String::from_utf8_lossy(&t_out.join().unwrap()).into_owned();
            let stderr = String::from_utf8_lossy(&t_err.join().unwrap()).into_owned();
            panic!("hipponav launch still running after {limit:?}\nstdout:\n{stdout}\nstderr:\n{stderr}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Output {
        status,
        stdout: t_out.join().unwrap(),
        stderr: t_err.join().unwrap(),
    }
}

/// stdout and stderr as (lossy) text.
pub fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

pub fn read_json(p: &Path) -> serde_json::Value {
    let t = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("reading {}: {e}", p.display()));
    serde_json::from_str(&t).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// A JSON file as it is now; None while it is missing or half written (the
/// launcher rewrites `launch.json` as the run goes).
pub fn try_read_json(p: &Path) -> Option<serde_json::Value> {
    let t = std::fs::read_to_string(p).ok()?;
    serde_json::from_str(&t).ok()
}

/// The entry of process `name` in a `launch.json` report.
pub fn proc<'a>(report: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    report["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no process {name} in launch.json: {report:#}"))
}

/// Is a process with this pid still alive (and not a zombie of ours)?
pub fn alive(pid: u32) -> bool {
    // /proc/PID/stat state 'Z' means exited but not reaped.
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => s
            .rsplit_once(") ")
            .map(|(_, r)| !r.starts_with('Z'))
            .unwrap_or(false),
        Err(_) => false,
    }
}

/// Wait until `f` holds or fail after `limit`.
pub fn wait_for(what: &str, limit: Duration, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(
            t0.elapsed() < limit,
            "timed out after {limit:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

//! Crash-consistent restarts on launch/sim-6x6.toml (lockstep): a SIGKILL of any one
//! process, with the shipped restart policies, gives byte-identical outputs to the
//! undisturbed run; state that cannot come back fails the run naming what was lost;
//! bad durable state on restart is a clear error; a SIGSTOP hang is found by the
//! watchdog. Also `hipponav chaos` on sim-6x6 (the whole kill matrix).
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::Duration;
use system_tests::*;

const LIMIT: Duration = Duration::from_secs(240);
const MANIFEST: &str = "launch/sim-6x6.toml";
/// Moves take wall-clock time, so that "iteration 8" is mid-run and a kill of the
/// robot can land inside a move (the case of issue 10).
const SLOW: &str = "sim_move_delay_ms=100";

/// Every file a run writes that must not change with a restart.
const FILES: [&str; 6] = nav::output::RESULT_FILES;
const OUTCOME: [&str; 11] = [
    "goal_reached",
    "unachievable",
    "iterations",
    "path",
    "ticks",
    "final_cell",
    "learns",
    "recalls",
    "moves",
    "planner_map",
    "swept_map",
];

struct Launch {
    out: PathBuf,
    ok: bool,
    stdout: String,
    stderr: String,
    report: serde_json::Value,
    fired: bool,
}

fn keep_dir(tag: &str) -> PathBuf {
    tempfile::Builder::new()
        .prefix(&format!("hipponav-crash-{tag}-"))
        .tempdir()
        .unwrap()
        .keep()
}

/// `hipponav launch sim-6x6 --set SLOW ...`; `act(out, pid)` runs on process
/// `target`'s current pid once the planner logs `iteration=N`.
fn launch(tag: &str, sets: &[&str], trigger: Option<(&'static str, u64, Action)>) -> Launch {
    launch_with(tag, &[], sets, trigger)
}

/// [`launch`] with more arguments of `hipponav launch` (`args`).
fn launch_with(
    tag: &str,
    args: &[&str],
    sets: &[&str],
    trigger: Option<(&'static str, u64, Action)>,
) -> Launch {
    let out = keep_dir(tag);
    let mut cmd = Command::new(bin("hipponav"));
    // -v: the trigger and the checks read the children's log lines.
    cmd.args(["launch", "-v", MANIFEST, "--out"])
        .arg(&out)
        .args(args);
    for s in ["process.zenoh-bridge.disabled=true", SLOW]
        .iter()
        .chain(sets)
    {
        cmd.args(["--set", s]);
    }
    let mut child = cmd
        .current_dir(repo())
        .env(
            "HIPPONAV_BUS_PREFIX",
            format!("hcr{}{tag}", std::process::id()),
        )
        .env("NO_COLOR", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let report_path = out.join("launch.json");
    let out2 = out.clone();
    // Owned before the thread: `p` borrows from the caller.
    let mut trigger = trigger.map(|(p, it, f)| (p.to_string(), format!("iteration={it} "), f));
    let t = std::thread::spawn(move || {
        let mut all = String::new();
        let mut fired = false;
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            if line.contains("[global-planner]")
                && trigger
                    .as_ref()
                    .is_some_and(|(_, pat, _)| line.contains(pat.as_str()))
            {
                let (p, _, f) = trigger.take().unwrap();
                let r = read_json(&report_path);
                let pid = proc(&r, &p)["pids"]
                    .as_array()
                    .unwrap()
                    .last()
                    .unwrap()
                    .as_u64()
                    .unwrap() as u32;
                f(&out2, pid);
                fired = true;
            }
            all.push_str(&line);
            all.push('\n');
        }
        (all, fired)
    });
    let o = wait_output(child, LIMIT);
    let (stderr, fired) = t.join().unwrap();
    let report = read_json(&out.join("launch.json"));
    Launch {
        ok: o.status.success(),
        stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
        stderr,
        report,
        out,
        fired,
    }
}

/// What to do to a process (its out dir, its pid) when the trigger fires.
type Action = Box<dyn FnOnce(&Path, u32) + Send>;

fn kill(sig: i32) -> Action {
    Box::new(move |_, pid| unsafe {
        libc::kill(pid as i32, sig);
    })
}

/// The undisturbed run, once per test binary.
fn baseline() -> &'static Launch {
    static L: OnceLock<Launch> = OnceLock::new();
    L.get_or_init(|| {
        let l = launch("base", &[], None);
        assert!(
            l.ok,
            "undisturbed launch failed:\n{}\n{}",
            l.stdout, l.stderr
        );
        l
    })
}

fn summary(out: &Path) -> serde_json::Value {
    read_json(&out.join("summary.json"))
}

/// Every output file and the summary's outcome fields equal the undisturbed run's.
fn same_as_baseline(l: &Launch) {
    same_as(baseline(), l)
}

fn same_as(base: &Launch, l: &Launch) {
    let base = &base.out;
    for f in FILES {
        let a = std::fs::read(base.join(f)).unwrap();
        let b =
            std::fs::read(l.out.join(f)).unwrap_or_else(|e| panic!("{}/{f}: {e}", l.out.display()));
        assert!(
            a == b,
            "{f} differs from the undisturbed run ({} vs {})",
            base.display(),
            l.out.display()
        );
    }
    let (a, b) = (summary(base), summary(&l.out));
    for k in OUTCOME {
        assert_eq!(a[k], b[k], "summary.json {k} differs");
    }
    assert_eq!(b["self_check"]["agree"], true, "{:#}", b["self_check"]);
}

fn assert_restarted_and_same(process: &str, l: &Launch) {
    assert_restarted_and_same_as(baseline(), process, l)
}

fn assert_restarted_and_same_as(base: &Launch, process: &str, l: &Launch) {
    assert!(l.fired, "the trigger line was never seen");
    assert!(
        l.ok,
        "launch failed after a {process} kill:\n{}\n{}",
        l.stdout, l.stderr
    );
    let p = proc(&l.report, process);
    assert_eq!(p["restarts"], 1, "{process}: {p:#}");
    same_as(base, l);
}

#[test]
fn undisturbed_run_passes_its_self_check_and_matches_the_reference() {
    let l = baseline();
    let s = summary(&l.out);
    assert_eq!(s["self_check"]["agree"], true, "{:#}", s["self_check"]);
    assert_eq!(s["self_check"]["mismatches"], 0);
    assert_eq!(s["planner_map"], s["swept_map"]);
    // The in-process run (`hipponav run`) writes the same files.
    let inproc = keep_dir("inproc");
    run_in_process("launch/worlds/test6x6simple.toml", &inproc, &[]);
    for f in FILES {
        let a = std::fs::read(inproc.join(f)).unwrap();
        let b = std::fs::read(l.out.join(f)).unwrap();
        assert!(a == b, "{f}: multi-process differs from in-process");
    }
    let _ = std::fs::remove_dir_all(&inproc);
}

#[test]
fn sigkilled_core_comes_back_from_its_journal_with_the_same_outputs() {
    let l = launch("core", &[], Some(("spiking-core", 8, kill(libc::SIGKILL))));
    assert_restarted_and_same("spiking-core", &l);
    assert!(
        l.stderr.contains("rewinding"),
        "the planner rewinds the run"
    );
    let _ = std::fs::remove_dir_all(&l.out);
}

/// The planner's recovery record (planner_summary.json).
fn recovery(l: &Launch) -> serde_json::Value {
    read_json(&l.out.join("planner_summary.json"))["recovery"].clone()
}

/// One restart handled without a rewind: `count` (a recovery counter) is 1 and
/// the recovery log says `process` restarted and `how` it was handled.
fn assert_recovered_without_rewind(l: &Launch, count: &str, process: &str, how: &str) {
    let r = recovery(l);
    assert_eq!(r["rewinds"], 0, "{r:#}");
    assert_eq!(r[count], 1, "{r:#}");
    let log = r["log"][0].as_str().unwrap_or_default();
    assert!(
        log.contains(&format!("{process} restarted")) && log.contains(how),
        "{r:#}"
    );
    assert!(!l.stderr.contains("rewinding"), "{}", l.stderr);
}

/// A restarted robot-sim is reset where the robot was, with its scan count, and
/// given its commands in flight again: no rewind.
fn assert_reset_without_rewind(l: &Launch) {
    assert_recovered_without_rewind(l, "robot_resets", "robot-sim", "no rewind");
}

/// The robot poses in the run's map.db: how many, and the newest one's cell.
fn poses(out: &Path) -> (u64, Option<(i32, i32)>) {
    let db = store::Store::open_read_only(&out.join("map.db"))
        .unwrap()
        .expect("map.db");
    let last = db.last_pose().unwrap().map(|(_, x, y)| (x, y));
    (db.pose_count().unwrap(), last)
}

#[test]
fn sigkilled_robot_sim_is_reset_where_it_was_without_a_rewind() {
    let l = launch("robot", &[], Some(("robot-sim", 8, kill(libc::SIGKILL))));
    assert_restarted_and_same("robot-sim", &l);
    assert_reset_without_rewind(&l);
    // The new process's poses are stored too: numbered past the old one's, not
    // dropped as repeats of its seqs. So the trail has every move (and the reset)
    // and ends where the robot did.
    let (n, last) = poses(&l.out);
    let (n0, last0) = poses(&baseline().out);
    assert_eq!(last, last0);
    assert!(n > n0, "{n} poses stored, {n0} in the undisturbed run");
    let _ = std::fs::remove_dir_all(&l.out);
}

/// A SpiNNaker board cannot be rewound, so before robot-sim's and the map-store's
/// restarts needed no rewind, killing either ended a board run ("the core has no
/// durable state"); so did a planner kill until spinnaker-link answered rewinds
/// from its history. Now the run goes on to the board run's own outputs.
#[test]
fn robot_sim_map_store_and_planner_restarts_on_a_spinnaker_board_keep_its_outputs() {
    const BOARD: &str = "core=spinnaker-link";
    let base = launch("board-base", &[BOARD], None);
    assert!(base.ok, "undisturbed board launch failed:\n{}", base.stderr);
    let l = launch(
        "board-robot",
        &[BOARD],
        Some(("robot-sim", 8, kill(libc::SIGKILL))),
    );
    assert_restarted_and_same_as(&base, "robot-sim", &l);
    assert_reset_without_rewind(&l);
    let _ = std::fs::remove_dir_all(&l.out);
    let l = launch(
        "board-store",
        &[BOARD],
        Some(("map-store", 8, kill(libc::SIGKILL))),
    );
    assert_restarted_and_same_as(&base, "map-store", &l);
    assert_replayed_without_rewind(&l);
    let _ = std::fs::remove_dir_all(&l.out);
    // A restarted planner rewinds to its checkpoint. The board cannot go back, but
    // spinnaker-link keeps what the board was given and gave since: the replayed
    // iterations' grants are answered from that (their injections checked
    // against it), and the board goes on where it was. It used to refuse ("the
    // core has no durable state") and the run failed.
    let l = launch(
        "board-plan",
        &[BOARD],
        Some(("global-planner", 8, kill(libc::SIGKILL))),
    );
    assert_restarted_and_same_as(&base, "global-planner", &l);
    assert!(
        l.stderr.contains("answered from the link's history")
            && l.stderr.contains("rewind caught up with the board"),
        "no rewind answered by spinnaker-link\n{}",
        l.stderr
    );
    for d in [&base.out, &l.out] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// launch/worlds/dynamic6x6.toml: cells beside the route change at irregular
/// iterations (2 … 24). A rewind puts the simulator back to the checkpoint's scan
/// count, so the replayed iterations see the world as the undisturbed run did; a
/// restarted robot-sim is reset to the scans answered so far. Without the count,
/// a rewound robot-sim (or a restarted one, counting from zero) saw the events at
/// other iterations: `hipponav chaos` on this world gave 4 WRONG rows (a
/// successful run with another map) for kills of the core and of the robot.
#[test]
fn rewinds_on_a_dynamic_world_replay_its_events_at_the_same_iterations() {
    const DYNAMIC: &str = "world=launch/worlds/dynamic6x6.toml";
    let base = launch("dynbase", &[DYNAMIC], None);
    assert!(base.ok, "{}\n{}", base.stdout, base.stderr);
    assert!(
        base.stderr.contains("world event"),
        "the events are applied"
    );
    // The events change the map: a run that ignored them would not pass below.
    let plain = std::fs::read(baseline().out.join("final_map.txt")).unwrap();
    let dynamic = std::fs::read(base.out.join("final_map.txt")).unwrap();
    assert_ne!(plain, dynamic, "the events make a difference");
    for (tag, process, at) in [
        ("dyncore", "spiking-core", 13),
        ("dynrobot", "robot-sim", 13),
    ] {
        let l = launch(tag, &[DYNAMIC], Some((process, at, kill(libc::SIGKILL))));
        assert_restarted_and_same_as(&base, process, &l);
        if process == "robot-sim" {
            assert_reset_without_rewind(&l);
        } else {
            assert!(
                l.stderr.contains("rewinding"),
                "{process}: the run is rewound"
            );
        }
        let _ = std::fs::remove_dir_all(&l.out);
    }
    let _ = std::fs::remove_dir_all(&base.out);
}

/// robot-link + robot-emu, a physical robot: it cannot be carried back to a
/// checkpoint's cell. After a rewind the planner answers the robot commands of
/// the replayed iterations from its log of what the robot did since that
/// checkpoint, instead of sending them again. Without that, a kill in an
/// iteration whose move was made failed the run ("the robot is at cell (3, 1)
/// but the checkpoint has it at (3, 0)"), and so did any map-store restart
/// (`hipponav chaos --set robot=robot-link`: 9 of 18 rows failed, now 4).
#[test]
fn a_rewound_physical_robot_is_not_asked_to_do_its_commands_again() {
    // No move delay: acks lag and kills land after a move, as in the chaos matrix.
    const EMU: [&str; 2] = ["robot=robot-link", "sim_move_delay_ms=0"];
    let base = launch("emubase", &EMU, None);
    assert!(base.ok, "{}\n{}", base.stdout, base.stderr);
    for (tag, process) in [
        ("emucore", "spiking-core"),
        ("emustore", "map-store"),
        ("emuplan", "global-planner"),
    ] {
        // Recorded: the replay follows the rewound run's last timeline.
        let rec = keep_dir(&format!("{tag}-file")).join("run.mcap");
        let l = launch_with(
            tag,
            &["--record", rec.to_str().unwrap()],
            &EMU,
            Some((process, 4, kill(libc::SIGKILL))),
        );
        assert_restarted_and_same_as(&base, process, &l);
        assert_replays_without_a_difference(&rec, process);
        if process == "map-store" {
            // Since the ninth round a store restart needs no rewind at all.
            assert_replayed_without_rewind(&l);
        } else if process == "global-planner" {
            // The robot log on disk: the new planner knows the moves since the
            // checkpoint (without it: "a physical robot cannot be moved back").
            assert!(
                l.stderr.contains("robot log of the previous planner read")
                    && l.stderr.contains("answered from its log"),
                "no replay from the robot log\n{}",
                l.stderr
            );
        } else {
            assert!(
                l.stderr.contains("answered from its log"),
                "{process}: no replay from the robot's log\n{}",
                l.stderr
            );
        }
        let _ = std::fs::remove_dir_all(&l.out);
    }
    // A restarted robot-link reads its journal: its dead reckoning goes on from
    // where the old process left it, and the planner needs no rewind (it used to
    // rewind, to tell the new link where the robot is).
    let rec = keep_dir("emulink-file").join("run.mcap");
    let l = launch_with(
        "emulink",
        &["--record", rec.to_str().unwrap()],
        &EMU,
        Some(("robot-link", 4, kill(libc::SIGKILL))),
    );
    assert_restarted_and_same_as(&base, "robot-link", &l);
    assert_replays_without_a_difference(&rec, "robot-link");
    assert_recovered_without_rewind(&l, "robot_resets", "robot-link", "no rewind");
    assert!(
        l.stderr.contains("journal of the previous life read"),
        "{}",
        l.stderr
    );
    assert_eq!(
        poses(&l.out).1,
        poses(&base.out).1,
        "the pose trail ends where the robot did"
    );
    let _ = std::fs::remove_dir_all(&l.out);
    // A planner killed while a physical move is under way (in this test: the
    // robot-link launches of one binary must not run at once, they claim the same
    // UDP ports). Its log has the move sent and not answered; the next planner
    // sends it again with its old seq, which robot-link answers from its reply
    // cache: the robot moves once, and robot-link is told the cell it is in after
    // it (its poses went on one cell behind when the move was only sent again
    // after the rewind's Reset).
    let slow = [EMU[0], EMU[1], "move_time_ms=600"];
    // Each move takes 600 ms; the kill lands 300 ms into the iteration, past its
    // scan and grant (a few ms), inside its move.
    let mid_move = || -> Action {
        Box::new(|_, pid| {
            std::thread::sleep(Duration::from_millis(300));
            unsafe {
                libc::kill(pid as i32, libc::SIGKILL);
            }
        })
    };
    let l = launch("emumove", &slow, Some(("global-planner", 4, mid_move())));
    assert_restarted_and_same_as(&base, "global-planner", &l);
    assert!(
        l.stderr
            .contains("the command the previous planner left in flight"),
        "the move in flight was not sent again with its seq\n{}",
        l.stderr
    );
    assert_eq!(
        poses(&l.out).1,
        poses(&base.out).1,
        "the pose trail ends where the robot did"
    );
    assert_eq!(
        emu_moves(&l.out),
        emu_moves(&base.out),
        "(moves, bumps) of the robot"
    );
    let _ = std::fs::remove_dir_all(&l.out);
    // The core killed during a move: the robot makes it anyway, so the planner
    // waits for its answer and keeps it, and the rewind answers it from the log.
    // It used to give the move up for the rewind and send it again afterwards:
    // the robot drove it twice (15 moves and a bump into the wall where the
    // undisturbed run has 14 and none).
    let l = launch("emucoremove", &slow, Some(("spiking-core", 6, mid_move())));
    assert_restarted_and_same_as(&base, "spiking-core", &l);
    assert_eq!(
        emu_moves(&l.out),
        emu_moves(&base.out),
        "(moves, bumps) of the robot"
    );
    let _ = std::fs::remove_dir_all(&l.out);
    // robot-link killed during a move, after the byte went out: the new link's
    // journal has the move marked on the wire, so it waits out the rest of the
    // move and answers the planner's resend of that seq as done. The robot
    // drives it once (it used to fail the run: nobody knew whether it had).
    let l = launch("emulinkmove", &slow, Some(("robot-link", 6, mid_move())));
    assert_restarted_and_same_as(&base, "robot-link", &l);
    assert_recovered_without_rewind(
        &l,
        "robot_resets",
        "robot-link",
        "its command in flight sent again",
    );
    assert!(
        l.stderr
            .contains("the previous life's move was on the wire"),
        "{}",
        l.stderr
    );
    assert_eq!(
        emu_moves(&l.out),
        emu_moves(&base.out),
        "(moves, bumps) of the robot"
    );
    assert_eq!(
        poses(&l.out).1,
        poses(&base.out).1,
        "the pose trail ends where the robot did"
    );
    let _ = std::fs::remove_dir_all(&l.out);
    // A journal damaged while robot-link was down: the new link refuses it,
    // naming the file and the line, and the run fails (permanently: a restart
    // would read the same file).
    let l = launch(
        "emulinkbad",
        &EMU,
        Some((
            "robot-link",
            4,
            Box::new(|out: &Path, pid: u32| {
                unsafe { libc::kill(pid as i32, libc::SIGKILL) };
                let j = out.join("robot-link.journal");
                let mut text = std::fs::read_to_string(&j).unwrap();
                text.push_str("r 12 x\n");
                std::fs::write(&j, text).unwrap();
            }),
        )),
    );
    assert!(l.fired && !l.ok, "{}", l.stderr);
    assert!(
        l.stderr.contains("robot-link journal")
            && l.stderr.contains("robot-link.journal, line")
            && l.stderr.contains("expected"),
        "{}",
        l.stderr
    );
    let _ = std::fs::remove_dir_all(&l.out);
    // The same without a journal: whether the robot made the move is not known
    // (no acknowledgement on the wire), so the run fails saying so.
    let bare = [slow[0], slow[1], slow[2], "link_journal=none"];
    let l = launch("emulinkbare", &bare, Some(("robot-link", 6, mid_move())));
    assert!(l.fired && !l.ok, "{}", l.stderr);
    assert!(
        l.stderr
            .contains("restarted without a journal while the move")
            && l.stderr.contains("the robot may or may not have made it"),
        "{}",
        l.stderr
    );
    let _ = std::fs::remove_dir_all(&l.out);
    let _ = std::fs::remove_dir_all(&base.out);
}

/// A recording of a run with restarts holds the rewound stretches twice (and
/// the Resets of the robot): `hipponav replay --check` follows the run's last
/// timeline and finds every message of it again, the final map and weights
/// included. It used to refuse such a recording ("the run was rewound after a
/// restart").
#[test]
fn a_recording_of_a_run_with_restarts_replays_without_a_difference() {
    for (tag, process, it) in [
        ("reccore", "spiking-core", 8),
        ("recsim", "robot-sim", 8),
        ("recplan", "global-planner", 13),
    ] {
        let file = keep_dir(&format!("{tag}-file")).join("run.mcap");
        let l = launch_with(
            tag,
            &["--record", file.to_str().unwrap()],
            &[],
            Some((process, it, kill(libc::SIGKILL))),
        );
        assert_restarted_and_same(process, &l);
        // `record info` says what restarted and how the run recovered.
        let o = Command::new(bin("hipponav"))
            .args(["record", "info"])
            .arg(&file)
            .output()
            .unwrap();
        let info = String::from_utf8_lossy(&o.stdout).into_owned();
        // robot-sim is reset without a rewind; the core and the planner rewind.
        let rewound = info.contains(" rewind(s) (to tick");
        assert!(
            info.contains(&format!("restarts : {process} (2 processes)"))
                && rewound == (process != "robot-sim"),
            "{info}"
        );
        assert_replays_without_a_difference(&file, process);
        let _ = std::fs::remove_dir_all(&l.out);
    }
}

/// `hipponav replay --check` of `file` finds no difference (then its directory
/// is removed).
fn assert_replays_without_a_difference(file: &Path, process: &str) {
    let o = Command::new(bin("hipponav"))
        .arg("replay")
        .arg(file)
        .arg("--check")
        .output()
        .unwrap();
    let say = String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{process}: {say}");
    assert!(say.contains(", 0 differences;"), "{process}: {say}");
    let _ = std::fs::remove_dir_all(file.parent().unwrap());
}

/// (moves, bumps) robot-emu counted: a move driven twice shows here.
fn emu_moves(out: &Path) -> (u64, u64) {
    let log = std::fs::read_to_string(out.join("logs/robot-emu.log")).unwrap();
    robot::emu::logged_motion(&log).unwrap_or_else(|| panic!("no robot-emu stats in\n{log}"))
}

#[test]
fn sigkilled_map_store_loses_no_spike_and_no_update() {
    let l = launch("store", &[], Some(("map-store", 8, kill(libc::SIGKILL))));
    assert_restarted_and_same("map-store", &l);
    assert_replayed_without_rewind(&l);
    // Nor a robot pose: robot-sim sends its recent poses again to a new store
    // (the poses of moves made while it was down were lost before, and so was the
    // start pose in every run: published before the store subscribed).
    assert_eq!(
        poses(&l.out),
        poses(&baseline().out),
        "(poses stored, last cell) against the undisturbed run"
    );
    assert!(
        l.stderr.contains("the poses it may have missed sent again"),
        "{}",
        l.stderr
    );
    let _ = std::fs::remove_dir_all(&l.out);
}

/// A restarted map-store is sent the spike batches it missed on map/replay: no rewind.
fn assert_replayed_without_rewind(l: &Launch) {
    assert_recovered_without_rewind(l, "store_replays", "map-store", "map/replay");
}

#[test]
fn sigkilled_planner_resumes_bit_for_bit() {
    let l = launch(
        "plan",
        &[],
        Some(("global-planner", 8, kill(libc::SIGKILL))),
    );
    assert_restarted_and_same("global-planner", &l);
    assert!(l.stderr.contains("resuming from checkpoint"));
    let _ = std::fs::remove_dir_all(&l.out);
}

#[test]
fn sigstopped_core_is_found_by_the_watchdog_and_restarted() {
    let l = launch(
        "hang",
        &["watchdog_ms=1500"],
        Some(("spiking-core", 8, kill(libc::SIGSTOP))),
    );
    assert!(l.ok, "{}\n{}", l.stdout, l.stderr);
    let p = proc(&l.report, "spiking-core");
    assert_eq!(p["hangs"], 1, "{p:#}");
    assert_eq!(p["restarts"], 1, "{p:#}");
    assert!(l.stdout.contains("hung, killing it"), "{}", l.stdout);
    same_as_baseline(&l);
    let _ = std::fs::remove_dir_all(&l.out);
}

#[test]
fn a_core_whose_journal_is_gone_fails_the_run_naming_what_was_lost() {
    let l = launch(
        "lost",
        &[],
        Some((
            "spiking-core",
            8,
            Box::new(|out: &Path, pid: u32| {
                unsafe { libc::kill(pid as i32, libc::SIGKILL) };
                std::fs::remove_file(out.join("core.journal")).unwrap();
            }),
        )),
    );
    assert!(l.fired);
    assert!(!l.ok, "a run whose core lost its state must not succeed");
    assert!(
        l.stderr.contains("spiking-core lost its state")
            && l.stderr
                .contains("manual resume is possible from checkpoint"),
        "{}",
        l.stderr
    );
    // Not retried into the same outcome: the planner exits EXIT_FATAL once.
    let p = proc(&l.report, "global-planner");
    assert_eq!(p["restarts"], 0, "{p:#}");
    let _ = std::fs::remove_dir_all(&l.out);
}

/// A board keeps no journal: a restarted spinnaker-link fails a lockstep run at
/// once, saying why. It used to wait out three 10 s rewind timeouts, asking
/// whether spiking-core was running; and a rewind sent to a running link was run
/// forward as if it were a grant.
#[test]
fn a_restarted_spinnaker_link_fails_the_run_saying_the_board_is_not_journaled() {
    let l = launch(
        "board",
        &["core=spinnaker-link"],
        Some(("spinnaker-link", 8, kill(libc::SIGKILL))),
    );
    assert!(l.fired);
    assert!(!l.ok, "a run whose board state is lost must not succeed");
    assert!(
        l.stderr.contains("spinnaker-link restarted") && l.stderr.contains("not journaled"),
        "{}",
        l.stderr
    );
    assert!(
        !l.stderr.contains("no answer to the rewind"),
        "{}",
        l.stderr
    );
    let p = proc(&l.report, "global-planner");
    assert_eq!(p["restarts"], 0, "fatal, not retried: {p:#}");
    let _ = std::fs::remove_dir_all(&l.out);
}

#[test]
fn a_garbage_journal_on_restart_is_an_error_naming_the_file() {
    let l = launch(
        "garbage",
        &[],
        Some((
            "spiking-core",
            8,
            Box::new(|out: &Path, pid: u32| {
                unsafe { libc::kill(pid as i32, libc::SIGKILL) };
                std::fs::write(out.join("core.journal"), b"\x00\x01garbage\n").unwrap();
            }),
        )),
    );
    assert!(!l.ok);
    assert!(
        l.stderr.contains("core.journal") && l.stderr.contains("not a core journal"),
        "{}",
        l.stderr
    );
    let _ = std::fs::remove_dir_all(&l.out);
}

#[test]
fn a_garbage_database_on_map_store_restart_is_an_error_naming_the_file() {
    let l = launch(
        "baddb",
        &[],
        Some((
            "map-store",
            8,
            Box::new(|out: &Path, pid: u32| {
                unsafe { libc::kill(pid as i32, libc::SIGKILL) };
                for f in ["map.db-wal", "map.db-shm"] {
                    let _ = std::fs::remove_file(out.join(f));
                }
                std::fs::write(out.join("map.db"), vec![0x5au8; 8192]).unwrap();
            }),
        )),
    );
    assert!(!l.ok);
    assert!(l.stderr.contains("map.db"), "{}", l.stderr);
    let _ = std::fs::remove_dir_all(&l.out);
}

/// `hipponav chaos` on sim-6x6: every row is `same` or a failure that says why; none
/// is a success with different outputs.
#[test]
fn chaos_matrix_on_sim_6x6_has_no_wrong_success() {
    let out = keep_dir("chaos");
    let o = Command::new(bin("hipponav"))
        .args([
            "chaos",
            MANIFEST,
            "--set",
            "process.zenoh-bridge.disabled=true",
            "--set",
            "sim_move_delay_ms=20",
            "--set",
            "watchdog_ms=1500",
            "--replay",
            "--out",
        ])
        .arg(&out)
        .current_dir(repo())
        .env("NO_COLOR", "1")
        .output()
        .unwrap();
    let (stdout, stderr) = text(&o);
    assert!(
        o.status.success(),
        "chaos found a wrong success:\n{stdout}\n{stderr}"
    );
    let j = read_json(&out.join("chaos.json"));
    let rows = j["rows"].as_array().unwrap();
    assert!(rows.len() >= 4 * 4, "{}", rows.len());
    for r in rows {
        assert_ne!(r["verdict"], "WRONG", "{r:#}");
        // Every single-process SIGKILL / SIGSTOP in lockstep recovers exactly,
        // and its recording replays message for message.
        assert_eq!(r["verdict"], "same", "{r:#}\n{stdout}");
        if r["process"] != "recorder" {
            assert!(
                r["replay"]
                    .as_str()
                    .is_some_and(|s| s.ends_with("messages, 0 differences")),
                "{r:#}"
            );
        }
    }
    println!("{stdout}");
    let _ = std::fs::remove_dir_all(&out);
}

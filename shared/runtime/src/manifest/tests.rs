use super::*;

fn bins() -> BinSearch {
    BinSearch {
        dirs: vec![],
        allow_missing: true,
    }
}

fn parse(text: &str) -> Manifest {
    Manifest::parse(text, Path::new("launch/test.toml")).unwrap()
}

const SIM: &str = r#"
robot_id = "r7"
clock = "lockstep"
out = "out/x"
main = "planner"

[vars]
world = "{manifest_dir}/worlds/w.toml"
store = "{out}/map.db"
sensing = "world"

[roles]
core = "spiking-core"
robot = "robot-sim"

[process.spiking-core]
role = "core"
args = ["--robot", "{robot}", "--clock", "{clock}"]
ready = { kind = "line", pattern = "READY" }

[process.spinnaker-link]
role = "core"
after = ["board-emu"]

[process.board-emu]
with = "spinnaker-link"

[process.robot-sim]
role = "robot"
args = ["--world", "{world}"]

[process.robot-link]
role = "robot"
vars = { sensing = "scan" }

[process.map-store]
args = ["--store", "{store}"]
restart = { policy = "on-failure", max = 2, backoff_ms = 100 }

[process.planner]
binary = "global-planner"
after = ["core", "robot", "map-store"]
"#;

#[test]
fn resolves_roles_order_and_variables() {
    let plan = parse(SIM)
        .resolve(Some(Path::new("/tmp/o")), &bins())
        .unwrap();
    let names: Vec<&str> = plan.processes.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["map-store", "robot-sim", "spiking-core", "planner"]);
    let core = plan.process("spiking-core").unwrap();
    assert_eq!(core.args, ["--robot", "r7", "--clock", "lockstep"]);
    assert_eq!(
        core.ready,
        Readiness::Line {
            pattern: "READY".into(),
            stream: None,
            timeout: Duration::from_secs(30)
        }
    );
    assert_eq!(
        plan.process("map-store").unwrap().args,
        ["--store", "/tmp/o/map.db"]
    );
    let world = &plan.process("robot-sim").unwrap().args[1];
    assert!(
        world.ends_with("launch/worlds/w.toml") && world.starts_with('/'),
        "{world}"
    );
    let planner = plan.process("planner").unwrap();
    assert_eq!(planner.binary, "global-planner");
    assert_eq!(planner.after, ["spiking-core", "robot-sim", "map-store"]);
    assert_eq!(plan.main.as_deref(), Some("planner"));
    let r = &plan.process("map-store").unwrap().restart;
    assert_eq!((r.policy, r.max), (RestartPolicy::OnFailure, 2));
    assert_eq!(r.delay(1), Duration::from_millis(100));
    assert_eq!(r.delay(3), Duration::from_millis(400));
}

#[test]
fn set_swaps_a_role_and_brings_companions() {
    let mut m = parse(SIM);
    m.set("core=spinnaker-link").unwrap();
    m.set("robot=robot-link").unwrap();
    m.set("robot_id=r9").unwrap();
    m.set("world=/w.toml").unwrap();
    let plan = m.resolve(None, &bins()).unwrap();
    let names: Vec<&str> = plan.processes.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "board-emu",
            "map-store",
            "robot-link",
            "spinnaker-link",
            "planner"
        ]
    );
    assert_eq!(plan.robot_id, "r9");
    assert_eq!(plan.vars["world"], "/w.toml");
    // robot-link brings its planner rules...
    assert_eq!(plan.vars["sensing"], "scan");
    // ...unless --set says otherwise; robot-sim leaves the default.
    m.set("sensing=other").unwrap();
    assert_eq!(m.resolve(None, &bins()).unwrap().vars["sensing"], "other");
    assert_eq!(
        parse(SIM).resolve(None, &bins()).unwrap().vars["sensing"],
        "world"
    );
}

fn err_of(text: &str, sets: &[&str]) -> String {
    let mut m = match Manifest::parse(text, Path::new("launch/test.toml")) {
        Ok(m) => m,
        Err(e) => return e.to_string(),
    };
    for s in sets {
        if let Err(e) = m.set(s) {
            return e.to_string();
        }
    }
    m.resolve(None, &bins()).unwrap_err().to_string()
}

#[test]
fn errors_name_file_key_and_expectation() {
    let e = err_of(SIM, &["core=nonesuch"]);
    assert!(
        e.starts_with("launch/test.toml: roles.core: no process \"nonesuch\""),
        "{e}"
    );
    assert!(e.contains("spiking-core, spinnaker-link"), "{e}");

    let e = err_of(SIM, &["core=robot-sim"]);
    assert!(
        e.contains("roles.core: process \"robot-sim\" fills role \"robot\""),
        "{e}"
    );

    let e = err_of(SIM, &["colour=red"]);
    assert!(
        e.contains("--set colour=red: unknown key \"colour\""),
        "{e}"
    );

    let e = err_of(&SIM.replace("\"{world}\"", "\"{wrld}\""), &[]);
    assert!(
        e.contains("process.robot-sim.args[1]: unknown variable {wrld}"),
        "{e}"
    );
    assert!(e.contains("known: "), "{e}");

    let e = err_of(
        &SIM.replace(
            "after = [\"core\", \"robot\", \"map-store\"]",
            "after = [\"core\", \"mapstore\"]",
        ),
        &[],
    );
    assert!(
        e.contains("process.planner.after[1]: unknown process or role \"mapstore\""),
        "{e}"
    );

    let e = err_of(&SIM.replace("aft", "aftr"), &[]);
    assert!(e.starts_with("launch/test.toml: process."), "{e}");
    assert!(e.contains("unknown field `aftrer`"), "{e}");

    let e = err_of(
        &SIM.replace("policy = \"on-failure\"", "policy = \"sometimes\""),
        &[],
    );
    assert!(
        e.contains("process.map-store.restart.policy: line ")
            && e.contains(
                "unknown variant `sometimes`, expected one of `never`, `on-failure`, `always`"
            ),
        "{e}"
    );
    let e = err_of(
        &SIM.replace("kind = \"line\", pattern", "kind = \"lines\", pattern"),
        &[],
    );
    assert!(
        e.contains("process.spiking-core.ready.kind: line ")
            && e.contains(
                "unknown variant `lines`, expected one of `none`, `status`, `line`, `delay`"
            ),
        "{e}"
    );

    let e = err_of(
        &SIM.replace("kind = \"line\", pattern = \"READY\"", "kind = \"line\""),
        &[],
    );
    assert!(
        e.contains("process.spiking-core.ready: line ") && e.contains("missing field `pattern`"),
        "{e}"
    );

    let e = err_of(SIM, &["robot_id=a/b"]);
    assert!(e.contains("robot_id: robot id \"a/b\""), "{e}");

    let e = err_of(
        &SIM.replace("clock = \"lockstep\"", "clock = \"fast\""),
        &[],
    );
    assert!(
        e.contains(": clock: line ") && e.contains("lockstep") && e.contains("realtime"),
        "{e}"
    );
}

#[test]
fn extends_merges_tables_and_names_the_file_of_a_mistake() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("base")).unwrap();
    std::fs::write(
        dir.path().join("base/sim.toml"),
        "clock = \"lockstep\"\n[vars]\nworld = \"a.toml\"\nspeed = \"1\"\n\
         [process.a]\nargs = [\"{world}\"]\nready = { kind = \"status\" }\n[process.b]\n",
    )
    .unwrap();
    let top = dir.path().join("six.toml");
    std::fs::write(
        &top,
        "extends = [\"base/sim.toml\"]\n[vars]\nworld = \"b.toml\"\n[process.b]\ndisabled = true\n",
    )
    .unwrap();
    let m = Manifest::load(&top).unwrap();
    assert_eq!(m.vars["world"], "b.toml");
    assert_eq!(m.vars["speed"], "1");
    assert_eq!(
        m.processes["a"].ready,
        ReadyDef::Status { timeout_ms: 30_000 }
    );
    assert!(m.processes["b"].disabled);
    assert_eq!(m.path, top);

    std::fs::write(
        dir.path().join("base/sim.toml"),
        "[process.a]\nrestart = { policy = \"later\" }\n",
    )
    .unwrap();
    let e = Manifest::load(&top).unwrap_err().to_string();
    assert!(
        e.contains("base/sim.toml: process.a.restart.policy: line 2: unknown variant `later`"),
        "{e}"
    );

    std::fs::write(
        dir.path().join("base/sim.toml"),
        "extends = [\"../six.toml\"]\n",
    )
    .unwrap();
    let e = Manifest::load(&top).unwrap_err().to_string();
    assert!(e.contains("extends: cycle: "), "{e}");

    std::fs::write(&top, "extends = [\"nope.toml\"]\n").unwrap();
    let e = Manifest::load(&top).unwrap_err().to_string();
    assert!(e.contains("six.toml: extends[0]: no manifest at "), "{e}");
}

#[test]
fn cycles_are_reported_with_their_path() {
    let text = r#"
[process.a]
after = ["b"]
[process.b]
after = ["c"]
[process.c]
after = ["a"]
[process.d]
"#;
    let e = err_of(text, &[]);
    assert!(e.contains("cycle in `after`: a -> b -> c -> a"), "{e}");
    let e = err_of("[vars]\nx = \"{y}\"\ny = \"{x}\"\n[process.a]\n", &[]);
    assert!(e.contains("cycle: x -> y -> x"), "{e}");
}

#[test]
fn missing_binary_is_named() {
    let m = parse("[process.a]\nbinary = \"no-such-binary-hipponav\"\n");
    let e = m
        .resolve(
            None,
            &BinSearch {
                dirs: vec!["/nonexistent".into()],
                allow_missing: false,
            },
        )
        .unwrap_err();
    let e = e.to_string();
    assert!(e.contains("process.a.binary: binary \"no-such-binary-hipponav\" not found in /nonexistent or PATH"), "{e}");
    // Bare names are found on PATH.
    let m = parse("[process.a]\nbinary = \"sh\"\n");
    let plan = m.resolve(None, &BinSearch::default()).unwrap();
    assert!(plan.processes[0].program.is_absolute());
}

#[test]
fn substitution_handles_braces() {
    let mut v = BTreeMap::new();
    v.insert("a".to_string(), "X".to_string());
    assert_eq!(substitute("{a}-{{a}}-{a}", &v).unwrap(), "X-{a}-X");
    assert!(substitute("{a", &v).unwrap_err().contains("unclosed"));
    assert!(substitute("a}", &v).unwrap_err().contains("stray"));
    assert_eq!(substitute("é{a}ü", &v).unwrap(), "éXü");
}

#[test]
fn inactive_dependency_and_main_are_errors() {
    let e = err_of(
        &SIM.replace("[process.planner]", "[process.planner]\n# x")
            .replace("\"map-store\"]", "\"robot-link\"]"),
        &[],
    );
    assert!(
        e.contains("process.planner.after[2]: \"robot-link\" is not active"),
        "{e}"
    );
    let e = err_of(SIM, &["main=robot-link"]);
    assert!(
        e.contains("main: process \"robot-link\" is not active"),
        "{e}"
    );
}

/// The resolved `planner` of a manifest.
fn planner(m: &Manifest) -> ProcSpec {
    m.resolve(None, &bins())
        .unwrap()
        .processes
        .into_iter()
        .find(|p| p.name == "planner")
        .unwrap()
}

#[test]
fn background_is_read_from_the_manifest_and_settable() {
    let mut m = parse(SIM);
    assert!(!planner(&m).background);
    m.set("process.planner.background=true").unwrap();
    assert!(planner(&m).background);
    let e = m
        .set("process.planner.background=low")
        .unwrap_err()
        .to_string();
    assert!(e.contains("process.planner.background"), "{e}");
    let e = Manifest::parse("[process.a]\nbackground = 1\n", Path::new("t.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("process.a.background"), "{e}");
}

#[test]
fn cpus_and_sched_are_read_substituted_settable_and_checked() {
    use crate::placement::{allowed_cpus, Sched};
    let cpu = allowed_cpus().unwrap()[0];
    let mut m = parse(&SIM.replace(
        "[process.planner]",
        "[process.planner]\ncpus = \"{planner_cpus}\"\nsched = \"other\"",
    ));
    m.set(&format!("vars.planner_cpus={cpu}")).unwrap();
    let p = planner(&m);
    assert_eq!(p.placement.cpus, Some(vec![cpu]));
    assert_eq!(p.placement.sched, Some(Sched::Other));
    m.set("process.planner.sched=batch").unwrap();
    assert_eq!(planner(&m).placement.sched, Some(Sched::Batch));
    // An empty value is "as the launcher".
    m.set("process.planner.cpus=").unwrap();
    m.set("process.planner.sched=").unwrap();
    assert!(planner(&m).placement.is_default());

    let e = err_of(SIM, &["process.planner.sched=fifo"]);
    assert!(
        e.starts_with(
            "launch/test.toml: process.planner.sched: \"fifo\" needs a real-time priority"
        ),
        "{e}"
    );
    let e = err_of(SIM, &["process.planner.cpus=1-0"]);
    assert!(e.contains("process.planner.cpus: range \"1-0\""), "{e}");
    let e = err_of(SIM, &["process.planner.cpus=4096"]);
    assert!(
        e.contains("process.planner.cpus: CPU 4096 is not available here"),
        "{e}"
    );
    let e = err_of(
        SIM,
        &[
            "process.planner.background=true",
            "process.planner.sched=batch",
        ],
    );
    assert!(
        e.contains("process.planner.sched: set together with `background = true`"),
        "{e}"
    );
    let e = Manifest::parse("[process.a]\ncpus = [1]\n", Path::new("t.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("process.a.cpus"), "{e}");
}

/// A real-time policy is checked against what this user may do before anything
/// starts: granted (root, CAP_SYS_NICE, an rtprio limit), or refused with the
/// ways to get it.
#[test]
fn a_real_time_policy_is_granted_or_refused_before_the_start() {
    let permitted = crate::placement::check_sched(crate::placement::Sched::Fifo(10)).is_ok();
    let mut m = parse(SIM);
    m.set("process.planner.sched=fifo:10").unwrap();
    match m.resolve(None, &bins()) {
        Ok(plan) => {
            assert!(permitted, "resolved although the probe was refused");
            let p = plan.processes.iter().find(|p| p.name == "planner").unwrap();
            assert_eq!(p.placement.sched, Some(crate::placement::Sched::Fifo(10)));
        }
        Err(e) => {
            assert!(!permitted, "refused although the probe passed: {e}");
            let e = e.to_string();
            assert!(
                e.contains("process.planner.sched: cannot use fifo:10"),
                "{e}"
            );
            assert!(e.contains("ulimit -r 10"), "{e}");
        }
    }
}

#[test]
fn early_start_is_read_from_the_manifest_and_settable() {
    let mut m = parse(SIM);
    assert!(!planner(&m).early);
    m.set("process.planner.early=true").unwrap();
    let p = planner(&m);
    assert!(p.early);
    assert!(
        !p.after.is_empty(),
        "an early process still has its dependencies"
    );
    let e = m.set("process.planner.early=soon").unwrap_err().to_string();
    assert!(e.contains("process.planner.early"), "{e}");
    let e = Manifest::parse("[process.a]\nearly = \"yes\"\n", Path::new("t.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("process.a.early"), "{e}");
}

//! Several robots (docs/fleet.md): `hipponav fleet` runs each robot as its own
//! launch (spiking-core, robot-sim, map-store, global-planner, zenoh-bridge) on
//! fleet16x16, then merges their memories. The joint map must be the cell-by-cell
//! union of the robots' own maps (the documented rule), the joint memory's sweep
//! must be the joint map, and the result must be the same when the robots run in
//! separate iceoryx2 namespaces joined only through Zenoh.
use experiment::fleet::combine;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::Duration;
use system_tests::{bin, free_tcp_port, repo, text, wait_output};

fn hipponav(args: &[&str]) -> Output {
    let child = Command::new(bin("hipponav"))
        .args(args)
        .current_dir(repo())
        .env("NO_COLOR", "1")
        .env_remove("HIPPONAV_BUS_PREFIX")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawning hipponav");
    wait_output(child, Duration::from_secs(600))
}

fn map(p: &Path) -> (Vec<u8>, u32, u32) {
    let t = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    nav::output::parse_map(&t, &p.display().to_string()).unwrap()
}

fn weights(p: &Path) -> Vec<(u32, u32, f64)> {
    let t = std::fs::read_to_string(p).unwrap();
    nav::output::parse_weights(&t, &p.display().to_string()).unwrap()
}

/// Run the fleet; check the joint memory against the robots' own launch outputs;
/// return the joint map.
fn fleet(robots: &str, domains: &str, out: &Path) -> Vec<u8> {
    let port = free_tcp_port().to_string();
    let o = hipponav(&[
        "fleet",
        "launch/fleet-16x16.toml",
        "--robots",
        robots,
        "--domains",
        domains,
        "--zenoh-port",
        &port,
        "--out",
        out.to_str().unwrap(),
    ]);
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "stdout:\n{so}\nstderr:\n{se}");
    let joint_dir = out.join("joint");
    let (joint, w, h) = map(&joint_dir.join("final_map.txt"));
    assert_eq!((w, h), (16, 16));
    // Each robot's own map: what its map-store wrote in its launch directory
    // (in `separate` mode the merge never read these: it swept the weights that
    // came over Zenoh, and must still agree with them).
    let ids: Vec<&str> = robots.split(',').collect();
    let own: Vec<Vec<u8>> = ids
        .iter()
        .map(|r| map(&out.join(r).join("final_map.txt")).0)
        .collect();
    for (r, m) in ids.iter().zip(&own) {
        let beside = map(&joint_dir.join("robots").join(r).join("final_map.txt")).0;
        assert_eq!(&beside, m, "{r}: the map beside the joint one is its own");
        assert!(joint_dir
            .join("robots")
            .join(r)
            .join("final_map.png")
            .is_file());
    }
    for i in 0..joint.len() {
        let want = own.iter().fold(0, |a, m| combine(a, m[i]));
        assert_eq!(
            joint[i],
            want,
            "position {}: robots {:?}",
            i + 1,
            own.iter().map(|m| m[i]).collect::<Vec<_>>()
        );
    }
    // The joint memory, swept on a fresh network, reads back as the joint map.
    let (swept, _) = experiment::core::sweep(
        16,
        16,
        brain::Decoder::GateLevel,
        &weights(&joint_dir.join("final_w.txt")),
    )
    .unwrap();
    assert_eq!(swept, joint, "sweep of the joint weights");
    let js: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(joint_dir.join("merge.json")).unwrap())
            .unwrap();
    assert_eq!(js["joint_sweep_equals_merged_map"], true);
    assert!(joint_dir.join("final_map.png").is_file());
    // More robots from other corners know more than any one of them.
    let known = |m: &[u8]| m.iter().filter(|&&s| s != 0).count();
    assert!(known(&joint) > own.iter().map(|m| known(m)).max().unwrap());
    joint
}

#[test]
fn two_robots_joint_memory_same_in_shared_and_zenoh_joined_domains() {
    let d = tempfile::tempdir().unwrap();
    let a = fleet("r1,r2", "shared", &d.path().join("shared"));
    let b = fleet("r1,r2", "separate", &d.path().join("separate"));
    assert_eq!(
        a, b,
        "separate bus domains joined by Zenoh give the same joint map"
    );
}

#[test]
fn four_robots_joint_memory_same_in_shared_and_zenoh_joined_domains() {
    let d = tempfile::tempdir().unwrap();
    let a = fleet("r1,r2,r3,r4", "shared", &d.path().join("shared"));
    let b = fleet("r1,r2,r3,r4", "separate", &d.path().join("separate"));
    assert_eq!(a, b);
    let s = std::fs::read_to_string(d.path().join("separate/joint/final_w.txt")).unwrap();
    let t = std::fs::read_to_string(d.path().join("shared/joint/final_w.txt")).unwrap();
    assert_eq!(
        weights(Path::new(&d.path().join("separate/joint/final_w.txt"))).len(),
        8 * 256
    );
    assert_eq!(s, t, "the same joint weights whichever way they travelled");
}

/// Breadth-first start → goal distance on the true world.
fn bfs(w: &vocab::World) -> Option<usize> {
    let mut dist = std::collections::HashMap::from([(w.start, 0usize)]);
    let mut q = std::collections::VecDeque::from([w.start]);
    while let Some(c) = q.pop_front() {
        if c == w.goal {
            return dist.get(&c).copied();
        }
        for h in vocab::Heading::ALL {
            if let Some(n) = w.neighbour(c, h) {
                if !w.is_obstacle(n) && !dist.contains_key(&n) {
                    dist.insert(n, dist[&c] + 1);
                    q.push_back(n);
                }
            }
        }
    }
    None
}

#[test]
fn the_joint_memory_guides_a_wavefront_robot_along_a_shortest_path() {
    // The shared map of the paper's §5: the fleet's joint memory loaded into a
    // wavefront run (`--memory`, docs/wavefront.md) from r3's start.
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("f");
    fleet("r1,r2,r3,r4", "shared", &out);
    let world = out.join("r3/world.toml");
    let run = |tag: &str, memory: Option<&Path>| {
        let od = d.path().join(tag);
        let mut args = vec![
            "run".to_string(),
            "--world".into(),
            world.display().to_string(),
            "--planner".into(),
            "wavefront".into(),
            "--out".into(),
            od.display().to_string(),
            "-q".into(),
            "--no-spikes".into(),
        ];
        if let Some(m) = memory {
            args.extend(["--memory".into(), m.display().to_string()]);
        }
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = hipponav(&a);
        assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(od.join("summary.json")).unwrap())
                .unwrap();
        s["path"].as_array().unwrap().len() - 1
    };
    let alone = run("alone", None);
    let shared = run("shared", Some(&out.join("joint/final_w.txt")));
    let shortest = bfs(&vocab::World::load(&world).unwrap()).unwrap();
    assert_eq!(shared, shortest, "with the joint memory: a shortest path");
    assert!(
        alone >= shared,
        "alone {alone} moves, with the joint memory {shared}"
    );
}

fn fails_with(args: &[&str], code: i32, needle: &str) {
    let o = hipponav(args);
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(code), "stdout:\n{so}\nstderr:\n{se}");
    assert!(se.contains(needle), "expected `{needle}` in stderr:\n{se}");
}

#[test]
fn bad_fleets_and_merges_are_refused_naming_the_item() {
    let d = tempfile::tempdir().unwrap();
    let grid = "grid = \"\"\"\nS...\n.#..\n....\n...G\n\"\"\"\n";
    let world = |name: &str, starts: &str| {
        let p = d.path().join(name);
        std::fs::write(&p, format!("{grid}[starts]\n{starts}")).unwrap();
        p.display().to_string()
    };
    let out = d.path().join("out").display().to_string();
    let overlap = world("overlap.toml", "r2 = [3, 0]\nr3 = [3, 0]\n");
    fails_with(
        &[
            "fleet",
            "launch/fleet-16x16.toml",
            "--world",
            &overlap,
            "--out",
            &out,
        ],
        78,
        "field `starts.r3`: (3, 0) is also the start of r2: starts must not overlap",
    );
    let outside = world("outside.toml", "r2 = [4, 0]\n");
    fails_with(
        &[
            "fleet",
            "launch/fleet-16x16.toml",
            "--world",
            &outside,
            "--out",
            &out,
        ],
        78,
        "field `starts.r2`: (4, 0) is outside the 4×4 grid",
    );
    let on_s = world("on_s.toml", "r2 = [0, 0]\n");
    fails_with(
        &[
            "fleet",
            "launch/fleet-16x16.toml",
            "--world",
            &on_s,
            "--out",
            &out,
        ],
        78,
        "field `starts.r2`: (0, 0) is also the start of r1 (S)",
    );
    let two = world("two.toml", "r2 = [3, 0]\n");
    fails_with(
        &[
            "fleet",
            "launch/fleet-16x16.toml",
            "--world",
            &two,
            "--robots",
            "r1,r2,r3",
            "--out",
            &out,
        ],
        78,
        "no start for robot r3",
    );
    // The pre-flight refused before anything ran: no robot directory was made.
    assert!(!d.path().join("out/r1").exists());

    // Merging memories of different grids: the second run is named.
    let mk = |name: &str, w: u32, h: u32| {
        let p = d.path().join(name);
        std::fs::create_dir_all(&p).unwrap();
        let m = vec![0u8; (w * h) as usize];
        std::fs::write(p.join("final_map.txt"), nav::output::format_map(&m, w, h)).unwrap();
        std::fs::write(p.join("final_w.txt"), "[]").unwrap();
        p.display().to_string()
    };
    let a = mk("run16", 16, 16);
    let b = mk("run8", 8, 8);
    let mo = d.path().join("merged").display().to_string();
    fails_with(
        &["merge", &a, &b, "--out", &mo],
        78,
        "run8: grid is 8×8, but run16 is 16×16: memories of different grids cannot be merged",
    );
    // A run directory whose map is not the sweep of its weights is refused.
    let p = d.path().join("run16/final_map.txt");
    let mut m = vec![0u8; 256];
    m[0] = 5;
    std::fs::write(&p, nav::output::format_map(&m, 16, 16)).unwrap();
    fails_with(
        &["merge", &a, "--out", &mo],
        78,
        "final_map.txt is not the sweep of final_w.txt (position 1",
    );
}

#[test]
fn merge_command_reproduces_the_fleets_joint_memory() {
    // Two single-robot runs (hipponav run, in process) of the fleet world's robots,
    // merged by `hipponav merge`: the same joint memory as the checks above demand.
    let d = tempfile::tempdir().unwrap();
    let w = vocab::World::load(&repo().join("launch/worlds/fleet16x16.toml")).unwrap();
    let mut dirs = Vec::new();
    for r in ["r1", "r3"] {
        let wf = d.path().join(format!("{r}.toml"));
        std::fs::write(&wf, w.for_robot(r).unwrap().to_toml()).unwrap();
        let od = d.path().join(r);
        let o = hipponav(&[
            "run",
            "--world",
            wf.to_str().unwrap(),
            "--out",
            od.to_str().unwrap(),
            "-q",
            "--no-spikes",
        ]);
        assert!(matches!(o.status.code(), Some(0 | 2)), "{:?}", text(&o));
        dirs.push(od.display().to_string());
    }
    let mo = d.path().join("joint");
    let o = hipponav(&["merge", &dirs[0], &dirs[1], "--out", mo.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    let (joint, _, _) = map(&mo.join("final_map.txt"));
    let a = map(&Path::new(&dirs[0]).join("final_map.txt")).0;
    let b = map(&Path::new(&dirs[1]).join("final_map.txt")).0;
    for i in 0..joint.len() {
        assert_eq!(joint[i], combine(a[i], b[i]));
    }
    // The joint memory is itself a run directory: merging it again changes nothing.
    let again = d.path().join("again");
    let o = hipponav(&[
        "merge",
        mo.to_str().unwrap(),
        &dirs[0],
        "--out",
        again.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    assert_eq!(map(&again.join("final_map.txt")).0, joint);
}

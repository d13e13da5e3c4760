//! ros2-bridge: hipponav's map, pose, path, tf and status as ROS 2 topics over
//! Zenoh, wire-compatible with rmw_zenoh (docs/ros2.md). Started by `hipponav
//! launch` when the manifest's `[ros2] enabled = true`.
use anyhow::Context;
use bus::{wait_any, Bus, Waitable};
use clap::Parser;
use protocol::{topics, ServiceState, Status};
use ros2::msg::Time;
use ros2::node::{Node, NodeConfig};
use ros2_bridge::{MapModel, RobotTopics};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

const SERVICE: &str = "ros2-bridge";

/// Publish one robot's map, pose, path, tf and status to a ROS 2 graph.
///
/// Connects (as a Zenoh client, never listening) to the ROS 2 router, e.g.
/// `ros2 run rmw_zenoh_cpp rmw_zenohd` on tcp/localhost:7447, and publishes
/// /<prefix>/<robot>/{map,map_states,pose,path,status} and /tf in rmw_zenoh's
/// wire format. Nothing is accepted from ROS: remote publishers cannot command
/// the robot.
#[derive(Parser, Debug)]
#[command(name = "ros2-bridge", version, about, long_about)]
struct Args {
    /// Robot id (a ROS name part: letters, digits, '_').
    #[arg(long, env = "HIPPONAV_ROBOT", default_value = "r1")]
    robot: String,
    /// World file (grid size, start and goal of the map).
    #[arg(long)]
    world: std::path::PathBuf,
    /// ROS_DOMAIN_ID, 0..=232.
    #[arg(long, default_value_t = 0)]
    domain_id: u32,
    /// Zenoh endpoint of the ROS 2 router.
    #[arg(long, default_value = "tcp/localhost:7447")]
    router: String,
    /// Topic prefix: topics are /<prefix>/<robot>/...
    #[arg(long, default_value = "hipponav")]
    prefix: String,
    /// After the stop request, keep publishing and serving the map cache this many
    /// ms (within the launcher's grace period), so viewers catch the final state.
    #[arg(long, default_value_t = 0)]
    linger_ms: u64,
    /// Log counters every N seconds (0: only at exit).
    #[arg(long, default_value_t = 10)]
    stats_interval: u64,
}

fn main() {
    runtime::logging::init(SERVICE);
    if let Err(e) = real_main() {
        runtime::fail(SERVICE, &e);
    }
}

/// User + system CPU time of this process.
fn cpu_time() -> Duration {
    // SAFETY: getrusage only writes the struct we pass.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return Duration::ZERO;
    }
    let tv = |t: libc::timeval| Duration::new(t.tv_sec as u64, t.tv_usec as u32 * 1000);
    tv(u.ru_utime) + tv(u.ru_stime)
}

fn real_main() -> anyhow::Result<()> {
    let a = runtime::exit::parse_args::<Args>();
    let t0 = Instant::now();
    let stop = runtime::shutdown::flag();
    // Bad configuration is permanent (exit 78): a restart would not fix it.
    ros2::names::validate_domain_id(a.domain_id).map_err(runtime::exit::permanent)?;
    let prefix = ros2::names::normalize_prefix(&a.prefix).map_err(runtime::exit::permanent)?;
    ros2::names::validate_token("robot id", &a.robot)
        .map_err(runtime::exit::permanent)
        .context("ROS 2 topics are /<prefix>/<robot>/...: pick a robot_id without '-'")?;
    let world = vocab::World::load(&a.world).map_err(runtime::exit::permanent)?;

    let bus = Bus::iceoryx2(&a.robot, SERVICE).context("opening the local bus")?;
    let status = std::sync::Arc::new(bus.publisher(topics::STATUS).context("status topic")?);
    bus::heartbeat::spawn(
        std::sync::Arc::downgrade(&status),
        SERVICE,
        bus::heartbeat::PERIOD,
    );
    let send_status = |state, detail: &str| {
        if let Err(e) = status.send(&Status::new(SERVICE, state, detail)) {
            tracing::warn!("status: {e}");
        }
    };
    send_status(ServiceState::Starting, "");
    // Subscribe before announcing readiness: the launcher starts the planner only
    // after READY, so no map update is missed.
    let updates = bus.subscriber(topics::MAP_UPDATE)?;
    let poses = bus.subscriber(topics::ROBOT_POSE)?;
    let statuses = bus.subscriber(topics::STATUS)?;

    let cfg = NodeConfig {
        domain: a.domain_id,
        router: a.router.clone(),
        namespace: "/".into(),
        name: format!("hipponav_{}", a.robot),
    };
    let mut node = match Node::open(&cfg) {
        Ok(n) => n,
        Err(e) => {
            send_status(ServiceState::Failed, &e.to_string());
            return Err(runtime::exit::permanent(e));
        }
    };
    let mut ros =
        RobotTopics::declare(&mut node, &prefix, &a.robot).map_err(runtime::exit::permanent)?;
    for (key, token) in ros.keys() {
        tracing::info!(key, token, "ROS 2 publisher");
    }
    let mut map = MapModel::new(&world);
    ros.publish_map(&map, Time::now())?;
    send_status(
        ServiceState::Running,
        &format!("domain {} router {}", a.domain_id, a.router),
    );
    println!("READY");

    let (mut n_map, mut n_pose, mut n_status, mut errors) = (0u64, 0u64, 0u64, 0u64);
    let mut last_log = Instant::now();
    let waitables: [&dyn Waitable; 3] = [&updates, &poses, &statuses];
    let mut stop_at: Option<Instant> = None;
    loop {
        if stop.load(Ordering::Relaxed) {
            let at = *stop_at.get_or_insert_with(Instant::now);
            if at.elapsed() >= Duration::from_millis(a.linger_ms) {
                break;
            }
        }
        wait_any(&waitables, Duration::from_millis(100))?;
        // The stamp is when the update left iceoryx2 (the latency measured in
        // docs/ros2.md starts here).
        let mut changed = false;
        while let Some(u) = updates.try_recv()? {
            match map.apply(&u) {
                Ok(c) => changed |= c,
                Err(e) => tracing::warn!("{e}"),
            }
        }
        if changed {
            n_map += 1;
            if let Err(e) = ros.publish_map(&map, Time::now()) {
                errors += 1;
                tracing::warn!("publishing the map: {e}");
            }
        }
        while let Some(p) = poses.try_recv()? {
            n_pose += 1;
            if let Err(e) = ros.publish_pose(&p, Time::now()) {
                errors += 1;
                tracing::warn!("publishing the pose: {e}");
            }
        }
        while let Some(s) = statuses.try_recv()? {
            match ros.publish_status(&s) {
                Ok(true) => n_status += 1,
                Ok(false) => {}
                Err(e) => {
                    errors += 1;
                    tracing::warn!("publishing the status: {e}");
                }
            }
        }
        if a.stats_interval > 0 && last_log.elapsed() >= Duration::from_secs(a.stats_interval) {
            tracing::info!(
                maps = n_map,
                poses = n_pose,
                status = n_status,
                errors,
                "ros2 counters"
            );
            last_log = Instant::now();
        }
    }
    send_status(ServiceState::Stopping, "");
    let wall = t0.elapsed();
    let cpu = cpu_time();
    tracing::info!(
        maps = n_map,
        poses = n_pose,
        status = n_status,
        errors,
        cpu_ms = cpu.as_millis() as u64,
        wall_ms = wall.as_millis() as u64,
        cpu_share_pct = format!(
            "{:.2}",
            100.0 * cpu.as_secs_f64() / wall.as_secs_f64().max(1e-9)
        ),
        "ros2 bridge done"
    );
    send_status(ServiceState::Done, "");
    Ok(())
}

#!/usr/bin/env python3
"""ROS 2 (rmw_zenoh) view of a running `hipponav launch` with ros2.enabled=true,
checked with independent decoders (eclipse-zenoh + rosbags), no ROS install.

Plays the ROS 2 router: opens a Zenoh *router* session listening on --listen (the
ros2-bridge connects to it, as to rmw_zenohd), then checks
  * data key expressions  <domain>/<topic>/<dds type>/RIHS01_<hash>, every hash
    recomputed from the Jazzy message definitions by rosbags (REP-2011);
  * liveliness tokens (node NN + one MP per publisher) via liveliness().get;
  * the 33-byte attachment on every sample (seq int64 LE, increasing per publisher;
    source timestamp int64 LE ns; GID length byte 16; 16-byte GID);
  * OccupancyGrid / PoseStamped / Path / TFMessage / String decode with rosbags;
  * at the end (--final-map): the last grid equals final_map.txt under the
    documented mapping, the last pose is the centre of --final-cell;
  * a late joiner (advanced subscriber with history, as rmw_zenoh's
    TRANSIENT_LOCAL subscriptions) still receives the current map.
Prints a JSON summary line last (latency of map samples: receipt - header stamp).

    pip install eclipse-zenoh==1.10.2 rosbags==0.11.9
"""
import argparse, json, struct, sys, threading, time

try:
    import zenoh
    import zenoh.ext
    from rosbags.typesys import Stores, get_typestore
except ImportError as e:
    print(f"ros2_viewer: missing Python package ({e}): pip install eclipse-zenoh==1.10.2 rosbags==0.11.9", file=sys.stderr)
    sys.exit(3)

TS = get_typestore(Stores.ROS2_JAZZY)
TYPES = {"map": "nav_msgs/msg/OccupancyGrid", "map_states": "nav_msgs/msg/OccupancyGrid",
         "pose": "geometry_msgs/msg/PoseStamped", "path": "nav_msgs/msg/Path",
         "status": "std_msgs/msg/String", "tf": "tf2_msgs/msg/TFMessage"}
OCC = {0: -1, 1: 0, 2: 0, 3: 0, 4: 0, 5: 0, 6: 100, 7: 50}   # docs/ros2.md "Value mapping"


def dds(t):
    pkg, kind, name = t.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--listen", required=True)
    ap.add_argument("--robot", default="r1")
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--prefix", default="hipponav")
    ap.add_argument("--done-file", required=True, help="the run is over when this file exists")
    ap.add_argument("--final-map", required=True, help="final_map.txt of the run (read when --done-file exists)")
    ap.add_argument("--goal", required=True, help="x,y of the final cell")
    ap.add_argument("--timeout", type=float, default=120)
    a = ap.parse_args()
    errors = []
    topics = {k: (f"{a.prefix}/{a.robot}/{k}" if k != "tf" else "tf") for k in TYPES}
    keys = {k: f"{a.domain}/{topics[k]}/{dds(t)}/{TS.hash_rihs01(t)}" for k, t in TYPES.items()}

    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([a.listen]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    s = zenoh.open(conf)
    lock = threading.Lock()
    last = {}
    counts = {}
    seqs = {}
    gids = {}
    lat_ms = []
    seen_keys = set()

    def on_sample(sample):
        key = str(sample.key_expr)
        now = time.time_ns()
        with lock:
            seen_keys.add(key)
            leaf = next((k for k, v in keys.items() if v == key), None)
            if leaf is None:
                if "@adv" not in key:
                    errors.append(f"unexpected key {key}")
                return
            att = sample.attachment
            att = att.to_bytes() if att is not None else b""
            if len(att) != 33 or att[16] != 16:
                errors.append(f"{key}: attachment {att.hex()} is not 33 bytes seq|ts|16|gid")
                return
            seq, ts = struct.unpack_from("<qq", att, 0)
            gid = att[17:]
            if seq <= seqs.get(leaf, 0):
                errors.append(f"{key}: sequence {seq} after {seqs.get(leaf)}")
            seqs[leaf] = seq
            if gids.setdefault(leaf, gid) != gid:
                errors.append(f"{key}: GID changed")
            if abs(now - ts) > 5e9:
                errors.append(f"{key}: source timestamp {ts} is {abs(now-ts)/1e9:.1f} s off")
            payload = sample.payload.to_bytes()
            try:
                msg = TS.deserialize_cdr(payload, TYPES[leaf])
            except Exception as e:  # rosbags raises its own errors
                errors.append(f"{key}: rosbags cannot decode: {e}")
                return
            counts[leaf] = counts.get(leaf, 0) + 1
            last[leaf] = msg
            if leaf == "status":
                last.setdefault("status_all", []).append(msg.data)
            if leaf == "map":
                st = msg.header.stamp
                lat_ms.append((now - (st.sec * 10**9 + st.nanosec)) / 1e6)

    sub = s.declare_subscriber(f"{a.domain}/**", on_sample)
    print("LISTENING", a.listen, flush=True)
    deadline = time.monotonic() + a.timeout
    import os
    # The map is complete when the planner reports done (the bridge lingers a few
    # seconds after the run so the checks below see it alive).
    while True:
        with lock:
            st = last.get("status_all", [])
            if any(x.startswith("global-planner done") for x in st):
                break
        if time.monotonic() > deadline:
            print(f"ros2_viewer: timed out waiting for the planner's done status; counts {counts} errors {errors}", file=sys.stderr)
            return 2
        time.sleep(0.05)

    # Liveliness: node + one MP token per publisher, while the bridge still runs.
    tokens = [str(r.ok.key_expr) for r in s.liveliness().get(f"@ros2_lv/{a.domain}/**", timeout=1.0) if r.ok]
    node = [t for t in tokens if "/NN/" in t and t.endswith(f"/hipponav_{a.robot}")]
    if len(node) != 1:
        errors.append(f"expected one NN token for hipponav_{a.robot}: {tokens}")
    for k, t in TYPES.items():
        mangled = "%" + topics[k].replace("/", "%")
        want = f"/MP/%/%/hipponav_{a.robot}/{mangled}/{dds(t)}/{TS.hash_rihs01(t)}/"
        qos = ":1:,1:,:,:,," if k.startswith("map") else ("::,100:,:,:,," if k == "tf" else "::,10:,:,:,,")
        if not any(want + qos == tok[tok.index("/MP/"):] for tok in tokens if "/MP/" in tok):
            errors.append(f"no MP token {want}{qos} in {tokens}")

    # Late joiner: a second session, after the map is complete.
    c2 = zenoh.Config()
    c2.insert_json5("mode", '"client"')
    c2.insert_json5("connect/endpoints", json.dumps([a.listen.replace("0.0.0.0", "127.0.0.1")]))
    c2.insert_json5("scouting/multicast/enabled", "false")
    late = zenoh.open(c2)
    got = []
    lsub = zenoh.ext.declare_advanced_subscriber(
        late, keys["map"], lambda smp: got.append(smp.payload.to_bytes()),
        history=zenoh.ext.HistoryConfig(detect_late_publishers=True))
    t_end = time.monotonic() + 2
    while not got and time.monotonic() < t_end:
        time.sleep(0.05)
    if not got:
        errors.append("late joiner received no map")

    while not os.path.exists(a.done_file):
        if time.monotonic() > deadline:
            print("ros2_viewer: timed out waiting for the run's end", file=sys.stderr)
            return 2
        time.sleep(0.2)
    with lock:
        for k in ("map", "map_states", "pose", "path", "tf"):
            if k not in last:
                errors.append(f"no {k} sample")
        final = json.load(open(a.final_map)) if os.path.exists(a.final_map) else None
        if final is None:
            errors.append(f"{a.final_map} missing")
        if final is not None and "map" in last:
            h, w = len(final), len(final[0])
            rows = [list(final[h - 1 - r]) for r in range(h)]  # ROS row 0 = grid row H-1
            want = [OCC[v] for row in rows for v in row]
            g = last["map"]
            if (g.info.width, g.info.height) != (w, h) or list(g.data) != want:
                errors.append(f"final grid {list(g.data)} != final_map mapped {want}")
            if abs(g.info.resolution - 0.30) > 1e-6 or g.header.frame_id != "map":
                errors.append("grid info: resolution/frame")
            st = last.get("map_states")
            if st is not None and list(st.data) != [v for row in rows for v in row]:
                errors.append("map_states != final_map")
            if got:
                lm = TS.deserialize_cdr(got[-1], TYPES["map"])
                if list(lm.data) != want:
                    errors.append(f"late joiner's map {list(lm.data)} != final {want}")
        gx, gy = (int(v) for v in a.goal.split(","))
        if "pose" in last:
            p = last["pose"].pose.position
            if abs(p.x - gx * 0.3) > 1e-9 or abs(p.y + gy * 0.3) > 1e-9:
                errors.append(f"last pose ({p.x},{p.y}) is not the centre of cell ({gx},{gy})")
        if "path" in last and "pose" in last:
            if last["path"].poses[-1].pose.position != last["pose"].pose.position:
                errors.append("path does not end at the last pose")
            if len(last["path"].poses) != counts.get("pose"):
                errors.append(f"path has {len(last['path'].poses)} poses, {counts.get('pose')} pose samples")
        if "tf" in last:
            tf = last["tf"].transforms[0]
            if tf.header.frame_id != "map" or tf.child_frame_id != f"{a.robot}/base_link":
                errors.append(f"tf {tf.header.frame_id} -> {tf.child_frame_id}")
        lat = sorted(lat_ms)
        pct = lambda q: round(lat[min(len(lat) - 1, int(q * len(lat)))], 3) if lat else None
        summary = {"counts": counts, "errors": errors, "tokens": len(tokens), "late_join_maps": len(got),
                   "map_latency_ms": {"n": len(lat), "p50": pct(0.5), "p99": pct(0.99), "max": lat[-1] if lat else None}}
    lsub.undeclare(); late.close(); sub.undeclare(); s.close()
    for e in errors:
        print("ERROR", e, file=sys.stderr)
    print(json.dumps(summary), flush=True)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())

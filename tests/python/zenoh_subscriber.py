#!/usr/bin/env python3
"""Remote viewer of a running `hipponav launch`: connects to its Zenoh bridge,
subscribes to hipponav/<robot>/**, and prints live spikes, poses and map updates.

    pip install eclipse-zenoh==1.10.2      # must match the Rust side (zenoh 1.10)
    python3 tests/python/zenoh_subscriber.py --connect tcp/127.0.0.1:7447 --robot r1

Payloads are the bridge's JSON envelope {"v": 1, "topic": "core/spikes", "msg": {...}}.
With --need, exits 0 as soon as every listed topic was received at least
`--min` times, 2 if --timeout passes first, 3 if the zenoh package is missing.
A summary JSON line (counts per topic) is printed last.
"""
import argparse
import json
import sys
import threading
import time

PIP_LINE = "pip install eclipse-zenoh==1.10.2"

try:
    import zenoh
except ImportError:
    print(f"zenoh_subscriber: the Python package eclipse-zenoh is missing: {PIP_LINE}", file=sys.stderr)
    sys.exit(3)


def describe(topic, msg):
    """One readable line per message type; unknown topics are shown raw."""
    if topic == "core/spikes":
        pops = {0: "il", 1: "ol", 2: "ppc", 3: "ca3cue", 4: "ca3cont"}
        return f"spikes tick={msg.get('tick')} pop={pops.get(msg.get('population'), msg.get('population'))} neurons={msg.get('neurons')}"
    if topic == "robot/pose":
        return (f"pose cell=({msg.get('cell_x')},{msg.get('cell_y')}) heading={msg.get('heading')} "
                f"xy=({msg.get('x'):.2f},{msg.get('y'):.2f}) theta={msg.get('theta'):.2f}")
    if topic == "map/update":
        return f"map seq={msg.get('seq')} tick={msg.get('tick')} position={msg.get('position')} state={msg.get('state')}"
    return f"{topic} {json.dumps(msg)}"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447", help="Zenoh endpoint of the bridge")
    ap.add_argument("--robot", default="r1", help="robot id (key prefix hipponav/<robot>/)")
    ap.add_argument("--need", default="", help="comma-separated topics to wait for, e.g. core/spikes,robot/pose,map/update")
    ap.add_argument("--min", type=int, default=1, help="messages needed per --need topic")
    ap.add_argument("--timeout", type=float, default=30.0, help="seconds before giving up (with --need)")
    ap.add_argument("--quiet", action="store_true", help="print only the first 5 messages per topic")
    args = ap.parse_args()
    need = [t for t in args.need.split(",") if t]

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")

    prefix = f"hipponav/{args.robot}/"
    counts = {}
    bad = 0
    lock = threading.Lock()
    done = threading.Event()
    closing = False

    def on_sample(sample):
        nonlocal bad, closing
        key = str(sample.key_expr)
        topic = key[len(prefix):] if key.startswith(prefix) else key
        try:
            env = json.loads(sample.payload.to_bytes())
            msg = env["msg"] if isinstance(env, dict) and "msg" in env else env
            if isinstance(env, dict) and env.get("v") not in (None, 1):
                print(f"warning: {key}: protocol version {env.get('v')}, expected 1", file=sys.stderr)
        except (ValueError, KeyError) as e:
            with lock:
                bad += 1
            print(f"warning: {key}: not JSON ({e})", file=sys.stderr)
            return
        with lock:
            # Callbacks run on Zenoh's threads and may still arrive while we close:
            # nothing may be printed after the summary line.
            if closing:
                return
            n = counts.get(topic, 0) + 1
            counts[topic] = n
            if not args.quiet or n <= 5:
                print(describe(topic, msg), flush=True)
            if need and all(counts.get(t, 0) >= args.min for t in need):
                done.set()

    deadline = time.monotonic() + args.timeout
    session = None
    # The bridge may still be starting: retry the connection until the deadline.
    while session is None:
        try:
            session = zenoh.open(conf)
        except Exception as e:  # zenoh raises a plain ZError
            if time.monotonic() > deadline:
                print(f"zenoh_subscriber: cannot connect to {args.connect}: {e}", file=sys.stderr)
                return 2
            time.sleep(0.1)
    sub = session.declare_subscriber(prefix + "**", on_sample)
    print(f"CONNECTED {args.connect} {prefix}**", flush=True)
    try:
        if need:
            ok = done.wait(max(0.0, deadline - time.monotonic()))
        else:
            while True:
                time.sleep(1)
    except KeyboardInterrupt:
        ok = True
    with lock:
        closing = True
    sub.undeclare()
    session.close()
    with lock:
        print(json.dumps({"counts": counts, "bad": bad}), flush=True)
        if need and not ok:
            missing = [t for t in need if counts.get(t, 0) < args.min]
            print(f"zenoh_subscriber: timed out after {args.timeout} s; missing {missing}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

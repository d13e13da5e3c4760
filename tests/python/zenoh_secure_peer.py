#!/usr/bin/env python3
"""A remote peer of a secured hipponav Zenoh bridge (docs/remote.md): connects
over TLS (optionally with a client certificate) with a user/password read from a
file, then watches, queries the map or sends robot commands.

    pip install eclipse-zenoh==1.10.2      # must match the Rust side (zenoh 1.10)
    python3 tests/python/zenoh_secure_peer.py --connect tls/127.0.0.1:7447 \\
        --ca certs/ca.pem --cert certs/client.pem --key certs/client.key \\
        --credentials me.txt watch --need core/spikes,robot/pose

Actions:
  watch    subscribe to hipponav/<robot>/**; exit 0 once every --need topic was
           received, 2 if --timeout passes first (or the connection is refused).
  command  put --count robot/cmd envelopes (a Scan), then wait --linger seconds.
  query    get hipponav/<robot>/map/current; exit 0 with at least one reply.

The last stdout line is a JSON summary:
  {"connected": bool, "error": str|null, "counts": {...}, "sent": n, "replies": n}
Exit 3: the zenoh package is missing. The password is never printed.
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
    print(f"zenoh_secure_peer: the Python package eclipse-zenoh is missing: {PIP_LINE}", file=sys.stderr)
    sys.exit(3)


def config(args):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    # Fail fast: one attempt per open (the script retries until --timeout itself).
    conf.insert_json5("connect/timeout_ms", "2000")
    if args.ca:
        conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(args.ca))
    if args.cert and args.key:
        conf.insert_json5("transport/link/tls/enable_mtls", "true")
        conf.insert_json5("transport/link/tls/connect_certificate", json.dumps(args.cert))
        conf.insert_json5("transport/link/tls/connect_private_key", json.dumps(args.key))
    if args.credentials:
        with open(args.credentials, encoding="utf-8") as f:
            line = next(l.strip() for l in f if l.strip())
        user, _, password = line.partition(":")
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user.strip()))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password.strip()))
    return conf


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connect", required=True, help="endpoint of the bridge, e.g. tls/127.0.0.1:7447")
    ap.add_argument("--robot", default="r1")
    ap.add_argument("--ca", help="CA certificate (PEM) that signed the bridge's certificate")
    ap.add_argument("--cert", help="client certificate (PEM), for mutual TLS")
    ap.add_argument("--key", help="client key (PEM), for mutual TLS")
    ap.add_argument("--credentials", help="file with one user:password line")
    ap.add_argument("--timeout", type=float, default=20.0)
    ap.add_argument("--need", default="", help="watch: comma-separated topics to wait for")
    ap.add_argument("--count", type=int, default=20, help="command: robot/cmd puts")
    ap.add_argument("--linger", type=float, default=1.0, help="command: seconds to stay connected after the puts")
    ap.add_argument("action", choices=["watch", "command", "query"])
    args = ap.parse_args()
    summary = {"connected": False, "error": None, "counts": {}, "sent": 0, "replies": 0}

    deadline = time.monotonic() + args.timeout
    session = None
    while session is None:
        try:
            session = zenoh.open(config(args))
        except Exception as e:  # zenoh raises a plain ZError
            summary["error"] = str(e)
            if time.monotonic() > deadline:
                print(f"zenoh_secure_peer: cannot connect to {args.connect}: {e}", file=sys.stderr)
                print(json.dumps(summary), flush=True)
                return 2
            time.sleep(0.2)
    summary["connected"] = True
    summary["error"] = None
    print(f"CONNECTED {args.connect}", flush=True)
    prefix = f"hipponav/{args.robot}/"
    rc = 0

    if args.action == "watch":
        need = [t for t in args.need.split(",") if t]
        lock = threading.Lock()
        done = threading.Event()

        def on_sample(sample):
            key = str(sample.key_expr)
            topic = key[len(prefix):] if key.startswith(prefix) else key
            with lock:
                summary["counts"][topic] = summary["counts"].get(topic, 0) + 1
                if need and all(summary["counts"].get(t, 0) > 0 for t in need):
                    done.set()

        sub = session.declare_subscriber(prefix + "**", on_sample)
        ok = done.wait(max(0.0, deadline - time.monotonic()))
        sub.undeclare()
        with lock:
            counts = dict(summary["counts"])
        summary["counts"] = counts
        rc = 0 if ok else 2
    elif args.action == "command":
        pub = session.declare_publisher(prefix + "robot/cmd")
        # Let the bridge's subscriber reach us (zenoh drops puts nobody subscribes to).
        time.sleep(1.0)
        for i in range(args.count):
            env = {"v": 1, "topic": "robot/cmd",
                   "msg": {"seq": 900000 + i, "kind": 2, "direction": 0, "x": 0, "y": 0}}
            pub.put(json.dumps(env))
            summary["sent"] += 1
            time.sleep(0.02)
        time.sleep(args.linger)
        pub.undeclare()
    else:
        replies = session.get(prefix + "map/current", timeout=min(5.0, args.timeout))
        for r in replies:
            if r.ok is not None:
                summary["replies"] += 1
        rc = 0 if summary["replies"] else 2

    session.close()
    print(json.dumps(summary), flush=True)
    return rc


if __name__ == "__main__":
    sys.exit(main())

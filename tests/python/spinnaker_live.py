#!/usr/bin/env python3
"""sPyNNaker's own host client (spinnfrontendcommon's LiveEventConnection)
against hipponav's board side: it must read the database we write, re-point
the live-output IP tag with SCP and accept our OK, inject spikes (32-bit full
keys and 16-bit atom ids) that reach the network, and receive the live output
with timestamps, translated back to atoms through the database.

Usage: spinnaker_live.py PATH/TO/spinnaker-link BOARD_IP
(the board side is `spinnaker-link board-emu --network echo`: OL repeats each
injected IL neuron 3 ticks later).
Installs spinnfrontendcommon with pip if missing; skips only without pip.
"""
import socket
import subprocess
import sys
import threading
import time

import _common


def ensure_reference():
    return _common.ensure_reference("spinn_front_end_common", "spinnfrontendcommon")


if not ensure_reference():
    sys.exit(0)

from spinn_front_end_common.utilities.connections import (  # noqa: E402
    LiveEventConnection)


def free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def main():
    exe, board_ip = sys.argv[1], sys.argv[2]
    port = free_port()
    received = {"IL": [], "OL": []}
    lock = threading.Lock()
    started = threading.Event()
    stopped = threading.Event()
    inited = {}

    conn = LiveEventConnection("LiveSpikeReceiver",
                               receive_labels=["IL", "OL"],
                               send_labels=["IL"],
                               local_host="127.0.0.1", local_port=port)

    def on_spikes(label, t, atoms):
        with lock:
            received[label].append((t, sorted(atoms)))

    def on_init(label, n_atoms, run_time_ms, timestep_ms):
        inited[label] = (n_atoms, run_time_ms, timestep_ms)

    def on_start(label, c):
        started.set()
        time.sleep(0.3)
        c.send_events("IL", [1, 2], send_full_keys=True)
        time.sleep(0.3)
        c.send_events("IL", [5])  # 16-bit atom ids, as send_events defaults

    def on_stop(label, c):
        stopped.set()

    conn.add_receive_callback("IL", on_spikes)
    conn.add_receive_callback("OL", on_spikes)
    conn.add_init_callback("IL", on_init)
    conn.add_start_resume_callback("IL", on_start)
    conn.add_pause_stop_callback("IL", on_stop)

    board = subprocess.Popen([exe, "board-emu", "--network", "echo",
                              "--board-ip", board_ip,
                              "--notify", f"127.0.0.1:{port}",
                              "--runtime-ms", "1500",
                              "--confirm-timeout-s", "30"])
    ok = True
    try:
        if not started.wait(30):
            print("FAIL: no start/resume from the board side")
            ok = False
        if ok and not stopped.wait(30):
            print("FAIL: no pause/stop from the board side")
            ok = False
        rc = board.wait(30)
        if rc != 0:
            print(f"FAIL: board side exited with {rc}")
            ok = False
    finally:
        if board.poll() is None:
            board.kill()
        conn.close()
    with lock:
        il = [(t, a) for t, a in received["IL"]]
        ol = [(t, a) for t, a in received["OL"]]
    print("init:", inited)
    print("IL:", il)
    print("OL:", ol)
    checks = [
        ("init callback saw the database",
         inited.get("IL", (0,))[0] == 25 and inited["IL"][1] == 1500.0
         and inited["IL"][2] == 1.0),
        ("IL echo of both injections",
         [a for _, a in il] == [[1, 2], [5]]),
        ("OL output of both injections",
         [a for _, a in ol] == [[1, 2], [5]]),
        ("OL 3 ticks after IL (timestamps from the packets)",
         len(il) == 2 and len(ol) == 2 and
         all(o[0] - i[0] == 3 for i, o in zip(il, ol))),
        ("injections ~300 ms apart on the real-time board",
         len(il) == 2 and 200 <= il[1][0] - il[0][0] <= 600),
    ]
    passed = sum(1 for _, c in checks if c)
    for name, c in checks:
        if not c:
            print("FAIL", name)
    print(f"live: {passed} passed, {len(checks) - passed} failed")
    sys.exit(0 if ok and passed == len(checks) else 1)


if __name__ == "__main__":
    main()

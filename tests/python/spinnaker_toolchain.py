#!/usr/bin/env python3
"""The real sPyNNaker tool chain against hipponav's host side.

Runs a script exported by `hipponav export pynn` under sPyNNaker on a
*virtual* board (mapping, database writing and the notification protocol run;
nothing is loaded). The tool chain notifies us; the `eieio` crate (through the
eieio-codec fixture) must decode the notification and read the tool chain's own
database exactly as the reference DatabaseReader does (injector placement,
Ethernet IP, atom -> key with the SpikeInjector's virtual key 0x70000, live
output tags of IL, OL, PPC_out); our confirmation must release the tool chain.

Usage: spinnaker_toolchain.py EXPORTED_SCRIPT PATH/TO/eieio-codec
Installs spynnaker with pip if missing; prints SKIP (exit 0) if it cannot.
"""
import json
import os
import socket
import subprocess
import sys
import tempfile
import time


def ensure_spynnaker():
    try:
        import spynnaker  # noqa: F401
        import pyNN  # noqa: F401
        return True
    except ImportError:
        pass
    try:
        subprocess.check_call([sys.executable, "-m", "pip", "install", "-q",
                               "--disable-pip-version-check", "spynnaker==1!7.4.1"])
        return True
    except Exception as e:  # noqa: BLE001
        print(f"SKIP: spynnaker not installed and pip install failed: {e}")
        return False


def main():
    script, codec_exe = sys.argv[1], sys.argv[2]
    if not ensure_spynnaker():
        return 0
    from spinn_front_end_common.utilities.database import DatabaseReader
    home = tempfile.mkdtemp(prefix="hipponav-spynnaker-")
    with open(os.path.join(home, ".spynnaker.cfg"), "w") as f:
        # A virtual board skips the run (and the wait for our confirmation), so
        # the tool chain would delete its database at the end while we read it.
        f.write("[Machine]\nvirtual_board = True\nversion = 5\n"
                "[Reports]\nkeep_input_output_database = True\n")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(300)
    port = sock.getsockname()[1]
    env = dict(os.environ, HOME=home)
    tool = subprocess.Popen(
        [sys.executable, script, "--backend", "spinnaker", "--runtime", "10",
         "--notify-host", "127.0.0.1", "--notify-port", str(port)],
        env=env, cwd=home, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    codec = subprocess.Popen([codec_exe], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)

    def ask(line):
        codec.stdin.write(line + "\n")
        codec.stdin.flush()
        return codec.stdout.readline().strip()

    checks = []
    try:
        data, addr = sock.recvfrom(65536)
        d = json.loads(ask("decode eieio " + data.hex()))
        checks.append(("notification decodes as DATABASE with a path",
                       d.get("kind") == "command" and d.get("id") == 1
                       and bool(d.get("path"))))
        path = d.get("path") or data[2:].decode()
        labels = ["IL", "OL", "PPC_out"]
        req = "db " + json.dumps({"path": path, "inject": "IL",
                                  "lpg": "LiveSpikeReceiver",
                                  "outputs": labels})
        mine = json.loads(ask(req))
        for _ in range(20):
            if "error" not in mine:
                break
            print("db not readable yet:", mine["error"], "exists:",
                  os.path.exists(path), "tool alive:", tool.poll() is None,
                  [os.path.join(d, f) for d, _, fs in os.walk(home)
                   for f in fs if f.endswith(".sqlite3")])
            time.sleep(0.1)
            mine = json.loads(ask(req))
        print("rust view of the tool chain's database:",
              json.dumps(mine)[:600])
        with DatabaseReader(path) as r:
            ref_place = [list(p) for p in r.get_placements("IL")]
            x, y, _ = ref_place[0]
            ref_ip = r.get_ip_address(x, y)
            ref_keys = sorted([a, k] for a, k in
                              r.get_atom_id_to_key_mapping("IL").items())
            ref_out = {}
            for lab in labels:
                det = r.get_live_output_details(lab, "LiveSpikeReceiver")
                ref_out[lab] = (det, sorted(
                    [a, k] for a, k in
                    r.get_atom_id_to_key_mapping(lab).items()))
            ref_runtime = r.get_configuration_parameter_value("runtime")
            ref_step = r.get_configuration_parameter_value(
                "machine_time_step")
        checks.append(("runtime / time step as the reference reads them",
                       mine.get("runtime") == ref_runtime == 10.0 and
                       mine.get("machine_time_step") == ref_step))
        inj = mine.get("inject", {})
        checks.append(("injector placement", inj.get("placements") ==
                       ref_place))
        checks.append(("Ethernet IP", inj.get("ip_address") == ref_ip))
        checks.append(("injector keys = reference", inj.get("atom_to_key") ==
                       ref_keys))
        checks.append(("SpikeInjector virtual key 0x70000",
                       bool(ref_keys) and ref_keys[0] == [0, 0x70000]))
        for lab in labels:
            det, keys = ref_out[lab]
            o = mine.get("outputs", {}).get(lab, {})
            lo = o.get("live_output") or {}
            checks.append((f"{lab} live output = reference",
                           (lo.get("ip_address"), lo.get("port"),
                            bool(lo.get("strip_sdp")),
                            lo.get("board_address"), lo.get("tag"),
                            lo.get("chip_x"), lo.get("chip_y")) ==
                           (det[0], det[1], bool(det[2]), det[3], det[4],
                            det[5], det[6])))
            checks.append((f"{lab} keys = reference",
                           o.get("atom_to_key") == keys and len(keys) > 0))
        # Our confirmation (encoded in Rust) releases the tool chain.
        sock.sendto(bytes.fromhex(ask(
            'encode {"kind":"command","id":1}')), addr)
        out, _ = tool.communicate(timeout=300)
        checks.append(("tool chain finished", tool.returncode == 0))
        checks.append(("tool chain got our confirmation",
                       "Confirmation from" in out and
                       "Failed to receive notification" not in out))
        if tool.returncode != 0:
            print(out[-3000:])
    except Exception:
        if tool.poll() is None:
            tool.kill()
        print(tool.communicate()[0][-4000:])
        raise
    finally:
        if tool.poll() is None:
            tool.kill()
        codec.kill()
    failed = [n for n, c in checks if not c]
    for n in failed:
        print("FAIL", n)
    print(f"toolchain: {len(checks) - len(failed)} passed, "
          f"{len(failed)} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

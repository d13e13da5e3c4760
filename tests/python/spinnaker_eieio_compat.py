#!/usr/bin/env python3
"""Byte compatibility of hipponav's `eieio` crate with the reference
implementation (spinnman / spinnfrontendcommon from PyPI).

Packets built by the reference classes must decode correctly in Rust, and
packets built by Rust must be byte-identical to the reference's and parse back
with the reference readers, for every message kind the live link uses: EIEIO
data (all four types, key prefix lower/upper, payload prefix, timestamps),
EIEIO commands (database notification with path, confirmation, start/resume,
pause/stop, others), the SDP-wrapped injection LiveEventConnection sends, the
SCP IP-tag-set request and SCAMP's OK reply.

Usage: spinnaker_eieio_compat.py PATH/TO/eieio-codec
Installs spinnman + spinnfrontendcommon with pip if they are missing; skips
(exit 0, message) only when pip itself is unavailable.
"""
import json
import subprocess
import sys

import _common


def ensure_reference():
    return _common.ensure_reference("spinnman", "spinnman")


if not ensure_reference():
    sys.exit(0)

from spinnman.messages.eieio import (  # noqa: E402
    EIEIOType, EIEIOPrefix, read_eieio_data_message,
    read_eieio_command_message)
from spinnman.messages.eieio.data_messages import (  # noqa: E402
    EIEIODataMessage, KeyPayloadDataElement)
from spinnman.messages.eieio.command_messages import (  # noqa: E402
    EIEIOCommandHeader, NotificationProtocolDatabaseLocation,
    NotificationProtocolStartResume, NotificationProtocolPauseStop,
    EventStopRequest, StartRequests, StopRequests)
from spinnman.messages.sdp import SDPMessage, SDPHeader, SDPFlag  # noqa: E402
from spinnman.messages.scp.impl import IPTagSet  # noqa: E402
from spinnman.constants import EIEIO_COMMAND_IDS  # noqa: E402

TYPES = {
    EIEIOType.KEY_16_BIT: "KEY_16_BIT",
    EIEIOType.KEY_PAYLOAD_16_BIT: "KEY_PAYLOAD_16_BIT",
    EIEIOType.KEY_32_BIT: "KEY_32_BIT",
    EIEIOType.KEY_PAYLOAD_32_BIT: "KEY_PAYLOAD_32_BIT",
}
PREFIX = {EIEIOPrefix.LOWER_HALF_WORD: "LOWER_HALF_WORD",
          EIEIOPrefix.UPPER_HALF_WORD: "UPPER_HALF_WORD"}


class Codec:
    def __init__(self, exe):
        self.p = subprocess.Popen([exe], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True)

    def ask(self, line):
        self.p.stdin.write(line + "\n")
        self.p.stdin.flush()
        return self.p.stdout.readline().strip()

    def decode(self, kind, data):
        return json.loads(self.ask(f"decode {kind} {bytes(data).hex()}"))

    def encode(self, obj):
        ans = self.ask("encode " + json.dumps(obj))
        if ans.startswith("error"):
            raise AssertionError(f"rust encode {obj}: {ans}")
        return bytes.fromhex(ans)


passed = 0
failed = 0


def check(name, cond, detail=""):
    global passed, failed
    if cond:
        passed += 1
    else:
        failed += 1
        print(f"FAIL {name}: {detail}")


def ref_elements(data):
    msg = read_eieio_data_message(data, 0)
    out = []
    while msg.is_next_element:
        e = msg.next_element
        p = e.payload if isinstance(e, KeyPayloadDataElement) else None
        out.append([e.key, p])
    return msg, out


def data_cases():
    for ty in TYPES:
        mx = ty.max_value
        for prefix, ptype in [(None, EIEIOPrefix.LOWER_HALF_WORD),
                              (0x0007, EIEIOPrefix.UPPER_HALF_WORD),
                              (0x0010, EIEIOPrefix.LOWER_HALF_WORD)]:
            for base, timestamp in [(None, None), (0x1234, None),
                                    (None, 777), (None, 0)]:
                if ty.key_bytes == 2 and timestamp is not None:
                    ts = timestamp & 0xFFFF
                else:
                    ts = timestamp
                for n in (0, 1, 5, 63):
                    yield ty, prefix, ptype, base, ts, [
                        ((0x70000 + 37 * i) & mx,
                         (i * 1000 + 3) & mx) for i in range(n)]


def test_data(c):
    for ty, prefix, ptype, base, ts, elems in data_cases():
        m = EIEIODataMessage.create(ty, key_prefix=prefix,
                                    payload_prefix=base, timestamp=ts,
                                    prefix_type=ptype)
        for k, p in elems:
            if ty.payload_bytes:
                m.add_key_and_payload(k, p)
            else:
                m.add_key(k)
        ref = m.bytestring
        name = f"data {TYPES[ty]} prefix={prefix} {PREFIX[ptype]} " \
               f"base={base} ts={ts} n={len(elems)}"
        # reference → Rust
        d = c.decode("eieio", ref)
        rmsg, relems = ref_elements(ref)
        h = rmsg.eieio_header
        check(name + " decode kind", d.get("kind") == "data", d)
        check(name + " type", d.get("eieio_type") == TYPES[ty], d)
        check(name + " count", d.get("count") == len(elems), d)
        check(name + " prefix", d.get("prefix") == h.prefix, d)
        if h.prefix is not None:
            check(name + " prefix type",
                  d.get("prefix_type") == PREFIX[h.prefix_type], d)
        check(name + " payload base",
              d.get("payload_base") == h.payload_base, d)
        check(name + " is_time", d.get("is_time") == h.is_time, d)
        check(name + " elements", d.get("elements") == relems,
              f"{d.get('elements')} != {relems}")
        # Rust → bytes identical to the reference, and readable by it
        spec = {"kind": "data", "eieio_type": TYPES[ty], "prefix": prefix,
                "prefix_type": PREFIX[ptype],
                "payload_base": ts if ts is not None else base,
                "is_time": ts is not None,
                "elements": [[k, p] if ty.payload_bytes else [k]
                             for k, p in elems]}
        mine = c.encode(spec)
        check(name + " encode bytes", mine == ref,
              f"{mine.hex()} != {ref.hex()}")
        _, back = ref_elements(mine)
        check(name + " reference reads rust", back == relems)


def test_commands(c):
    path = "/tmp/hipponav run/input_output_database.sqlite3"
    cases = [
        (NotificationProtocolDatabaseLocation(path), 1, {"path": path}),
        (NotificationProtocolDatabaseLocation(), 1, {"path": None}),
        (NotificationProtocolStartResume(), 11, {}),
        (NotificationProtocolPauseStop(), 10, {}),
        (EventStopRequest(), 3, {}),
        (StartRequests(), 5, {}),
        (StopRequests(), 4, {}),
    ]
    for msg, cid, extra in cases:
        ref = msg.bytestring
        name = f"command {type(msg).__name__}"
        d = c.decode("eieio", ref)
        check(name + " decode", d.get("kind") == "command" and
              d.get("id") == cid, d)
        for k, v in extra.items():
            check(name + " " + k, d.get(k) == v, d)
        spec = {"kind": "command", "id": cid}
        spec.update(extra)
        mine = c.encode(spec)
        check(name + " encode bytes", mine == ref,
              f"{mine.hex()} != {ref.hex()}")
        check(name + " reference reads id",
              EIEIOCommandHeader.from_bytestring(mine, 0).command == cid)
        if cid != 1:
            back = read_eieio_command_message(mine, 0)
            check(name + " reference class",
                  type(back).__name__ == type(msg).__name__ or cid in (10, 11),
                  type(back).__name__)
    # The path as DatabaseConnection reads it: data[2:].decode("utf-8").
    mine = c.encode({"kind": "command", "id": 1, "path": path})
    check("database path as the host reads it",
          mine[2:].decode("utf-8") == path)
    # The host's confirmation is the bare DATABASE command header.
    check("database confirmation bytes",
          c.encode({"kind": "command", "id": 1}) ==
          EIEIOCommandHeader(EIEIO_COMMAND_IDS.DATABASE.value).bytestring)


def test_sdp_injection(c):
    for (x, y, p) in [(0, 0, 1), (1, 0, 3), (7, 11, 17)]:
        for full in (True, False):
            ty = EIEIOType.KEY_32_BIT if full else EIEIOType.KEY_16_BIT
            m = EIEIODataMessage.create(ty)
            atoms = [0, 3, 12]
            for a in atoms:
                m.add_key(0x70000 + a if full else a)
            # Exactly what LiveEventConnection._send puts on the wire.
            sdp = SDPMessage(SDPHeader(
                flags=SDPFlag.REPLY_NOT_EXPECTED, tag=0, destination_port=1,
                destination_cpu=p, destination_chip_x=x,
                destination_chip_y=y, source_port=0, source_cpu=0,
                source_chip_x=0, source_chip_y=0), data=m.bytestring)
            ref = b"\0\0" + sdp.bytestring
            name = f"sdp injection ({x},{y},{p}) full={full}"
            d = c.decode("sdp", ref)
            s = d.get("sdp", {})
            check(name + " header",
                  (s.get("flags"), s.get("tag"), s.get("dest_port"),
                   s.get("dest_cpu"), s.get("dest_x"), s.get("dest_y"),
                   s.get("src_port"), s.get("src_cpu"), s.get("src_x"),
                   s.get("src_y")) == (7, 0, 1, p, x, y, 0, 0, 0, 0), d)
            keys = [e[0] for e in d.get("payload", {}).get("elements", [])]
            check(name + " keys", keys ==
                  [0x70000 + a if full else a for a in atoms], d)
            if full:
                mine = c.encode({"kind": "sdp_inject", "x": x, "y": y,
                                 "p": p, "payload": {
                                     "kind": "data",
                                     "eieio_type": "KEY_32_BIT",
                                     "elements": [[0x70000 + a]
                                                  for a in atoms]}})
                check(name + " encode bytes", mine == ref,
                      f"{mine.hex()} != {ref.hex()}")
                h = SDPHeader.from_bytestring(mine, 2)
                check(name + " reference reads header",
                      (h.destination_chip_x, h.destination_chip_y,
                       h.destination_cpu, h.destination_port) == (x, y, p, 1))


def test_iptag(c):
    for (x, y, tag) in [(0, 0, 1), (4, 8, 7)]:
        # Exactly what reprogram_tag_to_listener sends.
        req = IPTagSet(x, y, [0, 0, 0, 0], 0, tag, strip=True,
                       use_sender=True)
        req.sdp_header.update_for_send(x, y)
        ref = b"\0\0" + req.bytestring
        name = f"iptag set ({x},{y}) tag {tag}"
        d = c.decode("scp", ref)
        check(name + " decode", d.get("kind") == "iptag_set" and
              (d["x"], d["y"], d["tag"], d["strip"], d["use_sender"],
               d["port"], d["host"]) == (x, y, tag, True, True, 0,
                                         "0.0.0.0"), d)
        mine = c.encode({"kind": "iptag_set", "x": x, "y": y, "tag": tag})
        check(name + " encode bytes", mine == ref,
              f"{mine.hex()} != {ref.hex()}")
        # SCAMP's OK, as the board side sends it: accepted by the reference.
        ok = c.encode({"kind": "scp_ok_for", "request": ref.hex()})
        resp = req.get_scp_response()
        try:
            resp.read_bytestring(ok, 2)
            good = True
        except Exception as e:  # noqa: BLE001
            good = repr(e)
        check(name + " reference accepts OK", good is True, good)
        check(name + " LiveEventConnection OK shape",
              len(ok) == 18 and ok[2] == 7 and ok[4] == 0xFF, ok.hex())


def test_malformed(c):
    good = EIEIODataMessage.create(EIEIOType.KEY_PAYLOAD_32_BIT,
                                   timestamp=5)
    good.add_key_and_payload(1, 2)
    ref = good.bytestring
    for cut in range(len(ref)):
        d = c.decode("eieio", ref[:cut])
        check(f"truncated at {cut} is an error with offset",
              "error" in d and isinstance(d.get("offset"), int), d)
    d = c.decode("eieio", ref + b"\0")
    check("trailing byte is an error", "error" in d and d["offset"] ==
          len(ref), d)
    d = c.decode("sdp", b"\x01\x00" + bytes(8))
    check("bad SDP padding", "error" in d and d["offset"] == 0, d)
    d = c.decode("eieio", bytes([0x01, 0x40]) + b"\xff\xfe")
    check("non-UTF-8 path names its byte", d.get("offset") == 2, d)


def main():
    if len(sys.argv) < 2:
        print("usage: spinnaker_eieio_compat.py PATH/TO/eieio-codec")
        sys.exit(2)
    c = Codec(sys.argv[1])
    test_data(c)
    test_commands(c)
    test_sdp_injection(c)
    test_iptag(c)
    test_malformed(c)
    import spinnman
    print(f"spinnman {getattr(spinnman, '__version__', '?')}: "
          f"{passed} passed, {failed} failed")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Robot UDP protocol conformance (docs/protocols.md#robot-udp-protocol), host side, standard library only.

Plays the original host against `robot-emu`: sends the exact one-byte commands
(1 up, 2 left, 3 down, 4 right, 5 scan) to the robot port and checks that a scan
is answered by exactly three one-byte datagrams to the host port, in the order
right, front, left (5 free, 6 obstacle; the arena wall reads as obstacle), and
that moves and bad datagrams get no answer.

usage: robot_protocol_conformance.py ROBOT_EMU_BINARY WORK_DIR
Prints "N passed, M failed"; exit status 0 only if all passed.
"""
import os
import socket
import subprocess
import sys
import time

# robotDemo (docs/experiments.md#the-three-experiments): 4x4, start (2,0) facing down, goal (0,3), obstacle at position 11.
WORLD = 'name = "robotDemo"\nheading = "down"\ngrid = """\n..S.\n....\n..#.\nG...\n"""\n'
FREE, OBST = 5, 6
UP, LEFT, DOWN, RIGHT, SCAN = 1, 2, 3, 4, 5

passed = 0
failed = 0


def check(name, cond, detail=""):
    global passed, failed
    if cond:
        passed += 1
        print(f"ok   {name}")
    else:
        failed += 1
        print(f"FAIL {name} {detail}")


def start_emu(binary, work, host_port, extra=()):
    world = os.path.join(work, "robotDemo.toml")
    with open(world, "w") as f:
        f.write(WORLD)
    p = subprocess.Popen(
        [binary, "--world", world, "--listen", "127.0.0.1:0", "--reply-to", f"127.0.0.1:{host_port}", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    line = p.stdout.readline().strip()  # "listening 127.0.0.1:PORT"
    if not line.startswith("listening "):
        p.kill()
        raise RuntimeError(f"robot-emu did not start: {line!r}")
    host, port = line.split()[1].rsplit(":", 1)
    return p, (host, int(port))


def collect(sock, wait):
    """Every datagram arriving within `wait` seconds of quiet."""
    got = []
    sock.settimeout(wait)
    while True:
        try:
            data, src = sock.recvfrom(64)
        except socket.timeout:
            return got
        got.append((data, src))


def scan(tx, rx, robot):
    tx.sendto(bytes([SCAN]), robot)
    got = collect(rx, 0.5)
    return [d for d, _ in got]


def main():
    binary, work = sys.argv[1], sys.argv[2]
    # The host listens on its own port (8889 on the real network; ephemeral here)
    # and sends commands from another socket, as the original host script did.
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    emu, robot = start_emu(binary, work, rx.getsockname()[1])
    try:
        # At (2,0) facing down: right (1,0) free, front (2,1) free, left (3,0) free.
        r = scan(tx, rx, robot)
        check("scan answers three one-byte datagrams", len(r) == 3 and all(len(d) == 1 for d in r), r)
        check("scan at start: right, front, left free", r == [bytes([FREE])] * 3, r)

        tx.sendto(bytes([DOWN]), robot)
        check("move down gets no reply", collect(rx, 0.4) == [])
        # At (2,1) facing down: right (1,1) free, front (2,2) obstacle, left (3,1) free.
        r = scan(tx, rx, robot)
        check("scan facing the obstacle: order right, front, left", r == [b"\x05", b"\x06", b"\x05"], r)

        tx.sendto(bytes([RIGHT]), robot)
        check("move right gets no reply", collect(rx, 0.4) == [])
        # At (3,1) facing right: right = down (3,2) free, front = wall, left = up (3,0) free.
        r = scan(tx, rx, robot)
        check("the arena wall reads as obstacle", r == [b"\x05", b"\x06", b"\x05"], r)

        tx.sendto(bytes([UP]), robot)
        check("move up gets no reply", collect(rx, 0.4) == [])
        # At (3,0) facing up: right = wall, front = wall, left = (2,0) free.
        r = scan(tx, rx, robot)
        check("facing up in the corner: right and front are the wall", r == [b"\x06", b"\x06", b"\x05"], r)

        tx.sendto(bytes([LEFT]), robot)
        collect(rx, 0.3)
        # At (2,0) facing left: right = up (wall), front (1,0) free, left = down (2,1) free.
        r = scan(tx, rx, robot)
        check("facing left: right is up", r == [b"\x06", b"\x05", b"\x05"], r)

        for bad in (b"", b"\x00", b"\x06", b"\x09", b"\x05\x05", b"hello"):
            tx.sendto(bad, robot)
        check("bad datagrams get no reply", collect(rx, 0.4) == [])
        r = scan(tx, rx, robot)
        check("robot still answers after bad datagrams", r == [b"\x06", b"\x05", b"\x05"], r)

        # Back-to-back scans: six datagrams, two identical triplets in order.
        tx.sendto(bytes([SCAN]), robot)
        tx.sendto(bytes([SCAN]), robot)
        r = [d for d, _ in collect(rx, 0.5)]
        check("two scans give two triplets", r == [b"\x06", b"\x05", b"\x05"] * 2, r)
    finally:
        emu.terminate()
        try:
            code = emu.wait(timeout=5)
        except subprocess.TimeoutExpired:
            emu.kill()
            code = None
        check("robot-emu exits cleanly on SIGTERM", code == 0, code)

    # A dropped reply: the host sees only two datagrams for that scan.
    emu, robot = start_emu(binary, work, rx.getsockname()[1], ["--fault", "drop:1:0"])
    try:
        r = scan(tx, rx, robot)
        check("fault drop:1:0 drops the right reading", r == [b"\x05", b"\x05"], r)
        r = scan(tx, rx, robot)
        check("the next scan is whole again", r == [b"\x05"] * 3, r)
    finally:
        emu.kill()
        emu.wait(timeout=5)

    print(f"{passed} passed, {failed} failed")
    return 0 if failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

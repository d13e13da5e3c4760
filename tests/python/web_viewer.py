#!/usr/bin/env python3
"""The live web view (docs/viewer.md) in a real headless browser: Debian's
Chromium driven by Playwright (its own browser download disabled).

--mode live: opens the page while the run goes on, records every distinct grid
  state seen (from each cell's data-state), waits for the outcome, then checks the
  final grid against final_map.txt cell for cell, the raster's spike counts of
  every population, and that the JS console had no errors. Measures the delay
  from a map update leaving the viewer to the page having painted it (p50/p99)
  and the page's data rate. Saves a screenshot.
--mode late: a browser connecting after the run ended must see the complete
  final map and the outcome at once (the snapshot).
--mode playback: a recording played by `hipponav view --file`: waits for the
  final map, then works the time slider like a user: pause, drag to the start
  (the map goes back to the run's first state and stays there), drag to the
  end (the final map again), play. Saves a screenshot of the start.

Prints `READY` once the browser runs (the caller may then start the run), a
`RESULT {json}` line, and `N passed, 0 failed`; exits 1 on any failed check.
"""
import argparse
import json
import os
import sys
import time

CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]

GRID_JS = """() => Array.from(document.querySelectorAll('#grid .cell')).map(
  c => [+c.dataset.x, +c.dataset.y, c.dataset.state === undefined ? -1 : +c.dataset.state])"""


def pct(v, p):
    if not v:
        return None
    s = sorted(v)
    return s[min(len(s) - 1, int(round(p / 100.0 * (len(s) - 1))))]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--final-map", required=True, help="the run's final_map.txt")
    ap.add_argument("--screenshot", required=True)
    ap.add_argument("--mode", choices=["live", "late", "playback"], default="live")
    ap.add_argument("--timeout", type=float, default=120)
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--min-states", type=int, default=3)
    a = ap.parse_args()

    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("SKIP: python playwright missing")
        return 0
    if not os.path.exists(a.chromium):
        print(f"SKIP: chromium missing at {a.chromium}")
        return 0

    passed, failed = [], []

    def check(ok, what):
        (passed if ok else failed).append(what)
        print(("ok   " if ok else "FAIL ") + what, flush=True)

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=a.chromium, args=CHROMIUM_ARGS, headless=True)
        page = browser.new_page(viewport={"width": 1280, "height": 1100})
        console_errors = []
        page.on("console", lambda m: console_errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: console_errors.append(f"page error: {e}"))
        print("READY", flush=True)

        t0 = time.time()
        # The server may not be up yet (the run starts after READY).
        while True:
            try:
                page.goto(a.url, wait_until="load", timeout=5000)
                break
            except Exception as e:  # noqa: BLE001 - any connection error: retry
                if time.time() - t0 > a.timeout:
                    print(f"FAIL page {a.url} did not load: {e}")
                    return 1
                time.sleep(0.2)
        page.wait_for_function("() => window.hn && window.hn.snapshots >= 1", timeout=a.timeout * 1000)
        if a.mode == "playback":
            return playback(page, a, browser, check, passed, failed, console_errors)

        states_seen = []
        last = None
        t_open = time.time()
        while True:
            g = page.evaluate(GRID_JS)
            sig = tuple(s for _, _, s in g)
            if sig != last:
                states_seen.append(sig)
                last = sig
            if page.evaluate("() => document.getElementById('outcome').dataset.done === 'true'"):
                break
            if time.time() - t_open > a.timeout:
                print("FAIL no outcome on the page within the timeout")
                break
            time.sleep(0.05)
        # The outcome comes with the map-store's `done`: every update was sent before.
        time.sleep(0.3)
        grid = page.evaluate(GRID_JS)
        hn = page.evaluate("() => ({lat: window.hn.latencies, cells: window.hn.cellEvents,"
                           " counts: window.hn.counts, bytes: window.hn.bytes, snaps: window.hn.snapshots,"
                           " outcome: window.hn.outcome, problems: window.hn.problems})")
        raster = page.evaluate("() => { const r = document.getElementById('raster');"
                               " return {ol: +r.dataset.ol, il: +r.dataset.il, ppc: +r.dataset.ppc}; }")
        elapsed = time.time() - t_open
        os.makedirs(os.path.dirname(os.path.abspath(a.screenshot)), exist_ok=True)
        page.screenshot(path=a.screenshot, full_page=True)
        stats = json.loads(page.evaluate("async () => (await fetch('/stats')).text()"))
        browser.close()

    final = json.load(open(a.final_map))
    h, w = len(final), len(final[0])
    check(len(grid) == w * h, f"page grid has {len(grid)} cells, final_map.txt {w}x{h}")
    diffs = [(x, y, s, final[y][x]) for x, y, s in grid
             if 0 <= y < h and 0 <= x < w and s != final[y][x]]
    check(not diffs, f"page grid equals final_map.txt cell for cell (differences (x,y,page,file): {diffs[:10]})")
    check(hn["outcome"] is not None and "final_map.txt" in hn["outcome"].get("files", []),
          f"outcome shown with the output files ({hn['outcome']})")
    check(not console_errors, f"no JS console errors ({console_errors[:5]})")
    check(os.path.getsize(a.screenshot) > 1000, f"screenshot {a.screenshot}")
    res = {"mode": a.mode, "states_seen": len(states_seen), "map_events": hn["cells"],
           "snapshots": hn["snaps"], "raster_counts": raster, "problems": hn["problems"],
           "page_bytes": hn["bytes"], "seconds_open": round(elapsed, 2), "server": stats}
    if a.mode == "live":
        # Intermediate: neither the first grid seen nor the final one.
        inter = [s for s in states_seen[1:-1]]
        check(len(inter) >= a.min_states,
              f"{len(inter)} intermediate map states seen (need >= {a.min_states})")
        for pop in ("ol", "il", "ppc"):
            check(raster[pop] > 0, f"raster shows {pop} spikes ({raster[pop]})")
        lat = hn["lat"]
        check(len(lat) > 0, f"{len(lat)} map update delays measured")
        res.update({"delay_ms_p50": pct(lat, 50), "delay_ms_p99": pct(lat, 99),
                    "delay_ms_max": max(lat) if lat else None, "delays": len(lat),
                    "page_rate_bytes_per_s": round(hn["bytes"] / max(elapsed, 1e-3))})
    else:
        check(hn["snaps"] >= 1 and hn["cells"] == 0,
              f"late page got the map from its snapshot ({hn['snaps']} snapshot(s), {hn['cells']} cell events)")
    print("RESULT " + json.dumps(res), flush=True)
    print(f"{len(passed)} passed, {len(failed)} failed")
    return 1 if failed else 0


def explored(grid):
    return sum(1 for _, _, st in grid if st > 0)


def wait_grid(page, pred, timeout):
    t0 = time.time()
    while True:
        g = page.evaluate(GRID_JS)
        if pred(g):
            return g, True
        if time.time() - t0 > timeout:
            return g, False
        time.sleep(0.05)


def playback(page, a, browser, check, passed, failed, console_errors):
    final = json.load(open(a.final_map))
    want = lambda g: all(0 <= y < len(final) and 0 <= x < len(final[0]) and st == final[y][x]
                         for x, y, st in g) and len(g) == len(final) * len(final[0])
    g, ok = wait_grid(page, want, a.timeout)
    check(ok, "the recording plays to the final map")
    check(page.evaluate("() => !document.getElementById('playback').hidden"), "the player bar is shown")
    n_final = explored(g)
    page.click("#pb-toggle")  # pause
    page.wait_for_function("() => document.getElementById('playback').dataset.paused === 'true'",
                           timeout=a.timeout * 1000)
    slide = "v => { const s = document.getElementById('pb-slider'); s.value = v;" \
            " s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change')); }"
    page.evaluate(slide, 0)
    g0, ok = wait_grid(page, lambda g: explored(g) < n_final, a.timeout)
    check(ok, f"dragged to the start: {explored(g0)} explored cells, {n_final} at the end")
    time.sleep(0.3)
    still = page.evaluate(GRID_JS)
    check(still == g0, "paused at the start: the map stays")
    os.makedirs(os.path.dirname(os.path.abspath(a.screenshot)), exist_ok=True)
    page.screenshot(path=a.screenshot, full_page=True)
    label = page.evaluate("() => document.getElementById('pb-time').textContent")
    check(label.startswith("0.000 /"), f"the time label says the start ({label!r})")
    page.evaluate(slide, page.evaluate("() => +document.getElementById('pb-slider').max"))
    _, ok = wait_grid(page, want, a.timeout)
    check(ok, "dragged to the end: the final map again")
    page.click("#pb-toggle")  # play
    page.wait_for_function("() => document.getElementById('playback').dataset.paused === 'false'",
                           timeout=a.timeout * 1000)
    check(not console_errors, f"no JS console errors ({console_errors[:5]})")
    browser.close()
    print("RESULT " + json.dumps({"mode": "playback", "explored_at_start": explored(g0),
                                  "explored_at_end": n_final}), flush=True)
    print(f"{len(passed)} passed, {len(failed)} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

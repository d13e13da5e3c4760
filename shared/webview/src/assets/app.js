// hipponav live view (docs/viewer.md). Plain JS, no framework: one EventSource,
// a snapshot on every (re)connect, then incremental events. Read-only.
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  const SVGNS = "http://www.w3.org/2000/svg";
  const RASTER_TICKS = 2500; // ticks shown in the scrolling raster
  const MAX_SPIKES = 30000;  // spikes kept in the page
  // What a test (or a curious user) can read: window.hn.
  const hn = window.hn = {
    snapshots: 0, cellEvents: 0, latencies: [], counts: { ol: 0, il: 0, ppc: 0 },
    outcome: null, problems: 0, bytes: 0,
  };
  let S = null;           // the current state (from the snapshot, then updated)
  let cellEls = [];       // index = y * w + x
  let spikes = [];        // [tick, popIndex, neuron]
  let rasterDirty = true;
  let cellPx = 48;

  function colourOf(s) {
    const l = S && S.legend[s];
    return l ? l.colour : "#ff00ff";
  }

  function buildGrid() {
    const g = S.grid, grid = $("grid");
    cellPx = Math.max(4, Math.min(48, Math.floor(560 / Math.max(g.w, g.h))));
    grid.style.setProperty("--cell", cellPx + "px");
    grid.style.gridTemplateColumns = "repeat(" + g.w + ", " + cellPx + "px)";
    grid.dataset.w = g.w; grid.dataset.h = g.h;
    grid.replaceChildren();
    cellEls = [];
    const walls = new Set(g.obstacles);
    for (let y = 0; y < g.h; y++) {
      for (let x = 0; x < g.w; x++) {
        const d = document.createElement("div");
        const p = y * g.w + x + 1;
        d.className = "cell" + (walls.has(p) ? " wall" : "");
        d.dataset.x = x; d.dataset.y = y; d.dataset.pos = p;
        if (cellPx >= 28) {
          const n = document.createElement("span");
          n.textContent = p;
          d.appendChild(n);
        }
        grid.appendChild(d);
        cellEls.push(d);
      }
    }
    S.states.forEach((s, i) => setCell(i, s));
    $("gridname").textContent = g.name + " (" + g.w + "×" + g.h + ")";
    const legend = $("legend");
    legend.replaceChildren();
    for (const l of S.legend) {
      const li = document.createElement("li");
      const sw = document.createElement("i");
      sw.style.background = l.colour;
      li.appendChild(sw);
      li.appendChild(document.createTextNode(l.code + " " + l.label));
      legend.appendChild(li);
    }
  }

  function setCell(i, s) {
    const d = cellEls[i];
    if (!d) return;
    d.dataset.state = s;
    d.style.background = colourOf(s);
    d.title = "(" + d.dataset.x + "," + d.dataset.y + ") " + (S.legend[s] ? S.legend[s].label : s);
  }

  function centre(c) {
    return [c[0] * cellPx + cellPx / 2, c[1] * cellPx + cellPx / 2];
  }

  function drawOverlay() {
    const g = S.grid, svg = $("overlay");
    svg.setAttribute("width", g.w * cellPx);
    svg.setAttribute("height", g.h * cellPx);
    svg.replaceChildren();
    const el = (name, attrs) => {
      const e = document.createElementNS(SVGNS, name);
      for (const k in attrs) e.setAttribute(k, attrs[k]);
      svg.appendChild(e);
      return e;
    };
    const r = Math.max(2, cellPx * 0.22);
    const [sx, sy] = centre(g.start);
    el("circle", { cx: sx, cy: sy, r: r, fill: "none", stroke: "#000", "stroke-width": 2, id: "startmark" });
    const [gx, gy] = centre(g.goal);
    el("rect", { x: gx - r, y: gy - r, width: 2 * r, height: 2 * r, fill: "none", stroke: "#000", "stroke-width": 2, id: "goalmark" });
    if (S.path.length > 0) {
      el("polyline", {
        id: "path", points: S.path.map((c) => centre(c).join(",")).join(" "),
        fill: "none", stroke: "#1f4e9c", "stroke-width": Math.max(1, cellPx / 12), "stroke-opacity": 0.8,
      });
    }
    if (S.pose) {
      const [x, y] = centre([S.pose.x, S.pose.y]);
      const rot = { up: 0, right: 90, down: 180, left: 270 }[S.pose.heading] || 0;
      const k = cellPx * 0.35;
      el("polygon", {
        id: "robotmark", points: [[0, -k], [k * 0.7, k * 0.7], [-k * 0.7, k * 0.7]].map((p) => p.join(",")).join(" "),
        transform: "translate(" + x + "," + y + ") rotate(" + rot + ")", fill: "#d35400", stroke: "#000",
        "data-x": S.pose.x, "data-y": S.pose.y, "data-heading": S.pose.heading,
      });
    }
  }

  function showProgress() {
    const p = S.progress || {};
    $("p-iter").textContent = p.iteration === undefined ? "–" : p.iteration;
    $("p-tick").textContent = S.tick;
    $("p-robot").textContent = S.pose ? "(" + S.pose.x + "," + S.pose.y + ") facing " + S.pose.heading : "–";
    $("p-path").textContent = p.path_len === undefined ? S.path.length + " cells visited" : p.path_len + " cells (" + S.path.length + " visited)";
    $("p-decision").textContent = p.decision || "–";
    $("p-ppc").textContent = S.ppc ? S.ppc.command + " (tick " + S.ppc.tick + ")" : "–";
    $("p-cmd").textContent = S.cmd ? S.cmd.what + " (seq " + S.cmd.seq + ")" : "–";
  }

  function showElapsed() {
    if (!S) return;
    const end = S.outcome && S.outcome.at_ms ? S.outcome.at_ms : Date.now();
    $("p-elapsed").textContent = ((end - S.started_ms) / 1000).toFixed(1) + " s";
  }

  function showServices() {
    const tb = $("services").tBodies[0];
    tb.replaceChildren();
    for (const name of Object.keys(S.services).sort()) {
      const s = S.services[name];
      const tr = document.createElement("tr");
      tr.dataset.service = name;
      const a = document.createElement("th"); a.textContent = name;
      const b = document.createElement("td"); b.textContent = s.state; b.className = "state-" + s.state;
      const c = document.createElement("td"); c.textContent = s.detail;
      tr.append(a, b, c);
      tb.appendChild(tr);
    }
  }

  function showOutcome() {
    const o = S.outcome, box = $("outcome");
    hn.outcome = o;
    if (!o) { box.dataset.done = "false"; box.textContent = (S.progress && S.progress.result) || "running…"; return; }
    box.dataset.done = "true";
    box.dataset.ok = (o.ok === null || o.ok === undefined) ? "unknown" : String(o.ok);
    box.replaceChildren(document.createTextNode(o.text));
    if (o.files && o.files.length) {
      const p = document.createElement("div");
      p.textContent = "outputs in " + o.dir + ": ";
      o.files.forEach((f, i) => {
        const a = document.createElement("a");
        a.href = "/out/" + encodeURIComponent(f);
        a.textContent = f;
        a.className = "output";
        a.dataset.path = o.dir + "/" + f;
        if (i) p.appendChild(document.createTextNode(", "));
        p.appendChild(a);
      });
      box.appendChild(p);
    }
  }

  function addProblem(text) {
    const li = document.createElement("li");
    li.textContent = text;
    const ul = $("problems");
    ul.appendChild(li);
    while (ul.children.length > 20) ul.removeChild(ul.firstChild);
  }

  function setCounts(c) {
    hn.counts = { ol: c[0], il: c[1], ppc: c[2] };
    const r = $("raster");
    r.dataset.ol = c[0]; r.dataset.il = c[1]; r.dataset.ppc = c[2];
  }

  function addSpikes(list) {
    for (const s of list) spikes.push(s);
    if (spikes.length > MAX_SPIKES) spikes = spikes.slice(spikes.length - MAX_SPIKES);
    rasterDirty = true;
  }

  function drawRaster() {
    rasterDirty = false;
    const cv = $("raster"), ctx = cv.getContext("2d");
    const pops = S.populations, gap = 6, left = 150;
    const rows = pops.reduce((a, p) => a + p.size, 0);
    const rowH = Math.max(2, Math.min(8, Math.floor(400 / Math.max(1, rows))));
    const h = rows * rowH + gap * (pops.length + 1) + 16;
    if (cv.height !== h) cv.height = h;
    const w = cv.width;
    ctx.clearRect(0, 0, w, h);
    const end = Math.max(S.tick, spikes.length ? spikes[spikes.length - 1][0] : 0);
    const start = Math.max(0, end - RASTER_TICKS);
    const sx = (w - left - 10) / RASTER_TICKS;
    const colours = ["#1f4e9c", "#2e7d32", "#c0392b"];
    let y0 = gap;
    const offs = [];
    ctx.font = "11px sans-serif";
    pops.forEach((p, i) => {
      offs.push(y0);
      ctx.fillStyle = "#f2f2f2";
      ctx.fillRect(left, y0, w - left - 10, p.size * rowH);
      ctx.fillStyle = "#333";
      ctx.fillText(p.label + " (" + p.size + ")", 4, y0 + Math.min(p.size * rowH, 12));
      y0 += p.size * rowH + gap;
    });
    for (const [t, pi, n] of spikes) {
      if (t < start) continue;
      const p = pops[pi];
      if (!p || n >= p.size) continue;
      ctx.fillStyle = colours[pi];
      ctx.fillRect(left + (t - start) * sx, offs[pi] + n * rowH, Math.max(1.5, sx), rowH - (rowH > 2 ? 1 : 0));
    }
    ctx.fillStyle = "#333";
    ctx.fillText("tick " + start, left, h - 3);
    const lbl = "tick " + end;
    ctx.fillText(lbl, w - 10 - ctx.measureText(lbl).width, h - 3);
  }

  function onSnapshot(m) {
    S = m;
    hn.snapshots++;
    spikes = m.spikes.slice();
    $("robot").textContent = "robot " + m.robot;
    $("source").textContent = "from " + m.source;
    buildGrid();
    drawOverlay();
    showProgress();
    showServices();
    showOutcome();
    setCounts(m.counts);
    $("problems").replaceChildren();
    m.problems.forEach(addProblem);
    hn.problems = m.bad_messages;
    $("nproblems").textContent = m.bad_messages;
    rasterDirty = true;
  }

  function onEvent(m) {
    switch (m.t) {
      case "snapshot": onSnapshot(m); return;
      case "cell": {
        const i = m.y * S.grid.w + m.x;
        S.states[i] = m.s;
        setCell(i, m.s);
        hn.cellEvents++;
        const ts = m.ts;
        // Shown = after the next frame is painted.
        requestAnimationFrame(() => { hn.latencies.push(Date.now() - ts); });
        return;
      }
      case "pose": {
        S.pose = m.pose;
        const last = S.path[S.path.length - 1];
        if (!last || last[0] !== m.pose.x || last[1] !== m.pose.y) S.path.push([m.pose.x, m.pose.y]);
        drawOverlay();
        showProgress();
        return;
      }
      case "progress": S.progress = m.progress; S.tick = Math.max(S.tick, m.progress.tick); showProgress(); showOutcome(); return;
      case "cmd": S.cmd = m.cmd; showProgress(); return;
      case "status":
        S.services[m.service] = { state: m.state, detail: m.detail, pid: m.pid };
        showServices();
        return;
      case "spikes":
        addSpikes(m.spikes);
        S.tick = Math.max(S.tick, m.tick);
        S.ppc = m.ppc;
        setCounts(m.counts);
        showProgress();
        if (m.dropped) $("rasterinfo").textContent = "(" + m.dropped + " spikes not drawn: too many in one batch)";
        return;
      case "outcome": m.outcome.at_ms = Date.now(); S.outcome = m.outcome; showOutcome(); showElapsed(); return;
      case "problem":
        addProblem(m.text);
        hn.problems = m.count;
        $("nproblems").textContent = m.count;
        return;
      case "note": $("outcome").textContent = m.text; return;
      default: return; // newer server: ignore what this page does not know
    }
  }

  function connect() {
    const es = new EventSource("/events");
    const conn = $("conn");
    es.onopen = () => { conn.dataset.state = "live"; conn.textContent = "live"; $("banner").hidden = true; };
    es.onerror = () => {
      conn.dataset.state = "lost";
      conn.textContent = (S && S.outcome) ? "run over, server gone" : "connection lost, retrying…";
      // EventSource reconnects by itself and then gets a fresh snapshot.
    };
    es.onmessage = (e) => {
      hn.bytes += e.data.length;
      let m;
      try { m = JSON.parse(e.data); } catch (err) {
        const b = $("banner"); b.hidden = false; b.textContent = "bad message from the server: " + err;
        return;
      }
      if (m.t !== "snapshot" && !S) return;
      onEvent(m);
    };
  }

  $("showobst").addEventListener("change", (e) => {
    $("grid").classList.toggle("showobst", e.target.checked);
  });
  function frame() {
    if (S && rasterDirty) drawRaster();
    requestAnimationFrame(frame);
  }
  requestAnimationFrame(frame);
  setInterval(showElapsed, 500);

  // A recording (hipponav view --file) has a player: pause, play, seek. A seek
  // rebuilds the view on the server, which sends every page a new snapshot.
  // A live view answers 204 (nothing to play) and shows no bar.
  function playback() {
    const bar = $("playback"), slider = $("pb-slider"), toggle = $("pb-toggle");
    let dragging = false;
    const show = (p) => {
      bar.hidden = false;
      slider.max = p.duration_ms;
      if (!dragging) slider.value = p.at_ms;
      $("pb-time").textContent = (p.at_ms / 1000).toFixed(3) + " / " + (p.duration_ms / 1000).toFixed(3) + " s";
      toggle.textContent = p.paused ? "play" : "pause";
      bar.dataset.paused = p.paused;
      bar.dataset.ended = p.ended;
    };
    const order = (what) => fetch("/playback/" + what, { method: "POST" })
      .then((r) => r.ok ? r.json() : null).then((p) => p && show(p)).catch(() => {});
    const poll = () => fetch("/playback").then((r) => r.status === 200 ? r.json() : null)
      .then((p) => { if (p) { show(p); setTimeout(poll, 250); } }).catch(() => {});
    slider.addEventListener("input", () => { dragging = true; });
    slider.addEventListener("change", () => {
      dragging = false;
      order("seek?t=" + encodeURIComponent(slider.value));
    });
    toggle.addEventListener("click", () => order(toggle.textContent === "play" ? "play" : "pause"));
    poll();
  }
  playback();
  connect();
})();

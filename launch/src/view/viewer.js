// The episode viewer of `mrta view` (docs/view.md). It reads the data the Rust side wrote into
// the page (#episode: flat arrays, see "The data" in docs/view.md), builds each robot's legs
// and each task's deliveries once, then draws the state at simulated time t on canvases.
// Nothing is fetched; no DOM node per task or robot.
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("episode").textContent);
  const N = D.tasks.length / 4, M = D.robots[0], ND = D.dec.length / 3;
  const SPEED = D.robots[1], RMAX = D.robots[2], CAP = D.robots[3];
  // A mixed fleet (SPEC 7.1): robot r's own speed, range and capacity in D.rv.
  const MIXED = D.rv.length === 3 * M;
  const capOf = (r) => (MIXED ? D.rv[3 * r + 2] : CAP), rmaxOf = (r) => (MIXED ? D.rv[3 * r + 1] : RMAX);
  const END = D.end, COMM = D.comm;
  const SIDE = D.map[0], MARGIN = D.map[1];
  const COL = {
    open: "#4e79a7", partly: "#f28e2b", done: "#59a14f", missed: "#e15759",
    depot: "#7b2cbf", robot: "#222222", link: "#b07aa1", payload: "#3b6fb6", range: "#8cc084",
  };
  const $ = (id) => document.getElementById(id);
  const fmt = (x, d) => (d === undefined ? x.toFixed(1) : x.toFixed(d));

  // ---- The map transform: the bounding box of the depot and the tasks, scaled alike on both
  // axes into the square MARGIN..SIDE-MARGIN, centred, y up (the same as `map_pixel` in Rust).
  let x0 = D.depot[0], y0 = D.depot[1], x1 = x0, y1 = y0;
  for (let i = 0; i < N; i++) {
    const x = D.tasks[4 * i], y = D.tasks[4 * i + 1];
    x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y);
  }
  const span = Math.max(x1 - x0, y1 - y0) || 1;
  const inner = SIDE - 2 * MARGIN, scale = inner / span;
  const ox = MARGIN + (inner - (x1 - x0) * scale) / 2, oy = MARGIN + (inner - (y1 - y0) * scale) / 2;
  const px = (x) => ox + (x - x0) * scale, py = (y) => oy + (y1 - y) * scale;

  // ---- Tasks (id i + 1 at index i) and targets (0 the depot, i the task i).
  const tx = new Float64Array(N + 1), ty = new Float64Array(N + 1);
  const demand = new Int32Array(N + 1), deadline = new Float64Array(N + 1);
  tx[0] = D.depot[0]; ty[0] = D.depot[1];
  for (let i = 1; i <= N; i++) {
    tx[i] = D.tasks[4 * i - 4]; ty[i] = D.tasks[4 * i - 3];
    demand[i] = D.tasks[4 * i - 2]; deadline[i] = D.tasks[4 * i - 1];
  }
  const radius = (i) => 2 + 1.3 * Math.sqrt(demand[i]);
  // Release times (SPEC 7.2): a task exists from its release on; 0 without releases.
  const release = new Float64Array(N + 1);
  const RELEASES = D.rel.length === N;
  if (RELEASES) for (let i = 1; i <= N; i++) release[i] = D.rel[i - 1];

  // ---- Decisions, legs (one per decision that moves), arrivals in world order.
  const dt = new Float64Array(ND), dr = new Int32Array(ND), dc = new Int32Array(ND);
  for (let n = 0; n < ND; n++) { dt[n] = D.dec[3 * n]; dr[n] = D.dec[3 * n + 1]; dc[n] = D.dec[3 * n + 2]; }
  const legs = [];               // {n, r, dep, arr, from, to, got, at}
  const robotLegs = [], robotDecs = [];
  for (let k = 0; k < M; k++) { robotLegs.push([]); robotDecs.push([]); }
  const place = new Int32Array(M); // where each robot's last leg goes (0 = depot)
  const open = new Array(M).fill(null);
  for (let n = 0, li = 0; n < ND; n++) {
    const r = dr[n];
    robotDecs[r].push(n);
    if (open[r]) { open[r].at = n; open[r] = null; } // the arrival is this decision's event
    if (dc[n] < 0) continue;
    const leg = { n, r, dep: dt[n], arr: D.arr[2 * li], got: D.arr[2 * li + 1], from: place[r], to: dc[n], at: -1 };
    li++;
    place[r] = dc[n];
    legs.push(leg); robotLegs[r].push(leg);
    if (leg.got >= 0) open[r] = leg;
  }
  const retiredAt = new Float64Array(M).fill(Infinity), failedAt = new Float64Array(M).fill(Infinity);
  for (let n = 0; n < ND; n++) if (dc[n] === -2) retiredAt[dr[n]] = dt[n];
  for (let f = 0; f + 1 < D.fail.length; f += 2) failedAt[D.fail[f]] = D.fail[f + 1];

  // Each task's deliveries in the order the world made them: [time, robot, units, left after].
  const taskLegs = [];
  for (let i = 0; i <= N; i++) taskLegs.push([]);
  for (const l of legs) if (l.to > 0) taskLegs[l.to].push(l);
  const deliveries = taskLegs.map((ls, i) => {
    const got = ls.filter((l) => l.got >= 0).sort((a, b) => a.at - b.at);
    let left = demand[i];
    return got.map((l) => { left -= l.got; return [l.arr, l.r, l.got, left]; });
  });
  const doneAt = new Float64Array(N + 1).fill(Infinity);
  for (let i = 1; i <= N; i++) for (const d of deliveries[i]) if (d[3] === 0 && d[2] > 0) doneAt[i] = d[0];

  // Last index with a[idx] <= t in a sorted accessor, or -1.
  function lastAtOrBefore(len, get, t) {
    let lo = 0, hi = len - 1, ans = -1;
    while (lo <= hi) {
      const mid = (lo + hi) >> 1;
      if (get(mid) <= t) { ans = mid; lo = mid + 1; } else hi = mid - 1;
    }
    return ans;
  }

  const S = { OPEN: 0, PARTLY: 1, DONE: 2, MISSED: 3, LATER: 4 };
  const stateNames = ["open", "partly served", "done", "missed", "not released yet"];
  function taskLeft(i, t) {
    const ds = deliveries[i];
    const k = lastAtOrBefore(ds.length, (j) => ds[j][0], t);
    return k < 0 ? demand[i] : ds[k][3];
  }
  function taskState(i, t) {
    if (doneAt[i] <= t) return S.DONE;
    if (deadline[i] < t || t >= END) return S.MISSED;
    if (t < release[i]) return S.LATER;
    return taskLeft(i, t) < demand[i] ? S.PARTLY : S.OPEN;
  }

  // A robot's position at t: on its leg (interpolated), at its last target, or where it failed.
  function position(r, t) {
    t = Math.min(t, failedAt[r]);
    const ls = robotLegs[r];
    const k = lastAtOrBefore(ls.length, (j) => ls[j].dep, t);
    if (k < 0) return [tx[0], ty[0]];
    const l = ls[k];
    if (t >= l.arr || l.arr <= l.dep) return [tx[l.to], ty[l.to]];
    const f = (t - l.dep) / (l.arr - l.dep);
    return [tx[l.from] + (tx[l.to] - tx[l.from]) * f, ty[l.from] + (ty[l.to] - ty[l.from]) * f];
  }
  const dist = (a, b) => Math.hypot(tx[a] - tx[b], ty[a] - ty[b]);
  // Payload and range over time (SPEC 2: range drops by a leg's length when it starts; the
  // depot refills; a task takes what was delivered): [time, payload, range] change points.
  const fleet = [];
  for (let r = 0; r < M; r++) {
    const ch = [[0, capOf(r), rmaxOf(r)]];
    let c = capOf(r), R = rmaxOf(r);
    for (const l of robotLegs[r]) {
      R -= dist(l.from, l.to);
      ch.push([l.dep, c, R]);
      if (l.got < 0 || l.arr >= failedAt[r]) break;
      if (l.to === 0) { c = capOf(r); R = rmaxOf(r); } else c -= l.got;
      ch.push([l.arr, c, R]);
    }
    fleet.push(ch);
  }
  function robotAt(r, t) {
    const ch = fleet[r];
    const k = lastAtOrBefore(ch.length, (j) => ch[j][0], t);
    const ls = robotLegs[r];
    const li = lastAtOrBefore(ls.length, (j) => ls[j].dep, t);
    const leg = li >= 0 && t < ls[li].arr ? ls[li] : null;
    let what = leg ? (leg.to === 0 ? "to the depot" : "to task " + leg.to) : "standing";
    if (t >= retiredAt[r]) what = "retired";
    if (t >= failedAt[r]) what = "failed";
    return { payload: ch[k][1], range: ch[k][2], leg, what };
  }

  // ---- Canvases at the screen's pixel density.
  function setup(canvas, w, h) {
    const dpr = window.devicePixelRatio || 1;
    canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr);
    canvas.style.width = w + "px"; canvas.style.height = h + "px";
    const g = canvas.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    return g;
  }
  const map = $("map"), g = setup(map, SIDE, SIDE);
  $("bar").style.top = SIDE + 4 + "px"; $("bar").style.width = SIDE + "px";
  $("side").style.left = SIDE + 16 + "px";
  const CW = 360, CH = 120;
  const chart = setup($("chart"), CW, CH);
  const rowH = M <= 24 ? 14 : Math.max(2, Math.floor(400 / M));
  const FH = Math.max(40, rowH * M);
  const fleetG = setup($("fleet"), CW, FH);

  // The done and missed curves, drawn once.
  const chartBase = document.createElement("canvas");
  const cb = setup(chartBase, CW, CH);
  const CL = 34, CR = 6, CT = 6, CB = 18;
  const cx = (t) => CL + (CW - CL - CR) * (END > 0 ? t / END : 0);
  const cy = (n) => CT + (CH - CT - CB) * (1 - (N > 0 ? n / N : 0));
  (function drawChartBase() {
    cb.fillStyle = "#fff"; cb.fillRect(0, 0, CW, CH);
    cb.strokeStyle = "#999"; cb.lineWidth = 1;
    cb.strokeRect(CL + 0.5, CT + 0.5, CW - CL - CR, CH - CT - CB);
    cb.fillStyle = "#555"; cb.font = "10px sans-serif";
    cb.textAlign = "right"; cb.fillText(String(N), CL - 3, CT + 8); cb.fillText("0", CL - 3, CH - CB);
    cb.textAlign = "left"; cb.fillText("0 s", CL, CH - 4);
    cb.textAlign = "right"; cb.fillText(fmt(END) + " s", CW - CR, CH - 4);
    const step = (times, colour) => {
      times.sort((a, b) => a - b);
      cb.strokeStyle = colour; cb.lineWidth = 2; cb.beginPath(); cb.moveTo(cx(0), cy(0));
      times.forEach((t, j) => { cb.lineTo(cx(t), cy(j)); cb.lineTo(cx(t), cy(j + 1)); });
      cb.lineTo(cx(END), cy(times.length)); cb.stroke();
    };
    const done = [], missed = [];
    for (let i = 1; i <= N; i++) {
      if (doneAt[i] < Infinity) done.push(doneAt[i]); else missed.push(Math.min(deadline[i], END));
    }
    step(done, COL.done); step(missed, COL.missed);
    cb.font = "11px sans-serif"; cb.textAlign = "left";
    cb.fillStyle = COL.done; cb.fillText("done " + done.length, CL + 6, CT + 13);
    cb.fillStyle = COL.missed; cb.fillText("missed " + missed.length, CL + 6, CT + 26);
  })();

  // ---- State of the view.
  let t = 0, playing = false, speed = 1, last = null, selected = null, hover = null;
  const speeds = [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000];
  speed = speeds.reduce((b, s) => (Math.abs(s - END / 30) < Math.abs(b - END / 30) ? s : b), 1);
  const sel = $("speed");
  for (const s of speeds) {
    const o = document.createElement("option");
    o.value = String(s); o.textContent = s + "x"; if (s === speed) o.selected = true; sel.appendChild(o);
  }
  const slider = $("slider");
  slider.max = String(END); slider.step = "any";

  const commText = COMM === null ? "unlimited" : COMM + " km";
  $("meta").textContent = "scenario " + D.scenario + " · result " + D.result + " · " + D.producer +
    ", engine " + D.engine + ", policy " + D.policy + ", seed " + D.seed + " · comm range " + commText +
    (MIXED ? " · a mixed fleet: speed, range and capacity per robot (default " : " · ") +
    "speed " + SPEED + " km/s, range " + RMAX + " km, capacity " + CAP + (MIXED ? ")" : "") +
    (RELEASES ? " · tasks released over time" : "");

  // Decision n's robots in range: a bit set in D.peers, PW base64 digits from n * PW, bit j of
  // digit c robot 6c + j (docs/view.md).
  const PW = Math.ceil(M / 6), HAS_PEERS = COMM !== null && D.peers.length === ND * PW;
  const B64 = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  function peersOf(n) {
    const out = [];
    for (let c = 0; c < PW; c++) {
      const d = B64.indexOf(D.peers[n * PW + c]);
      for (let j = 0; j < 6; j++) if (d & (1 << j)) out.push(6 * c + j);
    }
    return out;
  }

  // The current event: the last decision at or before t, or the one the decision buttons
  // stepped to (several decisions may share a time).
  let pinned = -1;
  function currentEvent(t) {
    if (pinned >= 0 && dt[pinned] === t) return pinned;
    return lastAtOrBefore(ND, (n) => dt[n], t);
  }

  function draw() {
    const P = new Array(M);
    for (let r = 0; r < M; r++) P[r] = position(r, t);
    g.fillStyle = "#fff"; g.fillRect(0, 0, SIDE, SIDE);
    g.strokeStyle = "#ddd"; g.lineWidth = 1;
    g.strokeRect(MARGIN - 12.5, MARGIN - 12.5, inner + 25, inner + 25);
    const ev = currentEvent(t);
    const live = (r) => t < retiredAt[r] && t < failedAt[r];
    // Comm range around every robot still deciding, then the current event's links.
    if (COMM !== null && $("circles").checked) {
      // One stroke per circle: much cheaper to rasterize than one path of overlapping ones.
      g.strokeStyle = "rgba(176,122,161,0.25)"; g.lineWidth = 1;
      for (let r = 0; r < M; r++) {
        if (!live(r)) continue;
        g.beginPath(); g.arc(px(P[r][0]), py(P[r][1]), COMM * scale, 0, 2 * Math.PI); g.stroke();
      }
    }
    // Where robots on a leg are going.
    g.strokeStyle = "rgba(0,0,0,0.12)"; g.lineWidth = 1; g.beginPath();
    for (let r = 0; r < M; r++) {
      const a = robotAt(r, t);
      if (!a.leg || t >= failedAt[r]) continue;
      g.moveTo(px(P[r][0]), py(P[r][1])); g.lineTo(px(tx[a.leg.to]), py(ty[a.leg.to]));
    }
    g.stroke();
    if (selected && selected.kind === "robot") {
      g.strokeStyle = "rgba(34,34,34,0.6)"; g.lineWidth = 1.5; g.beginPath();
      g.moveTo(px(tx[0]), py(ty[0]));
      for (const l of robotLegs[selected.id]) { if (l.dep > t) break; g.lineTo(px(tx[l.to]), py(ty[l.to])); }
      g.stroke();
    }
    // Tasks by state, one path per colour.
    const counts = [0, 0, 0, 0, 0];
    const byState = [[], [], [], [], []];
    for (let i = 1; i <= N; i++) { const s = taskState(i, t); counts[s]++; byState[s].push(i); }
    [S.DONE, S.MISSED, S.OPEN, S.PARTLY].forEach((s) => {
      g.fillStyle = COL[["open", "partly", "done", "missed"][s]]; g.beginPath();
      for (const i of byState[s]) {
        const x = px(tx[i]), y = py(ty[i]), rad = radius(i);
        g.moveTo(x + rad, y); g.arc(x, y, rad, 0, 2 * Math.PI);
      }
      g.fill();
    });
    // Tasks not released yet: a faint ring where they will appear.
    g.strokeStyle = "#bbb"; g.lineWidth = 1; g.beginPath();
    for (const i of byState[S.LATER]) {
      const x = px(tx[i]), y = py(ty[i]), rad = radius(i);
      g.moveTo(x + rad, y); g.arc(x, y, rad, 0, 2 * Math.PI);
    }
    g.stroke();
    for (const h of [hover, selected]) {
      if (!h || h.kind !== "task") continue;
      g.strokeStyle = "#000"; g.lineWidth = h === selected ? 2 : 1; g.beginPath();
      g.arc(px(tx[h.id]), py(ty[h.id]), radius(h.id) + 3, 0, 2 * Math.PI); g.stroke();
    }
    // The current event's links: the decider and the robots in its range.
    let evText = "before the first decision";
    if (ev >= 0) {
      const r = dr[ev], code = dc[ev];
      const what = code > 0 ? "task " + code : code === 0 ? "the depot" : code === -1 ? "wait" : "retire";
      evText = "decision " + (ev + 1) + "/" + ND + " at " + fmt(dt[ev], 2) + " s: robot " + r + " → " + what;
      if (HAS_PEERS) {
        const peers = peersOf(ev);
        evText += " · in range: " + (peers.length ? peers.join(", ") : "nobody");
        g.strokeStyle = COL.link; g.lineWidth = 2; g.beginPath();
        for (const k of peers) { g.moveTo(px(P[r][0]), py(P[r][1])); g.lineTo(px(P[k][0]), py(P[k][1])); }
        g.stroke();
      } else evText += " · in range: everyone (unlimited)";
      g.strokeStyle = COL.link; g.lineWidth = 2; g.beginPath();
      g.arc(px(P[r][0]), py(P[r][1]), 7, 0, 2 * Math.PI); g.stroke();
    }
    // Robots: a dot, hollow once retired, a cross where one failed.
    let moving = 0, atDepot = 0, retired = 0, failed = 0;
    for (let r = 0; r < M; r++) {
      const x = px(P[r][0]), y = py(P[r][1]);
      if (t >= failedAt[r]) { failed++; continue; }
      const a = robotAt(r, t);
      if (a.leg) moving++;
      else if (live(r) && P[r][0] === tx[0] && P[r][1] === ty[0]) atDepot++;
      g.beginPath(); g.arc(x, y, 3.5, 0, 2 * Math.PI);
      if (t >= retiredAt[r]) { retired++; g.strokeStyle = "#888"; g.lineWidth = 1.5; g.stroke(); }
      else { g.fillStyle = COL.robot; g.fill(); g.strokeStyle = "#fff"; g.lineWidth = 1; g.stroke(); }
      const hi = (selected && selected.kind === "robot" && selected.id === r) || (hover && hover.kind === "robot" && hover.id === r);
      if (hi) { g.strokeStyle = "#000"; g.lineWidth = 2; g.beginPath(); g.arc(x, y, 6.5, 0, 2 * Math.PI); g.stroke(); }
    }
    // Failed robots on top of the others: a red cross where each stopped.
    g.strokeStyle = "#d00000"; g.lineWidth = 2.5; g.beginPath();
    for (let r = 0; r < M; r++) {
      if (t < failedAt[r]) continue;
      const x = px(P[r][0]), y = py(P[r][1]);
      g.moveTo(x - 5, y - 5); g.lineTo(x + 5, y + 5); g.moveTo(x + 5, y - 5); g.lineTo(x - 5, y + 5);
    }
    g.stroke();
    // The depot last, on top: a square.
    const dx = px(tx[0]), dy = py(ty[0]);
    g.fillStyle = COL.depot; g.fillRect(dx - 7, dy - 7, 14, 14);
    g.strokeStyle = "#fff"; g.lineWidth = 1; g.strokeRect(dx - 7.5, dy - 7.5, 15, 15);
    if (atDepot > 0) {
      g.fillStyle = "#222"; g.font = "11px sans-serif"; g.textAlign = "left";
      g.fillText(atDepot + " at depot", dx + 10, dy - 8);
    }

    // Timeline, status, event.
    slider.value = String(t);
    $("clock").textContent = "t = " + fmt(t, 2) + " s / " + fmt(END, 2) + " s";
    $("event").textContent = evText;
    $("status").textContent = "done " + counts[S.DONE] + "/" + N + " · partly served " + counts[S.PARTLY] +
      " · open " + counts[S.OPEN] + " · missed " + counts[S.MISSED] +
      (RELEASES ? " · not released yet " + counts[S.LATER] : "") + " · robots: moving " + moving +
      ", at the depot " + atDepot + ", retired " + retired + ", failed " + failed;
    // Completion chart with the time cursor.
    chart.drawImage(chartBase, 0, 0, CW, CH);
    chart.strokeStyle = "#000"; chart.lineWidth = 1; chart.beginPath();
    chart.moveTo(cx(t) + 0.5, CT); chart.lineTo(cx(t) + 0.5, CH - CB); chart.stroke();
    // Payload and range per robot.
    fleetG.fillStyle = "#fff"; fleetG.fillRect(0, 0, CW, FH);
    const LW = rowH >= 10 ? 28 : 0, BW = (CW - LW - 8) / 2;
    fleetG.font = Math.min(11, rowH - 2) + "px sans-serif"; fleetG.textAlign = "right";
    for (let r = 0; r < M; r++) {
      const y = r * rowH, a = robotAt(r, t), h = Math.max(1, rowH - (rowH >= 6 ? 2 : 0));
      if (selected && selected.kind === "robot" && selected.id === r) { fleetG.fillStyle = "#ffe9a8"; fleetG.fillRect(0, y, CW, rowH); }
      else if (t >= failedAt[r]) { fleetG.fillStyle = "#f6c6c6"; fleetG.fillRect(0, y, CW, rowH); }
      else if (t >= retiredAt[r]) { fleetG.fillStyle = "#eee"; fleetG.fillRect(0, y, CW, rowH); }
      if (LW) { fleetG.fillStyle = "#555"; fleetG.fillText(String(r), LW - 4, y + rowH - 3); }
      fleetG.fillStyle = COL.payload; fleetG.fillRect(LW, y, BW * (a.payload / capOf(r)), h);
      fleetG.fillStyle = COL.range; fleetG.fillRect(LW + BW + 8, y, BW * Math.max(0, a.range / rmaxOf(r)), h);
    }
    if (selected) showInfo();
  }

  // ---- History of the selected task or robot.
  function showInfo() {
    const lines = [];
    if (selected.kind === "task") {
      const i = selected.id;
      lines.push("Task " + i + " at (" + fmt(tx[i], 3) + ", " + fmt(ty[i], 3) + ") km: demand " + demand[i] +
        ", deadline " + fmt(deadline[i], 2) + " s" +
        (release[i] > 0 ? ", released at " + fmt(release[i], 2) + " s" : "") + "; at t: " + stateNames[taskState(i, t)] + ", " + taskLeft(i, t) + " left");
      lines.push(doneAt[i] < Infinity ? "done at " + fmt(doneAt[i], 2) + " s" : "never done");
      for (const l of taskLegs[i].slice().sort((a, b) => a.dep - b.dep || a.n - b.n)) {
        let s = fmt(l.dep, 2) + " s  robot " + l.r + " sets off, arrives " + fmt(l.arr, 2) + " s: ";
        if (l.got < 0) s += "after the episode ended";
        else {
          const d = deliveries[i].find((x) => x[0] === l.arr && x[1] === l.r);
          s += l.got > 0 ? "delivers " + l.got + (d ? ", " + d[3] + " left" : "") : "delivers nothing (late or already done)";
        }
        lines.push((l.dep <= t ? "" : "(later) ") + s);
      }
    } else {
      const r = selected.id, a = robotAt(r, t);
      lines.push("Robot " + r + " at t: " + a.what + ", payload " + a.payload + "/" + capOf(r) + ", range " + fmt(a.range, 3) +
        "/" + rmaxOf(r) + " km" + (MIXED ? ", speed " + D.rv[3 * r] + " km/s" : ""));
      let li = 0;
      for (const n of robotDecs[r]) {
        let s = fmt(dt[n], 2) + " s  ";
        if (dc[n] >= 0) {
          const l = robotLegs[r][li++];
          s += (l.to === 0 ? "to the depot" : "to task " + l.to) + ", arrives " + fmt(l.arr, 2) + " s";
          s += l.got < 0 ? " (after the end)" : l.to === 0 ? ", refills" : ", delivers " + l.got;
        } else s += dc[n] === -1 ? "waits" : "retires";
        lines.push((dt[n] <= t ? "" : "(later) ") + s);
      }
      if (failedAt[r] < Infinity) lines.push(fmt(failedAt[r], 2) + " s  fails (SPEC 7.3)");
    }
    $("info").textContent = lines.join("\n");
  }

  // ---- Picking: the robot, else the task, under the pointer.
  function pick(mx, my) {
    let best = null, bd = 8;
    for (let r = 0; r < M; r++) {
      const p = position(r, t), d = Math.hypot(px(p[0]) - mx, py(p[1]) - my);
      if (d < bd) { bd = d; best = { kind: "robot", id: r }; }
    }
    if (best) return best;
    bd = Infinity;
    for (let i = 1; i <= N; i++) {
      const d = Math.hypot(px(tx[i]) - mx, py(ty[i]) - my);
      if (d <= radius(i) + 3 && d < bd) { bd = d; best = { kind: "task", id: i }; }
    }
    return best;
  }
  const tip = $("tip");
  map.addEventListener("mousemove", (e) => {
    const b = map.getBoundingClientRect(), mx = e.clientX - b.left, my = e.clientY - b.top;
    hover = pick(mx, my);
    if (!hover) tip.style.display = "none";
    else {
      if (hover.kind === "task") {
        const i = hover.id;
        tip.textContent = "task " + i + " · demand " + demand[i] + " · deadline " + fmt(deadline[i], 2) +
          " s · " + (release[i] > 0 ? "released " + fmt(release[i], 2) + " s · " : "") + stateNames[taskState(i, t)] + ", " + taskLeft(i, t) + " left";
      } else {
        const a = robotAt(hover.id, t);
        tip.textContent = "robot " + hover.id + " · " + a.what + " · payload " + a.payload + "/" + capOf(hover.id) +
          " · range " + fmt(a.range, 2) + " km";
      }
      tip.style.display = "block";
      tip.style.left = e.pageX + 12 + "px"; tip.style.top = e.pageY + 12 + "px";
    }
    if (!playing) draw();
  });
  map.addEventListener("mouseleave", () => { hover = null; tip.style.display = "none"; if (!playing) draw(); });
  map.addEventListener("click", (e) => {
    const b = map.getBoundingClientRect();
    selected = pick(e.clientX - b.left, e.clientY - b.top);
    if (!selected) $("info").textContent = "Nothing selected.";
    draw();
  });
  $("fleet").addEventListener("click", (e) => {
    const b = $("fleet").getBoundingClientRect(), r = Math.floor((e.clientY - b.top) / rowH);
    if (r >= 0 && r < M) { selected = { kind: "robot", id: r }; draw(); }
  });

  // ---- Timeline.
  function setPlaying(on) {
    playing = on && t < END;
    $("play").textContent = playing ? "pause" : "play";
    last = null;
    if (playing) requestAnimationFrame(frame);
  }
  function frame(now) {
    if (!playing) return;
    if (last !== null) { t = Math.min(END, t + ((now - last) / 1000) * speed); pinned = -1; }
    last = now;
    draw();
    if (t >= END) setPlaying(false); else requestAnimationFrame(frame);
  }
  // One decision on or back, one at a time even where several share a time.
  function jump(dir) {
    const c = currentEvent(t);
    const n = dir > 0 ? c + 1 : c >= 0 && dt[c] < t ? c : c - 1;
    if (n >= 0 && n < ND) { t = dt[n]; pinned = n; }
    draw();
  }
  $("play").addEventListener("click", () => { if (!playing && t >= END) t = 0; setPlaying(!playing); });
  $("next").addEventListener("click", () => jump(1));
  $("prev").addEventListener("click", () => jump(-1));
  sel.addEventListener("change", () => { speed = Number(sel.value); });
  slider.addEventListener("input", () => { t = Number(slider.value); pinned = -1; draw(); });
  $("circles").addEventListener("change", draw);
  document.addEventListener("keydown", (e) => {
    if (e.target && e.target.tagName === "SELECT") return;
    if (e.key === " ") { e.preventDefault(); $("play").click(); }
    else if (e.key === "ArrowRight") { e.preventDefault(); jump(1); }
    else if (e.key === "ArrowLeft") { e.preventDefault(); jump(-1); }
  });
  if (COMM === null) $("circleslabel").style.display = "none";

  // The address may pick the start: #t=SECONDS (or #t=end), &robot=K or &task=I selected.
  for (const part of location.hash.replace(/^#/, "").split("&")) {
    const [k, v] = part.split("=");
    if (k === "t") t = v === "end" ? END : Math.max(0, Math.min(END, Number(v) || 0));
    if (k === "robot" && Number(v) >= 0 && Number(v) < M) selected = { kind: "robot", id: Number(v) };
    if (k === "task" && Number(v) >= 1 && Number(v) <= N) selected = { kind: "task", id: Number(v) };
  }
  draw();
  document.title = "ready: " + N + " tasks, " + M + " robots, " + ND + " decisions";
})();

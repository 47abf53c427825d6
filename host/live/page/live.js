// canarm's live page: a small client of the run's Foxglove WebSocket server (its own
// protocol: serverInfo/advertise as text, subscribe, binary message data frames), drawing
// the arm, its paths, torques, errors and the drives' states, <= 15 redraws/s. Three stacked
// canvases keep a redraw cheap: the static frame drawn once, the paths only by their new
// segments, and only the arm, the strip charts and the states redrawn whole.
// Every update received (/live/page) is kept in window.canarmUpdates (for tests).
"use strict";

window.canarmUpdates = [];

(function () {
  const SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"];
  const OP_MESSAGE_DATA = 0x01;
  const REDRAW_MS = 1000 / 15; // the browser's work is what a lockstep run pays (docs/live-view.md)
  const WINDOW_S = 10; // the strip charts' span of simulated time
  // One message per update: the state, reference, torques and drives of /live/page (the other
  // topics are Foxglove's); the errors are q_meas - q_ref, drawn from them.
  const PAGE_TOPIC = "/live/page";
  const decoder = new TextDecoder();

  const canvas = document.getElementById("view");
  const g = canvas.getContext("2d");
  const gs = document.getElementById("static").getContext("2d");
  const gp = document.getElementById("paths").getContext("2d");
  const ARM_BOX = [0, 0, 600, 600];
  const statusEl = document.getElementById("status");
  const clockEl = document.getElementById("clock");

  const st = {
    info: null,
    state: null,
    reference: null,
    drives: null,
    newMeas: [], // end-effector points not yet drawn on the paths' canvas
    newRef: [],
    lastMeas: null,
    lastRef: null,
    series: [], // {t, tau1, tau2, e1, e2}
    torque: null,
    drawPending: false,
    lastDraw: -Infinity,
    lastClock: -Infinity,
  };
  const topicsBySub = new Map();
  let nextSub = 1;

  function setStatus(text, bad) {
    statusEl.textContent = text;
    statusEl.className = bad ? "bad" : "";
  }

  function tip(q1, q2) {
    const l1 = st.info.l1_m, l2 = st.info.l2_m;
    return [l1 * Math.cos(q1) + l2 * Math.cos(q1 + q2), l1 * Math.sin(q1) + l2 * Math.sin(q1 + q2)];
  }


  function onMessage(msg) {
    const wall = performance.timeOrigin + performance.now();
    const a = msg.state, r = msg.reference, tq = msg.torque;
    window.canarmUpdates.push({ t: a.t, q1_meas: a.q1_meas, q2_meas: a.q2_meas, wall_ms: wall });
    st.state = a;
    st.reference = r;
    st.torque = tq;
    st.drives = msg.drives;
    if (a.q1_meas !== null && a.q2_meas !== null) st.newMeas.push(tip(a.q1_meas, a.q2_meas));
    if (r.q1 !== null && r.q2 !== null) st.newRef.push(tip(r.q1, r.q2));
    const s = st.series;
    if (!s.length || s[s.length - 1].t !== a.t) {
      const e = (m, ref) => (m === null || ref === null ? null : m - ref);
      s.push({ t: a.t, tau1: tq.tau1, tau2: tq.tau2, e1: e(a.q1_meas, r.q1), e2: e(a.q2_meas, r.q2) });
      while (s.length && s[0].t < a.t - WINDOW_S) s.shift();
    }
    schedule();
  }

  function connect() {
    const ws = new WebSocket(st.info.ws_url, SUBPROTOCOLS);
    ws.binaryType = "arraybuffer";
    ws.onopen = () => setStatus("connected to " + st.info.ws_url, false);
    ws.onclose = () => setStatus("disconnected (the run has ended or its server stopped)", true);
    ws.onerror = () => setStatus("cannot reach " + st.info.ws_url, true);
    ws.onmessage = (ev) => {
      if (typeof ev.data === "string") {
        const m = JSON.parse(ev.data);
        if (m.op === "advertise") {
          const subs = [];
          for (const ch of m.channels) {
            if (ch.encoding !== "json" || ch.topic !== PAGE_TOPIC) continue; // only what is drawn
            const id = nextSub++;
            topicsBySub.set(id, ch.topic);
            subs.push({ id: id, channelId: ch.id });
          }
          if (subs.length) ws.send(JSON.stringify({ op: "subscribe", subscriptions: subs }));
        }
        return;
      }
      const view = new DataView(ev.data);
      if (view.byteLength < 13 || view.getUint8(0) !== OP_MESSAGE_DATA) return;
      if (!topicsBySub.has(view.getUint32(1, true))) return;
      // bytes 5..12: the log time (uint64 ns, the cycle's wall clock); the payload follows
      const text = decoder.decode(new Uint8Array(ev.data, 13));
      onMessage(JSON.parse(text));
    };
  }

  // ---- drawing ----
  function toPx() {
    const [x0, y0, w, h] = ARM_BOX;
    const reach = st.info.l1_m + st.info.l2_m;
    const sc = Math.min(w, h) / (2.2 * reach);
    const cx = x0 + w / 2, cy = y0 + h / 2;
    return (p) => [cx + p[0] * sc, cy - p[1] * sc];
  }

  function drawStatic() {
    const [x0, y0, w, h] = ARM_BOX;
    const reach = st.info.l1_m + st.info.l2_m;
    const sc = Math.min(w, h) / (2.2 * reach);
    gs.font = "12px system-ui, sans-serif";
    gs.strokeStyle = "#eee";
    gs.beginPath();
    gs.arc(x0 + w / 2, y0 + h / 2, reach * sc, 0, 2 * Math.PI);
    gs.stroke();
    gs.fillStyle = "#222";
    gs.fillText("arm from measured angles q_meas (grey: reference)", x0 + 8, y0 + 16);
    gs.fillStyle = "#1f77b4";
    gs.fillText("— measured end-effector path", x0 + 8, y0 + 32);
    gs.fillStyle = "#d33";
    gs.fillText("- - reference path", x0 + 8, y0 + 48);
  }

  function drawNewPath(points, last, colour, dash) {
    if (!points.length) return last;
    const P = toPx();
    gp.strokeStyle = colour;
    gp.setLineDash(dash);
    gp.lineWidth = 1.2;
    gp.beginPath();
    let from = last || points[0];
    gp.moveTo(...P(from));
    for (const p of points) gp.lineTo(...P(p));
    gp.stroke();
    gp.setLineDash([]);
    const end = points[points.length - 1];
    points.length = 0;
    return end;
  }

  function drawArm() {
    const P = toPx();
    const arm = (q1, q2, colour, width) => {
      const l1 = st.info.l1_m;
      const elbow = [l1 * Math.cos(q1), l1 * Math.sin(q1)];
      const pts = [[0, 0], elbow, tip(q1, q2)].map(P);
      g.strokeStyle = colour;
      g.lineWidth = width;
      g.beginPath();
      g.moveTo(pts[0][0], pts[0][1]);
      g.lineTo(pts[1][0], pts[1][1]);
      g.lineTo(pts[2][0], pts[2][1]);
      g.stroke();
      g.fillStyle = colour;
      pts.forEach(([x, y]) => { g.beginPath(); g.arc(x, y, width, 0, 2 * Math.PI); g.fill(); });
    };
    if (st.reference && st.reference.q1 !== null) arm(st.reference.q1, st.reference.q2, "rgba(120,120,120,0.35)", 3);
    if (st.state && st.state.q1_meas !== null) arm(st.state.q1_meas, st.state.q2_meas, "#333", 5);
    g.lineWidth = 1;
  }

  function drawStrip(x0, y0, w, h, title, keys, unitScale, unit) {
    g.strokeStyle = "#ddd";
    g.strokeRect(x0, y0, w, h);
    g.fillStyle = "#222";
    g.fillText(title + " [" + unit + "]", x0 + 6, y0 + 14);
    const s = st.series;
    if (s.length < 2) return;
    const t1 = s[s.length - 1].t, t0 = t1 - WINDOW_S;
    let lo = Infinity, hi = -Infinity;
    for (const r of s) for (const k of keys) { const v = r[k]; if (v !== null) { lo = Math.min(lo, v * unitScale); hi = Math.max(hi, v * unitScale); } }
    if (!isFinite(lo)) return;
    if (hi - lo < 1e-9) { hi += 1; lo -= 1; }
    const pad = 0.08 * (hi - lo);
    lo -= pad; hi += pad;
    const X = (t) => x0 + ((t - t0) / WINDOW_S) * w;
    const Y = (v) => y0 + h - ((v - lo) / (hi - lo)) * h;
    if (lo < 0 && hi > 0) { g.strokeStyle = "#eee"; g.beginPath(); g.moveTo(x0, Y(0)); g.lineTo(x0 + w, Y(0)); g.stroke(); }
    const colours = ["#1f77b4", "#ff7f0e"];
    keys.forEach((k, i) => {
      g.strokeStyle = colours[i];
      g.beginPath();
      let started = false;
      for (const r of s) {
        if (r[k] === null) { started = false; continue; }
        const x = X(r.t), y = Y(r[k] * unitScale);
        if (started) g.lineTo(x, y); else { g.moveTo(x, y); started = true; }
      }
      g.stroke();
      g.fillStyle = colours[i];
      g.fillText(k, x0 + w - 60 + 30 * i, y0 + 14);
    });
    g.fillStyle = "#888";
    g.fillText(hi.toPrecision(3), x0 + 4, y0 + 28);
    g.fillText(lo.toPrecision(3), x0 + 4, y0 + h - 4);
  }

  function drawDrives(x0, y0) {
    g.fillStyle = "#222";
    g.fillText("drives (Axis_State as last heard):", x0, y0);
    const d = st.drives;
    if (!d) return;
    let y = y0 + 18;
    for (const node of st.info.nodes) {
      const name = d["state" + node + "_name"];
      g.fillStyle = name === "CLOSED_LOOP_CONTROL" ? "#2a2" : "#b60";
      g.fillText("node " + node + ": " + (name === null || name === undefined ? "not heard" : name), x0 + 10, y);
      y += 16;
    }
  }

  function draw() {
    st.lastRef = drawNewPath(st.newRef, st.lastRef, "#d33", [5, 4]);
    st.lastMeas = drawNewPath(st.newMeas, st.lastMeas, "#1f77b4", []);
    g.clearRect(0, 0, canvas.width, canvas.height);
    g.font = "12px system-ui, sans-serif";
    drawArm();
    const x = 620, w = canvas.width - x - 10;
    drawStrip(x, 10, w, 250, "joint torque sent", ["tau1", "tau2"], 1, "N m");
    drawStrip(x, 275, w, 250, "joint error, measured", ["e1", "e2"], 1000, "mrad");
    drawDrives(x, 550);
    if (st.state && st.lastDraw - st.lastClock >= 250) { // the DOM's text: 4 times a second
      st.lastClock = st.lastDraw;
      clockEl.textContent = "t = " + st.state.t.toFixed(3) + " s (simulated), " + window.canarmUpdates.length + " updates";
    }
  }

  // One redraw per REDRAW_MS at most, and none while nothing new came: no idle wake-ups.
  function schedule() {
    if (st.drawPending) return;
    st.drawPending = true;
    const wait = Math.max(0, st.lastDraw + REDRAW_MS - performance.now());
    setTimeout(() => requestAnimationFrame(() => {
      st.drawPending = false;
      st.lastDraw = performance.now();
      draw();
    }), wait);
  }

  fetch("info.json")
    .then((r) => r.json())
    .then((info) => {
      st.info = info;
      drawStatic();
      connect();
    })
    .catch(() => setStatus("cannot load info.json: is the run still playing?", true));
})();

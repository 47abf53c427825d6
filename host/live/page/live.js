// canarm's live page: a small client of the run's Foxglove WebSocket server (its own
// protocol: serverInfo/advertise as text, subscribe, binary message data frames), drawing
// the arm, its paths, torques, errors and the drives' states on one canvas, <= 30 redraws/s.
// Every /arm/state update received is kept in window.canarmUpdates (for tests).
"use strict";

window.canarmUpdates = [];

(function () {
  const SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"];
  const OP_MESSAGE_DATA = 0x01;
  const REDRAW_MS = 1000 / 30;
  const WINDOW_S = 10; // the strip charts' span of simulated time
  const PATH_POINTS = 4000;

  const canvas = document.getElementById("view");
  const g = canvas.getContext("2d");
  const statusEl = document.getElementById("status");
  const clockEl = document.getElementById("clock");

  const st = {
    info: null,
    state: null,
    reference: null,
    drives: null,
    measPath: [],
    refPath: [],
    series: [], // {t, tau1, tau2, e1, e2}
    torque: null,
    error: null,
    dirty: false,
    lastDraw: 0,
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

  function push(arr, item, max) {
    arr.push(item);
    if (arr.length > max) arr.splice(0, arr.length - max);
  }

  function onMessage(topic, msg) {
    const wall = performance.timeOrigin + performance.now();
    if (topic === "/arm/state") {
      window.canarmUpdates.push({ t: msg.t, q1_meas: msg.q1_meas, q2_meas: msg.q2_meas, wall_ms: wall });
      st.state = msg;
      if (msg.q1_meas !== null && msg.q2_meas !== null) push(st.measPath, tip(msg.q1_meas, msg.q2_meas), PATH_POINTS);
    } else if (topic === "/arm/reference") {
      st.reference = msg;
      if (msg.q1 !== null && msg.q2 !== null) push(st.refPath, tip(msg.q1, msg.q2), PATH_POINTS);
    } else if (topic === "/arm/torque") {
      st.torque = msg;
    } else if (topic === "/arm/error") {
      st.error = msg;
    } else if (topic === "/drives/state") {
      st.drives = msg;
    }
    if ((topic === "/arm/torque" || topic === "/arm/error") && st.torque && st.error && st.torque.t === st.error.t) {
      const s = st.series;
      if (!s.length || s[s.length - 1].t !== msg.t) {
        s.push({ t: msg.t, tau1: st.torque.tau1, tau2: st.torque.tau2, e1: st.error.e1_meas, e2: st.error.e2_meas });
        while (s.length && s[0].t < msg.t - WINDOW_S) s.shift();
      }
    }
    st.dirty = true;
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
            if (ch.encoding !== "json") continue;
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
      const topic = topicsBySub.get(view.getUint32(1, true));
      if (topic === undefined) return;
      // bytes 5..12: the log time (uint64 ns, the cycle's wall clock); the payload follows
      const text = new TextDecoder().decode(new Uint8Array(ev.data, 13));
      onMessage(topic, JSON.parse(text));
    };
  }

  // ---- drawing ----
  function drawArm(x0, y0, w, h) {
    const reach = st.info.l1_m + st.info.l2_m;
    const s = Math.min(w, h) / (2.2 * reach);
    const cx = x0 + w / 2, cy = y0 + h / 2;
    const P = (p) => [cx + p[0] * s, cy - p[1] * s];
    g.strokeStyle = "#eee";
    g.beginPath();
    g.arc(cx, cy, reach * s, 0, 2 * Math.PI);
    g.stroke();
    const path = (pts, colour, dash) => {
      if (pts.length < 2) return;
      g.strokeStyle = colour;
      g.setLineDash(dash);
      g.lineWidth = 1.2;
      g.beginPath();
      pts.forEach((p, i) => { const [x, y] = P(p); if (i) g.lineTo(x, y); else g.moveTo(x, y); });
      g.stroke();
      g.setLineDash([]);
    };
    path(st.refPath, "#d33", [5, 4]);
    path(st.measPath, "#1f77b4", []);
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
    if (st.reference && st.reference.q1 !== null) arm(st.reference.q1, st.reference.q2, "rgba(211,51,51,0.35)", 3);
    if (st.state && st.state.q1_meas !== null) arm(st.state.q1_meas, st.state.q2_meas, "#333", 5);
    g.lineWidth = 1;
    g.fillStyle = "#222";
    g.fillText("arm from measured angles q_meas (grey: reference)", x0 + 8, y0 + 16);
    g.fillStyle = "#1f77b4"; g.fillText("— measured end-effector path", x0 + 8, y0 + 32);
    g.fillStyle = "#d33"; g.fillText("- - reference path", x0 + 8, y0 + 48);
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
    g.clearRect(0, 0, canvas.width, canvas.height);
    g.font = "12px system-ui, sans-serif";
    drawArm(0, 0, 600, 600);
    const x = 620, w = canvas.width - x - 10;
    drawStrip(x, 10, w, 250, "joint torque sent", ["tau1", "tau2"], 1, "N m");
    drawStrip(x, 275, w, 250, "joint error, measured", ["e1", "e2"], 1000, "mrad");
    drawDrives(x, 550);
    if (st.state) clockEl.textContent = "t = " + st.state.t.toFixed(3) + " s (simulated), " + window.canarmUpdates.length + " updates";
  }

  function frame(now) {
    if (st.dirty && now - st.lastDraw >= REDRAW_MS) {
      st.dirty = false;
      st.lastDraw = now;
      draw();
    }
    requestAnimationFrame(frame);
  }

  fetch("info.json")
    .then((r) => r.json())
    .then((info) => {
      st.info = info;
      connect();
      requestAnimationFrame(frame);
    })
    .catch(() => setStatus("cannot load info.json: is the run still playing?", true));
})();

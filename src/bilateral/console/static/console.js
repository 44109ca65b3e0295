// bilateral console page: draws the newest frame at the display's rate, turns a drag of the
// local end effector into target messages, sends commands. State for tests is mirrored in the
// body's data attributes (data-t, data-local-x, ...) and the scene canvas' data-ee-px/py.
"use strict";
(function () {
  const token = new URLSearchParams(location.search).get("token") || "";
  const body = document.body;
  const scene = document.getElementById("scene");
  const ctx = scene.getContext("2d");
  const WINDOW = 10.0; // s of strip chart
  let frame = null, ws = null, role = "", dragging = false, target = null, inputId = 0, lastSent = 0;
  const history = [];
  // round trips page input -> server -> page frame [ms], by the page's clock (for benchmarks)
  const stats = { rtts: [], frameGaps: [], lastEcho: -1, lastFrameAt: null };
  window.consoleStats = stats;
  let view = { cx: 280, cy: 300, scale: 200, dim: 2 }; // px per m, origin in px
  // 3-D task spaces: an orthographic camera, azimuth 235 deg, elevation 25 deg; screen right R, up U
  const AZ = 235 * Math.PI / 180, EL = 25 * Math.PI / 180;
  const R3 = [-Math.sin(AZ), Math.cos(AZ), 0];
  const U3 = [-Math.sin(EL) * Math.cos(AZ), -Math.sin(EL) * Math.sin(AZ), Math.cos(EL)];
  const dot3 = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  let anchor = null; // the end effector's world point and pixel where a 3-D drag started

  function worldToPx(p) {
    if (view.dim === 3) return [view.cx + dot3(p, R3) * view.scale, view.cy - dot3(p, U3) * view.scale];
    return [view.cx + p[0] * view.scale, view.cy - p[1] * view.scale];
  }
  function pxToWorld(x, y) {
    if (view.dim === 3) { // in the view plane through the end effector where the drag started
      const a = anchor || { w: frame.local.X, px: worldToPx(frame.local.X) };
      const dx = (x - a.px[0]) / view.scale, dy = -(y - a.px[1]) / view.scale;
      return [0, 1, 2].map(i => a.w[i] + dx * R3[i] + dy * U3[i]);
    }
    return [(x - view.cx) / view.scale, (view.cy - y) / view.scale];
  }

  function fitView(f) {
    view.dim = f.dim || 2;
    const reach = Math.max(...[f.local.points, f.remote.points || []].map(
      pts => pts.reduce((a, p) => Math.max(a, Math.hypot(...p)), 0.2)));
    view.scale = Math.min(scene.width, scene.height) / (2.3 * reach);
    view.cx = scene.width / 2; view.cy = scene.height * (view.dim === 3 ? 0.75 : 0.55);
  }

  // the largest value a gain slider may take (the server's message ranges)
  const SLIDER_LIMIT = { delay_offset: 1, delay_amplitude: 1, phi: 200, sigma_local: 1000, sigma_remote: 1000 };
  // a slider's value as shown: up to 6 significant digits, never rounded to a step
  const fmt = v => String(+(+v).toPrecision(6));
  function setRole(r) {
    if (r === role && body.dataset.role === r) return;
    role = r; body.dataset.role = r;
    document.getElementById("role").textContent = r === "operator" ? "you drive the local robot" : "viewer";
    if (r !== "operator" && dragging) { dragging = false; target = null; anchor = null; }
  }

  function send(obj) { if (ws && ws.readyState === 1) ws.send(JSON.stringify(obj)); }

  function connect() {
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    ws = new WebSocket(`${scheme}://${location.host}/ws?token=${encodeURIComponent(token)}`);
    ws.onopen = () => { body.dataset.connected = "true"; document.getElementById("status").textContent = "live"; };
    ws.onclose = (ev) => {
      body.dataset.connected = "false";
      document.getElementById("status").textContent = `disconnected (${ev.code}${ev.reason ? ": " + ev.reason : ""})`;
    };
    ws.onmessage = (ev) => {
      const m = JSON.parse(ev.data);
      if (m.type === "hello") {
        setRole(m.role);
        const sel = document.getElementById("scenario");
        sel.innerHTML = "";
        for (const n of m.scenarios) { const o = document.createElement("option"); o.value = n; o.textContent = n; sel.appendChild(o); }
      } else if (m.type === "role") { // the operator left and this page now drives
        setRole(m.role);
      } else if (m.type === "frame") {
        if (!frame || m.t < frame.t || (m.dim || 2) !== view.dim) {
          // another scene (or its dimension): a drag of the old one is let go
          if (frame && (m.dim || 2) !== view.dim && dragging) { dragging = false; target = null; anchor = null; sendDrag(true); }
          history.length = 0; fitView(m);
        }
        frame = m; setRole(m.role);
        const now = performance.now();
        if (m.input_id !== stats.lastEcho && m.input_sent !== null && m.input_id > 0) {
          stats.lastEcho = m.input_id; stats.rtts.push(now - m.input_sent); if (stats.rtts.length > 2000) stats.rtts.shift();
        }
        if (stats.lastFrameAt !== null) { stats.frameGaps.push(now - stats.lastFrameAt); if (stats.frameGaps.length > 2000) stats.frameGaps.shift(); }
        stats.lastFrameAt = now;
        history.push({ t: m.t, error: m.error, dl: m.delays[0] ?? NaN, dr: m.delays[1] ?? NaN, V: m.V ?? NaN, wall: m.wall_force,
                       tl: m.local.tau.map((x, i) => x / m.local.limit[i]), tr: m.remote.tau.map((x, i) => x / m.remote.limit[i]),
                       cl: m.local.tau_cmd.map((x, i) => x / m.local.limit[i]), cr: m.remote.tau_cmd.map((x, i) => x / m.remote.limit[i]) });
        while (history.length && history[0].t < m.t - WINDOW) history.shift();
        mirror(m);
      } else if (m.type === "recorded") {
        const a = document.getElementById("recinfo");
        a.innerHTML = "";
        const link = document.createElement("a");
        link.href = `/download/${encodeURIComponent(m.name)}?token=${encodeURIComponent(token)}`;
        link.textContent = `download ${m.name} (${m.ticks} ticks)`; link.id = "download";
        a.appendChild(link);
      } else if (m.type === "error") {
        document.getElementById("recinfo").textContent = m.text;
      }
    };
  }

  function mirror(m) {
    body.dataset.t = m.t.toFixed(4);
    body.dataset.localX = m.local.X[0]; body.dataset.localY = m.local.X[1]; body.dataset.localZ = m.local.X[2] ?? "";
    body.dataset.remoteX = m.remote.X[0]; body.dataset.remoteY = m.remote.X[1]; body.dataset.remoteZ = m.remote.X[2] ?? "";
    body.dataset.dim = m.dim || 2;
    body.dataset.error = m.error; body.dataset.v = m.V;
    body.dataset.delayForward = m.delays[0] ?? ""; body.dataset.delayBackward = m.delays[1] ?? "";
    body.dataset.linkUp = m.network ? m.network.link_up : "";
    body.dataset.forceX = m.operator_force[0]; body.dataset.forceY = m.operator_force[1];
    body.dataset.paused = m.paused; body.dataset.recording = m.recording;
    const ee = worldToPx(m.local.X);
    scene.dataset.eePx = ee[0].toFixed(1); scene.dataset.eePy = ee[1].toFixed(1);
    if (m.verdict) {
      const v = document.getElementById("verdict");
      body.dataset.holds = m.verdict.holds ? "true" : "false";
      v.className = m.verdict.holds ? "holds" : "fails";
      const at = " (the sampled loop at " + m.verdict.rate + " Hz; continuous controller "
        + (m.verdict.continuous_holds ? "certified" : "not certified") + ") ";
      v.textContent = (m.verdict.holds ? "Theorem 1 holds" + at : "Not certified" + at + m.verdict.failing.join(", ")
        + ". ") + m.verdict.text;
    }
    if (m.settings && !document.activeElement.matches("input[type=range]")) {
      for (const k of ["delay_offset", "delay_amplitude", "phi", "sigma_local", "sigma_remote"]) {
        const el = document.getElementById(k);
        // a slider moved by the person keeps its value until the server's settings confirm it
        // (or 3 s pass: a refused change); then the server's value is shown again
        if (el.dataset.pending && (Math.abs(m.settings[k] - el.value) < 1e-9 || performance.now() - el.dataset.pending > 3000)) {
          delete el.dataset.pending;
        }
        if (document.activeElement !== el && !el.dataset.pending) {
          if (+el.max < m.settings[k]) el.max = String(Math.min(2 * m.settings[k], SLIDER_LIMIT[k]));
          el.value = m.settings[k];
        }
        el.nextElementSibling.textContent = fmt(el.value);
      }
    }
    document.getElementById("clock").textContent = `t = ${m.t.toFixed(2)} s` + (m.paused ? " (paused)" : "")
      + (m.recording ? " recording" : "");
    const warn = document.getElementById("warnings");
    const notes = (m.warnings || []).slice();
    if (m.loop_errors) notes.push(`the loop recovered from ${m.loop_errors} failed tick(s), last: ${m.last_error}`);
    warn.textContent = notes.join(" | "); body.dataset.warnings = (m.warnings || []).length;
    body.dataset.loopErrors = m.loop_errors || 0;
    document.getElementById("record").textContent = m.recording ? "stop recording" : "record";
  }

  function drawArm(points, color, width, dash) {
    ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash || []);
    ctx.beginPath();
    points.forEach((p, i) => { const q = worldToPx(p); if (i === 0) ctx.moveTo(q[0], q[1]); else ctx.lineTo(q[0], q[1]); });
    ctx.stroke(); ctx.setLineDash([]);
    ctx.fillStyle = color;
    for (const p of points) { const q = worldToPx(p); ctx.beginPath(); ctx.arc(q[0], q[1], 3, 0, 2 * Math.PI); ctx.fill(); }
  }

  function drawScene() {
    ctx.clearRect(0, 0, scene.width, scene.height);
    if (!frame) return;
    ctx.strokeStyle = "#eee"; ctx.lineWidth = 1;
    const floor = view.dim === 3 ? (a, b) => [a, b, 0] : (a, b) => [a, b];
    for (let g = -2; g <= 2; g += 0.25) {
      const a = worldToPx(floor(g, -2)), b = worldToPx(floor(g, 2)), c = worldToPx(floor(-2, g)), d = worldToPx(floor(2, g));
      ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.moveTo(c[0], c[1]); ctx.lineTo(d[0], d[1]); ctx.stroke();
    }
    if (frame.wall && view.dim === 3) { // the plane n . X = position, a square around the remote end effector
      const n = frame.wall.normal, len = Math.hypot(...n), u = n.map(v => v / len), p = frame.wall.position;
      const e1 = Math.abs(u[2]) < 0.9 ? [-u[1], u[0], 0] : [1, 0, 0];
      const e1n = Math.hypot(...e1), a1 = e1.map(v => v / e1n);
      const a2 = [u[1] * a1[2] - u[2] * a1[1], u[2] * a1[0] - u[0] * a1[2], u[0] * a1[1] - u[1] * a1[0]];
      const X = frame.remote.X, d = dot3(X, u) - p, c = X.map((v, i) => v - d * u[i]);
      const corner = (s, t) => worldToPx([0, 1, 2].map(i => c[i] + 0.35 * (s * a1[i] + t * a2[i])));
      ctx.fillStyle = "rgba(109, 76, 65, 0.18)"; ctx.strokeStyle = "#6d4c41"; ctx.lineWidth = 2; ctx.beginPath();
      [[-1, -1], [1, -1], [1, 1], [-1, 1]].forEach(([s, t], i) => { const q = corner(s, t); if (i === 0) ctx.moveTo(q[0], q[1]); else ctx.lineTo(q[0], q[1]); });
      ctx.closePath(); ctx.fill(); ctx.stroke();
    } else if (frame.wall) { // the plane n . X = position
      const n = frame.wall.normal, len = Math.hypot(n[0], n[1]), nx = n[0] / len, ny = n[1] / len, p = frame.wall.position;
      const o = [nx * p, ny * p], t = [-ny, nx];
      const a = worldToPx([o[0] - 3 * t[0], o[1] - 3 * t[1]]), b = worldToPx([o[0] + 3 * t[0], o[1] + 3 * t[1]]);
      ctx.strokeStyle = "#6d4c41"; ctx.lineWidth = 4; ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
    }
    if (frame.remote.points) {
      drawArm(frame.remote.seen_points, "#ef9a9a", 3, [6, 4]);
      drawArm(frame.remote.points, "#c62828", 4);
    } else { // a live pair: the remote robot's position as its packets arrive
      const q = worldToPx(frame.remote.X);
      ctx.fillStyle = "#ef9a9a"; ctx.beginPath(); ctx.arc(q[0], q[1], 8, 0, 2 * Math.PI); ctx.fill();
      ctx.fillStyle = "#333"; ctx.font = "12px system-ui";
      ctx.fillText(frame.network.link_up ? "remote (received)" : "remote: link down", q[0] + 10, q[1] - 10);
    }
    drawArm(frame.local.points, "#1565c0", 4);
    const ee = worldToPx(frame.local.X);
    ctx.strokeStyle = dragging ? "#2e7d32" : "#90a4ae"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.arc(ee[0], ee[1], 10, 0, 2 * Math.PI); ctx.stroke();
    const F = frame.operator_force, fn = Math.hypot(...F);
    if (fn > 1e-6) { // the force arrow, 20 px per N (projected in 3-D)
      const fp = view.dim === 3 ? [dot3(F, R3), dot3(F, U3)] : F;
      const tip = [ee[0] + 20 * fp[0], ee[1] - 20 * fp[1]];
      ctx.strokeStyle = "#2e7d32"; ctx.lineWidth = 3; ctx.beginPath(); ctx.moveTo(ee[0], ee[1]); ctx.lineTo(tip[0], tip[1]); ctx.stroke();
      const ang = Math.atan2(tip[1] - ee[1], tip[0] - ee[0]);
      ctx.beginPath(); ctx.moveTo(tip[0], tip[1]);
      ctx.lineTo(tip[0] - 9 * Math.cos(ang - 0.4), tip[1] - 9 * Math.sin(ang - 0.4));
      ctx.lineTo(tip[0] - 9 * Math.cos(ang + 0.4), tip[1] - 9 * Math.sin(ang + 0.4)); ctx.closePath(); ctx.fillStyle = "#2e7d32"; ctx.fill();
    }
    if (frame.target) { const q = worldToPx(frame.target); ctx.fillStyle = "#2e7d32"; ctx.fillRect(q[0] - 3, q[1] - 3, 6, 6); }
  }

  function chart(id, title, series, opts) {
    const c = document.getElementById(id), g = c.getContext("2d");
    g.clearRect(0, 0, c.width, c.height);
    g.fillStyle = "#333"; g.font = "11px system-ui"; g.fillText(title, 6, 12);
    if (!history.length) return;
    const t1 = history[history.length - 1].t, t0 = t1 - WINDOW;
    let lo = opts && opts.lo !== undefined ? opts.lo : Infinity, hi = opts && opts.hi !== undefined ? opts.hi : -Infinity;
    if (!(opts && opts.fixed)) for (const s of series) for (const h of history) { const v = s.get(h); if (isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); } }
    if (!(hi > lo)) { hi = lo + 1e-9; lo -= 1e-9; }
    const pad = 0.05 * (hi - lo); lo -= pad; hi += pad;
    const X = t => 40 + (t - t0) / WINDOW * (c.width - 46), Y = v => c.height - 14 - (v - lo) / (hi - lo) * (c.height - 30);
    g.fillText(hi.toPrecision(3), 2, 24); g.fillText(lo.toPrecision(3), 2, c.height - 14);
    if (opts && opts.lines) for (const v of opts.lines) { g.strokeStyle = "#999"; g.setLineDash([4, 3]); g.beginPath(); g.moveTo(40, Y(v)); g.lineTo(c.width, Y(v)); g.stroke(); g.setLineDash([]); }
    for (const s of series) {
      g.strokeStyle = s.color; g.lineWidth = 1.5; g.beginPath();
      let pen = false;
      history.forEach(h => { const v = s.get(h); if (!isFinite(v)) { pen = false; return; }
        const x = X(h.t), y = Y(v); if (!pen) { g.moveTo(x, y); pen = true; } else g.lineTo(x, y); });
      g.stroke();
    }
  }

  const palette = ["#1565c0", "#c62828", "#2e7d32", "#6a1b9a", "#ef6c00", "#00838f", "#5d4037"];
  function drawCharts() {
    if (!frame) return;
    chart("c_error", "|X_l - X_r| [m]", [{ get: h => h.error, color: "#000" }]);
    chart("c_delay", "delays d_l, d_r [s]", [{ get: h => h.dl, color: "#1565c0" }, { get: h => h.dr, color: "#c62828" }]);
    const tauSeries = key => frame[key === "tl" ? "local" : "remote"].tau.map((_, i) => ({ get: h => h[key][i], color: palette[i % 7] }));
    const cmdSeries = key => frame[key === "cl" ? "local" : "remote"].tau_cmd.map((_, i) => ({ get: h => h[key][i], color: "#bbb" }));
    chart("c_tau_local", "local torques / limit (grey: commanded; dashed: +-1 = saturation)",
          [...cmdSeries("cl"), ...tauSeries("tl")], { lines: [-1, 1], lo: -1.1, hi: 1.1 });
    chart("c_tau_remote", "remote torques / limit", [...cmdSeries("cr"), ...tauSeries("tr")], { lines: [-1, 1], lo: -1.1, hi: 1.1 });
    chart("c_v", "V(t) [J] (eqs. 15-18)", [{ get: h => h.V, color: "#6a1b9a" }]);
    chart("c_wall", "wall force [N]", [{ get: h => h.wall, color: "#6d4c41" }]);
  }

  function render() { drawScene(); drawCharts(); requestAnimationFrame(render); }

  function eventPoint(ev) { const r = scene.getBoundingClientRect(); return [ev.clientX - r.left, ev.clientY - r.top]; }
  scene.addEventListener("mousedown", ev => {
    if (!frame || role !== "operator") return;
    const [x, y] = eventPoint(ev), ee = worldToPx(frame.local.X);
    if (Math.hypot(x - ee[0], y - ee[1]) <= 30) {
      anchor = { w: frame.local.X.slice(), px: ee };
      dragging = true; target = pxToWorld(x, y); sendDrag(true);
    }
  });
  window.addEventListener("mousemove", ev => {
    if (!dragging) return;
    const [x, y] = eventPoint(ev); target = pxToWorld(x, y); sendDrag(false);
  });
  window.addEventListener("mouseup", () => { if (dragging) { dragging = false; target = null; anchor = null; sendDrag(true); } });
  function sendDrag(force) {
    const now = performance.now();
    if (!force && now - lastSent < 10) return;
    lastSent = now;
    send({ type: "drag", id: ++inputId, target: target, sent: now });
  }
  setInterval(() => { if (dragging) sendDrag(true); }, 100); // keep a held drag alive (the server lets go after 0.5 s)

  for (const k of ["pause", "resume", "reset"]) document.getElementById(k).onclick = () => send({ type: k });
  document.getElementById("record").onclick = () => send({ type: "record", action: frame && frame.recording ? "stop" : "start" });
  document.getElementById("scenario").onchange = ev => send({ type: "scenario", name: ev.target.value });
  let settingsTimer = null;
  for (const k of ["delay_offset", "delay_amplitude", "phi", "sigma_local", "sigma_remote"]) {
    const el = document.getElementById(k);
    el.addEventListener("input", () => {
      el.dataset.pending = String(performance.now()); el.nextElementSibling.textContent = fmt(el.value);
      clearTimeout(settingsTimer);
      settingsTimer = setTimeout(sendSettings, 120);
    });
  }
  function sendSettings() {
    const v = k => +document.getElementById(k).value;
    const off = v("delay_offset"), amp = Math.min(v("delay_amplitude"), off);
    send({ type: "settings", delay_offset: off, delay_amplitude: amp, phi: v("phi"), sigma_local: v("sigma_local"),
           sigma_remote: v("sigma_remote") });
  }

  connect();
  requestAnimationFrame(render);
})();

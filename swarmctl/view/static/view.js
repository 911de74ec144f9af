// swarmctl live view: draws the frames the server pushes; sends the shell's command lines. No dependencies.
"use strict";
(function () {
  const token = new URLSearchParams(location.search).get("token") || "";
  const canvas = document.getElementById("plan");
  const ctx = canvas.getContext("2d");
  const $ = (id) => document.getElementById(id);
  const COLORS = ["#58a6ff", "#7ee787", "#f0b72f", "#d2a8ff", "#ff9bce", "#79c0ff", "#ffa657", "#56d4dd",
                  "#e3b341", "#a5d6ff"];
  // What the page drew last, for people and for tests: per vehicle its NED position and canvas pixel.
  const view = { frames: 0, drawn: {}, state: null, replies: [], connected: false };
  window.swarmView = view;
  let frame = null;
  let extent = null; // {cn, ce, half}: the plan's centre (north, east) and half-width in metres
  let pending = false;

  function connect() {
    const ws = new WebSocket(`ws://${location.host}/ws?token=${encodeURIComponent(token)}`);
    ws.onopen = () => { view.connected = true; setLink("live", true); };
    ws.onclose = () => { view.connected = false; setLink("disconnected, retrying…", false); setTimeout(connect, 1000); };
    ws.onmessage = (event) => {
      const msg = JSON.parse(event.data);
      if (msg.type === "hello") { $("mission").textContent = `mission ${msg.mission} · ${msg.vehicles.length} vehicles`; return; }
      if (msg.type !== "state") return;
      frame = msg;
      view.state = msg;
      if (!pending) { pending = true; requestAnimationFrame(render); }
    };
  }
  function setLink(text, ok) { const el = $("link"); el.textContent = text; el.className = ok ? "good" : "bad"; }

  // -- geometry: north up, east right ---------------------------------------------------------------
  function fit(points) {
    let nmin = Infinity, nmax = -Infinity, emin = Infinity, emax = -Infinity;
    for (const p of points) {
      if (p == null || p[0] == null || p[1] == null) continue;
      nmin = Math.min(nmin, p[0]); nmax = Math.max(nmax, p[0]);
      emin = Math.min(emin, p[1]); emax = Math.max(emax, p[1]);
    }
    if (!isFinite(nmin)) return;
    const cn = (nmin + nmax) / 2, ce = (emin + emax) / 2;
    const aspect = canvas.width / canvas.height;
    const half = Math.max(8, (nmax - nmin) / 2 + 4, ((emax - emin) / 2 + 4) / aspect);
    // Keep the scale steady: change it only when things leave the view or shrink well inside it.
    if (!extent || half > extent.half || half < extent.half * 0.5 ||
        Math.abs(cn - extent.cn) > extent.half * 0.4 || Math.abs(ce - extent.ce) > extent.half * aspect * 0.4) {
      extent = { cn, ce, half: half * 1.15 };
    }
  }
  function scale() { return canvas.height / (2 * extent.half); }
  function toPx(n, e) {
    const s = scale();
    return [canvas.width / 2 + (e - extent.ce) * s, canvas.height / 2 - (n - extent.cn) * s];
  }
  function toNed(x, y) {
    const s = scale();
    return [extent.cn - (y - canvas.height / 2) / s, extent.ce + (x - canvas.width / 2) / s];
  }

  // -- drawing -------------------------------------------------------------------------------------------
  function render() {
    pending = false;
    const f = frame;
    if (!f) return;
    view.frames += 1;
    const pts = [];
    for (const v of f.vehicles) { pts.push(v.pos); if (v.slot) pts.push(v.slot); }
    if (f.leader) pts.push(f.leader);
    for (const p of f.leader_path) pts.push(p);
    fit(pts);
    if (!extent) return;
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    drawGrid();
    drawLeader(f);
    const close = new Set(f.close_pairs.flat());
    const colliding = new Set(f.colliding.flat());
    const drawn = {};
    f.vehicles.forEach((v, k) => {
      const color = COLORS[k % COLORS.length];
      if (v.trail.length > 1) {
        ctx.strokeStyle = color; ctx.globalAlpha = 0.45; ctx.lineWidth = 1.5; ctx.beginPath();
        v.trail.forEach((p, i) => { const [x, y] = toPx(p[0], p[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
        ctx.stroke(); ctx.globalAlpha = 1;
      }
      if (v.pos[0] == null) return;
      const [x, y] = toPx(v.pos[0], v.pos[1]);
      if (v.slot && v.slot[0] != null) {
        const [sx, sy] = toPx(v.slot[0], v.slot[1]);
        ctx.strokeStyle = color; ctx.setLineDash([3, 3]); ctx.lineWidth = 1;
        ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(sx, sy); ctx.stroke(); ctx.setLineDash([]);
        ctx.strokeRect(sx - 4, sy - 4, 8, 8);
      }
      // the safety distance (repulsion's L_safe) around the vehicle: red when another is inside it
      const r = f.safe_m * scale() / 2;
      ctx.strokeStyle = close.has(k) ? "#ff7b72" : "#3b4450"; ctx.lineWidth = close.has(k) ? 2 : 1;
      ctx.setLineDash(close.has(k) ? [] : [4, 4]);
      ctx.beginPath(); ctx.arc(x, y, r, 0, 2 * Math.PI); ctx.stroke(); ctx.setLineDash([]);
      ctx.fillStyle = v.active ? color : "#6e7681";
      ctx.beginPath(); ctx.arc(x, y, 6, 0, 2 * Math.PI); ctx.fill();
      if (colliding.has(k)) {
        ctx.strokeStyle = "#ff3b30"; ctx.lineWidth = 3; ctx.beginPath();
        ctx.moveTo(x - 10, y - 10); ctx.lineTo(x + 10, y + 10); ctx.moveTo(x + 10, y - 10); ctx.lineTo(x - 10, y + 10);
        ctx.stroke();
      }
      ctx.fillStyle = "#d8dde3"; ctx.font = "12px system-ui";
      ctx.fillText(`${v.name} ${v.alt == null ? "" : v.alt.toFixed(1) + " m"}`, x + 9, y - 8);
      drawn[v.name] = { n: v.pos[0], e: v.pos[1], x: Math.round(x * 10) / 10, y: Math.round(y * 10) / 10 };
    });
    for (const [a, b] of f.close_pairs) {
      const va = f.vehicles[a], vb = f.vehicles[b];
      const [xa, ya] = toPx(va.pos[0], va.pos[1]), [xb, yb] = toPx(vb.pos[0], vb.pos[1]);
      ctx.strokeStyle = "#ff7b72"; ctx.lineWidth = 2; ctx.beginPath(); ctx.moveTo(xa, ya); ctx.lineTo(xb, yb); ctx.stroke();
    }
    drawScale();
    view.drawn = drawn;
    canvas.dataset.drawn = JSON.stringify(drawn);
    canvas.dataset.frames = String(view.frames);
    panels(f);
  }
  function drawLeader(f) {
    if (f.leader_trail.length > 1) {
      ctx.strokeStyle = "#8b949e"; ctx.globalAlpha = 0.35; ctx.lineWidth = 1; ctx.beginPath();
      f.leader_trail.forEach((p, i) => { const [x, y] = toPx(p[0], p[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
      ctx.stroke(); ctx.globalAlpha = 1;
    }
    if (!f.leader) return;
    const [lx, ly] = toPx(f.leader[0], f.leader[1]);
    if (f.leader_path.length) {
      ctx.strokeStyle = "#f0b72f"; ctx.setLineDash([6, 4]); ctx.lineWidth = 1.5; ctx.beginPath(); ctx.moveTo(lx, ly);
      for (const p of f.leader_path) { const [x, y] = toPx(p[0], p[1]); ctx.lineTo(x, y); }
      ctx.stroke(); ctx.setLineDash([]);
    }
    ctx.fillStyle = "#f0b72f"; ctx.beginPath();
    ctx.moveTo(lx, ly - 8); ctx.lineTo(lx + 7, ly); ctx.lineTo(lx, ly + 8); ctx.lineTo(lx - 7, ly); ctx.closePath(); ctx.fill();
    ctx.fillText("leader", lx + 9, ly + 4);
  }
  function niceStep(metres) {
    const p = Math.pow(10, Math.floor(Math.log10(metres)));
    for (const m of [1, 2, 5, 10]) if (m * p >= metres) return m * p;
    return 10 * p;
  }
  function drawGrid() {
    const step = niceStep(extent.half / 4);
    const [n0, e0] = toNed(0, canvas.height), [n1, e1] = toNed(canvas.width, 0);
    ctx.strokeStyle = "#1c232b"; ctx.lineWidth = 1; ctx.beginPath();
    for (let e = Math.ceil(e0 / step) * step; e <= e1; e += step) { const [x] = toPx(0, e); ctx.moveTo(x, 0); ctx.lineTo(x, canvas.height); }
    for (let n = Math.ceil(n0 / step) * step; n <= n1; n += step) { const [, y] = toPx(n, 0); ctx.moveTo(0, y); ctx.lineTo(canvas.width, y); }
    ctx.stroke();
    ctx.fillStyle = "#8b949e"; ctx.font = "bold 13px system-ui"; ctx.fillText("N ↑", canvas.width - 36, 20);
  }
  function drawScale() {
    const metres = niceStep(120 / scale());
    const px = metres * scale();
    const x = 16, y = canvas.height - 18;
    ctx.strokeStyle = "#d8dde3"; ctx.lineWidth = 2; ctx.beginPath();
    ctx.moveTo(x, y - 5); ctx.lineTo(x, y); ctx.lineTo(x + px, y); ctx.lineTo(x + px, y - 5); ctx.stroke();
    ctx.fillStyle = "#d8dde3"; ctx.font = "12px system-ui"; ctx.fillText(`${metres} m`, x + px / 2 - 12, y - 8);
  }

  // -- panels ----------------------------------------------------------------------------------------------
  const fmt = (v, d, unit) => (v == null ? "-" : v.toFixed(d) + (unit || ""));
  function panels(f) {
    $("st-state").textContent = f.state + (f.mission ? ` · mission ${f.mission}` : "");
    $("st-step").textContent = f.step;
    $("st-formation").textContent = f.formation
      ? `${f.formation.shape} ${f.formation.spacing} m, heading ${f.formation.heading}°` : "none";
    $("st-settled").textContent = f.settled ? "yes" : (f.moving ? "no (leader moving)" : "no");
    $("st-sep").textContent = `now ${fmt(f.min_sep_now, 2, " m")}, flight ${fmt(f.min_sep, 2, " m")} (safe ${f.safe_m} m)`;
    $("st-collisions").textContent = String(f.collision_count);
    $("st-loop").textContent = `${fmt(f.loop.rate_hz, 1, " Hz")} / ${f.loop.target_hz} Hz, ${f.loop.ticks} ticks, ` +
      `${f.loop.overruns} overruns`;
    $("st-t").textContent = fmt(f.t, 1, " s");
    const body = $("vehicles").tBodies[0];
    body.replaceChildren(...f.vehicles.map((v) => {
      const tr = document.createElement("tr");
      if (!v.active) tr.className = "lost";
      for (const cell of [v.name, v.mode, v.armed ? "yes" : "no", fmt(v.alt, 1), fmt(v.error, 2),
                          fmt(v.link_age, 2, " s"), v.battery == null ? "-" : `${v.battery} %`]) {
        const td = document.createElement("td"); td.textContent = cell; tr.appendChild(td);
      }
      return tr;
    }));
    const events = $("events");
    events.replaceChildren(...f.events.slice().reverse().map((e) => {
      const li = document.createElement("li");
      const kind = ["collision", "separation_breach", "abort", "command", "step"].includes(e.kind) ? e.kind : "incident";
      li.className = e.kind === "step" ? "" : kind;
      li.textContent = `${e.t_s.toFixed(1).padStart(7)} s  ${e.kind}: ${e.text}`;
      return li;
    }));
  }

  // -- commands: one line of the shell's language each ---------------------------------------------------
  async function send(line) {
    const reply = $("reply");
    try {
      const res = await fetch("/api/command", {
        method: "POST", headers: { "Content-Type": "application/json", "X-Swarmctl-Token": token },
        body: JSON.stringify({ line }),
      });
      const body = await res.json();
      view.replies.push({ line, status: res.status, ...body });
      reply.textContent = body.ok ? `sent: ${line}` : body.error;
      reply.className = body.ok ? "" : "error";
    } catch (err) {
      reply.textContent = `not sent: ${err}`; reply.className = "error";
    }
  }
  view.send = send;
  const num = (id) => Number($(id).value);
  $("btn-formation").addEventListener("click", () =>
    send(`formation ${$("shape").value} spacing ${num("spacing")} heading ${num("heading")}`));
  $("btn-heading").addEventListener("click", () => send(`heading ${num("heading")}`));
  $("btn-hold").addEventListener("click", () => send("hold"));
  $("btn-land").addEventListener("click", () => { if (confirm("Land every vehicle?")) send("land"); });
  $("btn-abort").addEventListener("click", () => send("abort")); // one click, no confirmation
  canvas.addEventListener("click", (event) => {
    if (!extent || !$("click-move").checked) return;
    const rect = canvas.getBoundingClientRect();
    const [n, e] = toNed((event.clientX - rect.left) * canvas.width / rect.width,
                         (event.clientY - rect.top) * canvas.height / rect.height);
    send(`move ${n.toFixed(1)} ${e.toFixed(1)} speed ${num("speed")}`);
  });
  connect();
})();

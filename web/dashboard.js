// CyboRacket dashboard: live plots from the telemetry WebSocket, plain JS + canvas (no external libraries).
"use strict";

const HISTORY = 600;          // samples kept per series (about 25 s at 25 Hz)
const COLORS = ["#4fc3f7", "#ffb74d", "#81c784", "#e57373"];
const token = new URLSearchParams(window.location.search).get("token");

class Series {
  constructor() { this.t = []; this.y = []; }
  push(t, y) {
    if (y === null || y === undefined || !Number.isFinite(y)) return;
    this.t.push(t); this.y.push(y);
    if (this.t.length > HISTORY) { this.t.shift(); this.y.shift(); }
  }
}

class Plot {
  constructor(canvasId, nSeries, opts = {}) {
    this.canvas = document.getElementById(canvasId);
    this.ctx = this.canvas.getContext("2d");
    this.series = Array.from({ length: nSeries }, () => new Series());
    this.opts = opts;
  }
  draw() {
    const { ctx, canvas } = this;
    const w = canvas.width, h = canvas.height, pad = 34;
    ctx.clearRect(0, 0, w, h);
    const all = this.series.flatMap((s) => s.y);
    const ts = this.series.flatMap((s) => s.t);
    if (ts.length < 2) { ctx.fillStyle = "#567"; ctx.fillText("waiting for data", w / 2 - 40, h / 2); return; }
    let ymin = this.opts.ymin ?? Math.min(...all), ymax = this.opts.ymax ?? Math.max(...all, ...(this.opts.hline ? [this.opts.hline * 1.1] : []));
    if (ymax - ymin < 1e-9) { ymax = ymin + 1; }
    const t1 = Math.max(...ts), t0 = Math.max(Math.min(...ts), t1 - (this.opts.window ?? 20));
    const X = (t) => pad + ((t - t0) / Math.max(t1 - t0, 1e-9)) * (w - pad - 6);
    // Values beyond a fixed range are drawn at its edge (a gated outlier must not flatten the plot).
    const Y = (y) => h - 18 - ((Math.min(Math.max(y, ymin), ymax) - ymin) / (ymax - ymin)) * (h - 26);
    ctx.strokeStyle = "#2a3a48"; ctx.fillStyle = "#8aa"; ctx.font = "11px sans-serif"; ctx.lineWidth = 1;
    for (let i = 0; i <= 4; i++) {
      const y = ymin + ((ymax - ymin) * i) / 4;
      ctx.beginPath(); ctx.moveTo(pad, Y(y)); ctx.lineTo(w - 6, Y(y)); ctx.stroke();
      ctx.fillText(y.toFixed(this.opts.digits ?? 1), 2, Y(y) + 4);
    }
    ctx.fillText(`${(t1 - t0).toFixed(0)} s`, w - 40, h - 4);
    if (this.opts.hline !== undefined) {
      ctx.strokeStyle = "#e57373"; ctx.setLineDash([5, 4]);
      ctx.beginPath(); ctx.moveTo(pad, Y(this.opts.hline)); ctx.lineTo(w - 6, Y(this.opts.hline)); ctx.stroke();
      ctx.setLineDash([]);
    }
    const styles = this.opts.styles || [];
    this.series.forEach((s, k) => {
      const style = styles[k] || {};
      if (style.marker) {  // one mark per sample; beyond the range a triangle at the edge says "off the scale"
        ctx.strokeStyle = ctx.fillStyle = style.color || COLORS[k % COLORS.length]; ctx.lineWidth = 1.6;
        for (let i = 0; i < s.t.length; i++) {
          if (s.t[i] < t0) continue;
          const x = X(s.t[i]), y = Y(s.y[i]), r = 3.5;
          if (s.y[i] > ymax) {
            ctx.beginPath(); ctx.moveTo(x - r, y + r + 2); ctx.lineTo(x + r, y + r + 2); ctx.lineTo(x, y); ctx.fill();
          } else if (style.marker === "cross") {
            ctx.beginPath(); ctx.moveTo(x - r, y - r); ctx.lineTo(x + r, y + r); ctx.moveTo(x - r, y + r); ctx.lineTo(x + r, y - r); ctx.stroke();
          } else {
            ctx.beginPath(); ctx.arc(x, y, 2.2, 0, 2 * Math.PI); ctx.fill();
          }
        }
        return;
      }
      ctx.strokeStyle = COLORS[k % COLORS.length]; ctx.lineWidth = 1.6; ctx.beginPath();
      let started = false;
      for (let i = 0; i < s.t.length; i++) {
        if (s.t[i] < t0) continue;
        const x = X(s.t[i]), y = Y(s.y[i]);
        if (!started) { ctx.moveTo(x, y); started = true; } else { ctx.lineTo(x, y); }
      }
      ctx.stroke();
    });
  }
}

const plots = {
  latency: new Plot("plot-latency", 2, { ymin: 0, digits: 1 }),
  // Series 0: accepted measurements, 1: gated ones, on the runtime clock [s], one mark per measurement.
  d2: new Plot("plot-d2", 2, { ymin: 0, ymax: 30, digits: 1, window: 10,
    styles: [{ marker: "dot", color: "#4fc3f7" }, { marker: "cross", color: "#ff5252" }] }),
  rates: new Plot("plot-rates", 2, { ymin: 0, ymax: 1, digits: 2 }),
};
window.cyboracketDashboard = { plots, frames: 0, last: null, lastD2T: -Infinity };

function setPill(id, text, cls) {
  const el = document.getElementById(id);
  el.textContent = text;
  el.className = "pill" + (cls ? " " + cls : "");
}

function renderTables(f) {
  const tbody = document.querySelector("#rates tbody");
  tbody.innerHTML = "";
  const fmt = (x, digits) => (x === null || x === undefined ? "-" : x.toFixed(digits));
  for (const [name, hz] of Object.entries(f.rates || {})) {
    const target = (f.targets || {})[name];
    const wall = (f.wall_rates || {})[name];
    // The runtime clock's rate equals its target in simulation; the wall clock's shows what the machine ran.
    const missed = Boolean((f.missed || {})[name]);
    const row = document.createElement("tr");
    row.innerHTML = `<td>${name}</td><td>${fmt(hz, 1)}</td>` +
      `<td class="${missed ? "warn" : ""}">${f.paced ? fmt(wall, 1) : "-"}</td>` +
      `<td>${fmt(target, 0)}</td><td>${fmt((f.compute_p99 || {})[name], 2)}</td>` +
      `<td>${missed ? "misses its wall-clock period" : ""}</td>`;
    tbody.appendChild(row);
  }
  const s = f.stats || {};
  const misses = Object.entries(s.misses || {}).map(([k, v]) => `${k}: ${v}`).join(", ") || "none";
  document.querySelector("#stats tbody").innerHTML =
    `<tr><td>trials</td><td id="stat-trials">${s.trials ?? 0}</td></tr>` +
    `<tr><td>hits</td><td>${s.hits ?? 0}</td></tr><tr><td>returns</td><td>${s.returns ?? 0}</td></tr>` +
    `<tr><td>misses</td><td>${misses}</td></tr>` +
    `<tr><td>real-time factor</td><td>${f.rtf === null || f.rtf === undefined ? "-" : f.rtf.toFixed(2)}</td></tr>`;
}

let lastTable = 0;
function onFrame(f) {
  const d = window.cyboracketDashboard;
  d.frames += 1; d.last = f;
  const t = f.wall;
  plots.latency.series[0].push(t, f.lat_med);
  plots.latency.series[1].push(t, f.lat_p99);
  // Each measurement once (frames overlap: each carries the last few), accepted and gated apart.
  if (d.lastD2T > (f.t ?? Infinity)) { d.lastD2T = -Infinity; plots.d2.series.forEach((s) => { s.t = []; s.y = []; }); }  // clock reset
  for (const [tm, d2, ok] of f.d2_recent || []) {
    if (tm <= d.lastD2T) continue;
    plots.d2.series[ok ? 0 : 1].push(tm, d2);
    d.lastD2T = tm;
  }
  if (typeof f.gate_d2 === "number") {
    plots.d2.opts.hline = f.gate_d2;
    document.getElementById("gate-d2").textContent = f.gate_d2.toFixed(2);
  }
  plots.rates.series[0].push(t, f.stats ? f.stats.hit_rate : null);
  plots.rates.series[1].push(t, f.stats ? f.stats.return_rate : null);
  setPill("state", `state: ${f.state}`, f.state === "estopped" || f.state === "fault" ? "bad" : f.state === "running" ? "ok" : "");
  setPill("phase", `phase: ${f.phase}`);
  const now = performance.now();
  if (now - lastTable > 500) { renderTables(f); lastTable = now; }
}

function connect() {
  const proto = window.location.protocol === "https:" ? "wss" : "ws";
  const url = `${proto}://${window.location.host}/api/telemetry` + (token ? `?token=${encodeURIComponent(token)}` : "");
  const ws = new WebSocket(url);
  ws.onopen = () => setPill("conn", "live", "ok");
  ws.onmessage = (ev) => onFrame(JSON.parse(ev.data));
  ws.onclose = () => { setPill("conn", "disconnected", "bad"); setTimeout(connect, 1000); };
}

function drawAll() { Object.values(plots).forEach((p) => p.draw()); requestAnimationFrame(drawAll); }

document.getElementById("estop").addEventListener("click", async () => {
  const headers = { "Content-Type": "application/json" };
  if (token) headers["Authorization"] = `Bearer ${token}`;
  const r = await fetch("/api/estop", { method: "POST", headers, body: JSON.stringify({ reason: "dashboard" }) });
  if (!r.ok) alert(`e-stop refused: ${r.status}`);
});

// The page names the 3D console without any token; the console wants the same one as this page.
const consoleLink = document.getElementById("console-link");
if (token && consoleLink) consoleLink.href = `${consoleLink.href.split("?")[0]}?token=${encodeURIComponent(token)}`;

connect();
requestAnimationFrame(drawAll);

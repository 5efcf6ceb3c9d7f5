// The playground: a form for a plan request, the API's answers drawn as plain SVG. No libraries,
// nothing loaded from anywhere but this server.
"use strict";

const $ = (id) => document.getElementById(id);
const SVG = "http://www.w3.org/2000/svg"; // an XML namespace name, never fetched

function setStatus(state, text) {
  const el = $("status");
  el.dataset.state = state;
  el.textContent = text;
}

// --- the API -------------------------------------------------------------------------------

class ApiError extends Error {
  constructor(status, problem) {
    super((problem && problem.title) || `HTTP ${status}`);
    this.status = status;
    this.problem = problem;
  }
}

async function api(path, body) {
  const headers = { Accept: "application/json, application/problem+json" };
  const key = $("api-key").value.trim();
  if (key) headers.Authorization = `Bearer ${key}`;
  const init = { method: body === undefined ? "GET" : "POST", headers };
  if (body !== undefined) {
    headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  const r = await fetch(path, init);
  const text = await r.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (e) { data = { title: `HTTP ${r.status}`, detail: text }; }
  if (!r.ok) throw new ApiError(r.status, data);
  return data;
}

// --- the form ------------------------------------------------------------------------------

function option(select, value, label) {
  const o = document.createElement("option");
  o.value = value;
  o.textContent = label || value;
  select.appendChild(o);
}

function addRow(tbody, values) {
  const tr = document.createElement("tr");
  for (const v of values) {
    const td = document.createElement("td");
    const input = document.createElement("input");
    input.type = "number";
    input.step = "any";
    input.value = v;
    td.appendChild(input);
    tr.appendChild(td);
  }
  const td = document.createElement("td");
  const del = document.createElement("button");
  del.type = "button";
  del.textContent = "remove";
  del.addEventListener("click", () => tr.remove());
  td.appendChild(del);
  tr.appendChild(td);
  tbody.appendChild(tr);
}

function rows(tableId) {
  return [...$(tableId).querySelectorAll("tbody tr")].map(
    (tr) => [...tr.querySelectorAll("input")].map((i) => Number(i.value)));
}

function routeKind() {
  return document.querySelector('input[name="route-kind"]:checked').value;
}

function setRouteKind(kind) {
  for (const r of document.querySelectorAll('input[name="route-kind"]')) r.checked = r.value === kind;
  $("route-cycle").hidden = kind !== "cycle";
  $("route-name").hidden = kind !== "name";
  $("route-segments").hidden = kind !== "segments";
}

function parseJson(text, field) {
  try { return JSON.parse(text); } catch (e) {
    throw new ApiError(0, { title: "Not JSON", detail: `${field}: ${e.message}` });
  }
}

function request() {
  const vehicleText = $("vehicle-json").value.trim();
  const kind = routeKind();
  let route;
  if (kind === "cycle") route = { cycle: $("cycle").value };
  else if (kind === "name") route = { name: $("route-name-select").value };
  else {
    route = { segments: rows("segments").map(([l, v, g]) => ({ length_m: l, speed_limit_kmh: v, grade_pct: g || 0 })) };
    const stops = rows("stops").map(([s, d]) => ({ s_m: s, dwell_s: d }));
    if (stops.length) route.stops = stops;
  }
  const req = {
    vehicle: vehicleText ? parseJson(vehicleText, "vehicle") : $("vehicle").value,
    route,
    planner: $("planner").value,
    options: parseJson($("options").value.trim() || "{}", "options"),
    output_step_m: Number($("output-step").value) || 10,
  };
  const extra = $("extra-time").value.trim();
  if (extra !== "") req.preferences = { extra_time_pct: Number(extra) };
  return req;
}

// --- errors ----------------------------------------------------------------------------------

function showError(err) {
  const box = $("error");
  box.hidden = false;
  box.replaceChildren();
  const p = (err && err.problem) || { title: String(err), detail: "" };
  const h = document.createElement("h2");
  h.id = "error-title";
  h.textContent = `${p.title || "Error"}${p.status ? ` (${p.status})` : ""}`;
  box.appendChild(h);
  if (p.detail) {
    const d = document.createElement("p");
    d.id = "error-detail";
    d.textContent = p.detail;
    box.appendChild(d);
  }
  if (Array.isArray(p.errors) && p.errors.length) {
    const ul = document.createElement("ul");
    for (const e of p.errors) {
      const li = document.createElement("li");
      li.textContent = `${(e.loc || []).join(".")}: ${e.msg}`;
      ul.appendChild(li);
    }
    box.appendChild(ul);
  }
  const pre = document.createElement("pre");
  pre.textContent = JSON.stringify(p, null, 2);
  box.appendChild(pre);
  setStatus("error", "the request was refused: see the problem below the form");
}

function clearError() {
  $("error").hidden = true;
  $("error").replaceChildren();
}

// --- charts: plain SVG -------------------------------------------------------------------------

function el(name, attrs, text) {
  const e = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

function ticks(lo, hi, n) {
  const span = hi - lo || 1;
  const step0 = span / n;
  const mag = 10 ** Math.floor(Math.log10(step0));
  const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= step0);
  const out = [];
  for (let t = Math.ceil(lo / step) * step; t <= hi + 1e-9 * span; t += step) out.push(Number(t.toPrecision(12)));
  return out;
}

// series: [{x, y, color, label, step, dots, dash}]; opts: {xlabel, ylabel, markers: [{x, label}]}
function chart(containerId, series, opts) {
  const W = 560, H = 260, L = 56, R = 10, T = 10, B = 40;
  const box = $(containerId);
  box.replaceChildren();
  const finite = (v) => v !== null && v !== undefined && Number.isFinite(v);
  const xs = series.flatMap((s) => s.x.filter(finite));
  const ys = series.flatMap((s) => s.y.filter(finite));
  if (!xs.length || !ys.length) return;
  let [x0, x1] = [Math.min(...xs), Math.max(...xs)];
  let [y0, y1] = [Math.min(...ys), Math.max(...ys)];
  if (x1 === x0) x1 = x0 + 1;
  if (y1 === y0) { y0 -= 1; y1 += 1; }
  const pad = 0.05 * (y1 - y0);
  y0 -= pad; y1 += pad;
  const sx = (x) => L + ((x - x0) / (x1 - x0)) * (W - L - R);
  const sy = (y) => T + (1 - (y - y0) / (y1 - y0)) * (H - T - B);
  const svg = el("svg", { viewBox: `0 0 ${W} ${H}`, width: W, height: H, role: "img", "data-series": series.length });
  svg.appendChild(el("rect", { x: L, y: T, width: W - L - R, height: H - T - B, fill: "none", stroke: "#999" }));
  for (const t of ticks(x0, x1, 6)) {
    svg.appendChild(el("line", { x1: sx(t), x2: sx(t), y1: H - B, y2: H - B + 4, stroke: "#999" }));
    svg.appendChild(el("text", { x: sx(t), y: H - B + 15, "text-anchor": "middle" }, String(t)));
  }
  for (const t of ticks(y0, y1, 5)) {
    svg.appendChild(el("line", { x1: L - 4, x2: W - R, y1: sy(t), y2: sy(t), stroke: "#eee" }));
    svg.appendChild(el("text", { x: L - 6, y: sy(t) + 4, "text-anchor": "end" }, String(t)));
  }
  svg.appendChild(el("text", { x: (L + W - R) / 2, y: H - 4, "text-anchor": "middle" }, opts.xlabel));
  svg.appendChild(el("text", { x: 12, y: (T + H - B) / 2, transform: `rotate(-90 12 ${(T + H - B) / 2})`,
    "text-anchor": "middle" }, opts.ylabel));
  for (const m of opts.markers || []) {
    svg.appendChild(el("line", { x1: sx(m.x), x2: sx(m.x), y1: T, y2: H - B, stroke: "#888", "stroke-dasharray": "2 3",
      class: "marker" }));
    if (m.label) svg.appendChild(el("text", { x: sx(m.x) + 3, y: T + 11 }, m.label));
  }
  series.forEach((s, k) => {
    let d = "";
    let pen = false;
    for (let i = 0; i < s.x.length; i++) {
      if (!finite(s.x[i]) || !finite(s.y[i])) { pen = false; continue; }
      const X = sx(s.x[i]).toFixed(1), Y = sy(s.y[i]).toFixed(1);
      if (s.step && pen && i > 0) d += `H${X}V${Y}`;
      else d += `${pen ? "L" : "M"}${X} ${Y}`;
      pen = true;
    }
    svg.appendChild(el("path", { d, fill: "none", stroke: s.color, "stroke-width": s.width || 1.5,
      "stroke-dasharray": s.dash || "", class: "series", "data-label": s.label }));
    if (s.dots) {
      s.x.forEach((x, i) => {
        if (finite(x) && finite(s.y[i])) {
          svg.appendChild(el("circle", { cx: sx(x), cy: sy(s.y[i]), r: s.dotSize || 3, fill: s.color, class: "point" }));
        }
      });
    }
    svg.appendChild(el("rect", { x: L + 8 + 150 * k, y: H - B - 16, width: 10, height: 3, fill: s.color }));
    svg.appendChild(el("text", { x: L + 22 + 150 * k, y: H - B - 12 }, s.label));
  });
  box.appendChild(svg);
}

// --- results ---------------------------------------------------------------------------------

function num(v, digits) {
  return v === null || v === undefined || !Number.isFinite(v) ? "–" : v.toFixed(digits);
}

function summaryItem(dl, id, label, value, text) {
  const dt = document.createElement("dt");
  dt.textContent = label;
  const dd = document.createElement("dd");
  dd.id = id;
  dd.dataset.value = value === null || value === undefined ? "" : String(value);
  dd.textContent = text;
  dl.append(dt, dd);
}

function showPlan(plan) {
  const s = plan.summary;
  const b = s.baseline || {};
  const box = $("summary");
  box.replaceChildren();
  const dl = document.createElement("dl");
  summaryItem(dl, "summary-planner", "Planner", plan.planner, `${plan.planner} (${plan.status})`);
  summaryItem(dl, "summary-energy", "Energy", s.energy_kwh,
    `${num(s.energy_kwh, 4)} kWh (${num(s.energy_wh_per_km, 1)} Wh/km)`);
  summaryItem(dl, "summary-saving", "Saving", b.savings_pct,
    `${num(b.savings_pct, 2)} % against the baseline's ${num(b.energy_kwh, 4)} kWh`);
  summaryItem(dl, "summary-time", "Trip time", s.trip_time_s,
    `${num(s.trip_time_s, 1)} s (baseline ${num(b.trip_time_s, 1)} s)`);
  box.appendChild(dl);
  if (plan.warnings && plan.warnings.length) {
    const ul = document.createElement("ul");
    ul.id = "warnings";
    for (const w of plan.warnings) { const li = document.createElement("li"); li.textContent = w; ul.appendChild(li); }
    box.appendChild(ul);
  }
  box.dataset.state = "plan";
  const p = plan.profile;
  const km = (xs) => xs.map((x) => x / 1000);
  const base = plan.baseline_profile;
  const speed = [
    { x: km(p.s_m), y: p.speed_limit_kmh, color: "#888", label: "limit", step: true, width: 1 },
    { x: km(p.s_m), y: p.speed_kmh, color: "#1f77b4", label: `plan (${plan.planner})` },
  ];
  if (base) speed.splice(1, 0, { x: km(base.s_m), y: base.speed_kmh, color: "#ff7f0e", label: "baseline", width: 1 });
  const stops = (p.s_m || []).filter((s, i) => i > 0 && s === p.s_m[i - 1]).map((s) => ({ x: s / 1000, label: "stop" }));
  chart("speed-chart", speed, { xlabel: "distance (km)", ylabel: "speed (km/h)", markers: stops });
  const z = [0];
  for (let i = 1; i < p.s_m.length; i++) z.push(z[i - 1] + (p.s_m[i] - p.s_m[i - 1]) * (p.grade_pct[i - 1] || 0) / 100);
  chart("elevation-chart", [{ x: km(p.s_m), y: z, color: "#8c564b", label: "elevation (m)" },
  ], { xlabel: "distance (km)", ylabel: "elevation (m)", markers: stops });
  const power = p.battery_power_kw || p.fuel_rate_g_per_s || [];
  chart("power-chart", [{ x: km(p.s_m), y: power, color: "#d62728", label: p.battery_power_kw ? "battery (kW)" :
    "fuel (g/s)", step: true, width: 1 }], { xlabel: "distance (km)",
    ylabel: p.battery_power_kw ? "battery power (kW)" : "fuel rate (g/s)" });
  const soc = p.soc && p.soc.some((v) => v !== null) ? p.soc.map((v) => (v === null ? null : 100 * v)) : p.fuel_l || [];
  chart("soc-chart", [{ x: km(p.s_m), y: soc, color: "#2ca02c", label: p.soc ? "SOC (%)" : "fuel (l)" }],
    { xlabel: "distance (km)", ylabel: p.soc ? "SOC (%)" : "fuel used (l)" });
}

function showTradeoff(front) {
  const pts = front.points.filter((p) => p.trip_time_s !== null && !p.rises);
  const flagged = front.points.filter((p) => p.rises);
  const series = [{ x: pts.map((p) => p.trip_time_s), y: pts.map((p) => p.energy_kwh), color: "#1f77b4",
    label: `plans (${front.planner})`, dots: true },
  { x: [front.baseline.trip_time_s], y: [front.baseline.energy_kwh], color: "#ff7f0e", label: "baseline", dots: true,
    dotSize: 5 }];
  if (flagged.length) {
    series.push({ x: flagged.map((p) => p.trip_time_s), y: flagged.map((p) => p.energy_kwh), color: "#d62728",
      label: "rises (flagged)", dots: true, width: 0 });
  }
  chart("tradeoff-chart", series, { xlabel: "trip time (s)", ylabel: "energy (kWh)",
    markers: [{ x: front.baseline.trip_time_s, label: "baseline" }] });
  $("tradeoff-chart").dataset.points = String(front.points.length);
}

// --- actions ---------------------------------------------------------------------------------

async function doPlan() {
  clearError();
  setStatus("busy", "planning…");
  try {
    const plan = await api("/v1/plans", request());
    showPlan(plan);
    setStatus("done", `planned in ${num(plan.solver.solve_time_ms, 0)} ms`);
  } catch (err) {
    showError(err);
  }
}

async function doTradeoff() {
  clearError();
  setStatus("busy", "planning the trade-off…");
  try {
    const req = request();
    delete req.preferences;
    req.points = Number($("points").value) || 8;
    const front = await api("/v1/tradeoff", req);
    showTradeoff(front);
    setStatus("done", `trade-off of ${front.points.length} points in ${num(front.solver.solve_time_ms, 0)} ms`);
  } catch (err) {
    showError(err);
  }
}

function segmentsFromQuery(text) {
  // "800:50:0,1000:70:2": length (m), limit (km/h), grade (%) per segment
  return text.split(",").map((part) => part.split(":").map(Number));
}

async function init() {
  setStatus("busy", "loading the catalogue…");
  try {
    const [vehicles, cycles, routes, planners] = await Promise.all([
      api("/v1/vehicles"), api("/v1/cycles"), api("/v1/routes"), api("/v1/planners")]);
    for (const v of vehicles) option($("vehicle"), v.id, `${v.id}: ${v.name}`);
    for (const c of cycles) option($("cycle"), c.id);
    for (const r of routes) option($("route-name-select"), r.id, `${r.id}: ${r.title}`);
    for (const p of planners) if (p.available !== false) option($("planner"), p.name);
  } catch (err) {
    showError(err);
    return;
  }
  for (const r of document.querySelectorAll('input[name="route-kind"]')) {
    r.addEventListener("change", () => setRouteKind(routeKind()));
  }
  $("add-segment").addEventListener("click", () => addRow($("segments").querySelector("tbody"), [1000, 50, 0]));
  $("add-stop").addEventListener("click", () => addRow($("stops").querySelector("tbody"), [500, 20]));
  $("form").addEventListener("submit", (e) => { e.preventDefault(); doPlan(); });
  $("tradeoff-btn").addEventListener("click", doTradeoff);
  addRow($("segments").querySelector("tbody"), [800, 50, 0]);
  addRow($("segments").querySelector("tbody"), [1000, 70, 2]);

  const q = new URLSearchParams(window.location.search);
  if (q.get("vehicle")) $("vehicle").value = q.get("vehicle");
  if (q.get("planner")) $("planner").value = q.get("planner");
  if (q.get("options")) $("options").value = q.get("options");
  if (q.get("extra_time_pct")) $("extra-time").value = q.get("extra_time_pct");
  if (q.get("points")) $("points").value = q.get("points");
  if (q.get("output_step_m")) $("output-step").value = q.get("output_step_m");
  if (q.get("cycle")) { setRouteKind("cycle"); $("cycle").value = q.get("cycle"); }
  if (q.get("route")) { setRouteKind("name"); $("route-name-select").value = q.get("route"); }
  if (q.get("segments")) {
    setRouteKind("segments");
    const body = $("segments").querySelector("tbody");
    body.replaceChildren();
    for (const seg of segmentsFromQuery(q.get("segments"))) addRow(body, seg);
  }
  if (q.get("stops")) {
    const body = $("stops").querySelector("tbody");
    for (const st of segmentsFromQuery(q.get("stops"))) addRow(body, st);
  }
  setStatus("idle", "");
  if (q.get("cycle") || q.get("route") || q.get("segments")) {
    await doPlan();
    if (q.get("tradeoff") && $("status").dataset.state === "done") await doTradeoff();
  }
}

init();

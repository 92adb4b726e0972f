// dgcal dashboard: vanilla JS and inline SVG, no external code (works air-gapped).
// One fetch of the stability report per installation; each chart series is one SVG path, so
// ten years of daily data stay a handful of DOM nodes. Charts carry data-points (the number of
// days drawn) for the headless-browser test.
//
// Data sources: the service (`/v1/...`), or with `?demo` the static fixture `demo.json`
// ({installations: [...], reports: {id: report}, results: {id: {flight_id: result}}}).
"use strict";

const SVG_NS = "http://www.w3.org/2000/svg";
const DAY_MS = 86400000;
const ANGLES = ["omega", "phi", "kappa"];
const ANGLE_SYMBOLS = { omega: "ω", phi: "φ", kappa: "κ" };
const MARGIN = { left: 62, right: 12, top: 10, bottom: 22 };
const PAGE_ROWS = 50;
// Radians per unit, and the decimals that show a boresight angle (~0.01 gon) to ~0.1 µrad.
const UNIT_RAD = { gon: Math.PI / 200, deg: Math.PI / 180, rad: 1, mgon: Math.PI / 200000, mdeg: Math.PI / 180000, arcsec: Math.PI / 648000 };
const UNIT_DIGITS = { gon: 5, deg: 5, rad: 7, mgon: 2, mdeg: 2, arcsec: 2 };

// A link may fix the angle unit, the zoom and the table page, so a view can be bookmarked or
// sent (and loaded by the headless test): `?installation=ID&unit=arcsec&from=2001-02-01&to=
// 2001-02-28&page=2`. Invalid values are ignored.
const linkParams = new URLSearchParams(location.search);
const linkDay = (key) => (/^\d{4}-\d{2}-\d{2}$/.test(linkParams.get(key) || "") ? linkParams.get(key) : null);
const linkUnit = Object.prototype.hasOwnProperty.call(UNIT_RAD, linkParams.get("unit")) ? linkParams.get("unit") : null;
let linkPage = Math.max(0, (parseInt(linkParams.get("page"), 10) || 1) - 1);

const state = {
  raw: null, report: null, installation: null, selected: null, demo: null,
  unit: linkUnit || localStorage.getItem("dgcal.unit") || "", page: 0,
  zoom: [linkDay("from"), linkDay("to")],
};

// ---------------------------------------------------------------------------------------------
// Data access

const demoMode = new URLSearchParams(location.search).has("demo");

async function getJson(url) {
  const response = await fetch(url, { headers: { Accept: "application/json" } });
  if (!response.ok) {
    let detail = "";
    try { detail = (await response.json()).detail || ""; } catch (_) { /* not problem+json */ }
    throw new Error(`${url}: ${response.status} ${response.statusText} ${detail}`.trim());
  }
  return response.json();
}

async function demo() {
  if (!state.demo) state.demo = await getJson("/dashboard/demo.json");
  return state.demo;
}

const api = {
  async installations() {
    if (demoMode) return (await demo()).installations;
    // The service lists {name, settings: {description?}, ...}; the fixture {installation, description}.
    const list = await getJson("/v1/installations");
    return list.map((i) => ({ installation: i.name, description: (i.settings || {}).description || "" }));
  },
  async overview() {
    if (demoMode) return (await demo()).installations.map((i) => ({ installation: i.installation, description: i.description }));
    return getJson("/v1/overview");
  },
  async stability(id) {
    if (demoMode) return (await demo()).reports[id];
    return getJson(`/v1/installations/${encodeURIComponent(id)}/stability`);
  },
  async result(id, flight) {
    if (demoMode) {
      const r = ((await demo()).results || {})[id] || {};
      if (!r[flight]) throw new Error(`no adjustment result for flight ${flight}`);
      return r[flight];
    }
    return getJson(`/v1/installations/${encodeURIComponent(id)}/flights/${encodeURIComponent(flight)}/result`);
  },
};

// ---------------------------------------------------------------------------------------------
// Small helpers

const $ = (id) => document.getElementById(id);
function status(text, error = false) {
  const el = $("status");
  el.textContent = text;
  el.classList.toggle("error", error);
}
function svgEl(name, attrs = {}, text) {
  const el = document.createElementNS(SVG_NS, name);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, v);
  if (text !== undefined) el.textContent = text;
  return el;
}
function el(name, attrs = {}, text) {
  const e = document.createElement(name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}
const dayMs = (day) => Date.parse(`${day}T00:00:00Z`);
const angleDigits = () => UNIT_DIGITS[(state.report || {}).angle_unit] ?? 4;
const fmt = (v, digits = angleDigits()) => (v === null || v === undefined || Number.isNaN(v) ? "–" : v.toFixed(digits));
const inZoom = (day) => (!state.zoom[0] || day >= state.zoom[0]) && (!state.zoom[1] || day <= state.zoom[1]);
const isImported = (d) => (d.sources || []).some((s) => s !== "dgcal");

// The report with every angle in `unit` (the service reports in the installation's unit; the
// dashboard may show another). Lengths, σ0 and statistics of flags stay as they are.
function convertReport(raw, unit) {
  if (!unit || unit === raw.angle_unit || !UNIT_RAD[raw.angle_unit]) return raw;
  const k = UNIT_RAD[raw.angle_unit] / UNIT_RAD[unit];
  const v = (x) => (x === null || x === undefined ? x : x * k);
  const t = (a) => (a ? a.map(v) : a);
  const b = (x) => (x ? Object.fromEntries(ANGLES.map((a) => [a, { ...x[a], value: v(x[a].value), sigma: v(x[a].sigma) }])) : x);
  const stats = (s) => ({ ...s, mean: t(s.mean), std_sample: t(s.std_sample), std_population: t(s.std_population) });
  return {
    ...raw,
    angle_unit: unit,
    days: raw.days.map((d) => ({ ...d, boresight: b(d.boresight), eo_std_attitude: t(d.eo_std_attitude) })),
    summary: { all: stats(raw.summary.all), accepted: stats(raw.summary.accepted) },
    rolling: raw.rolling.map((r) => ({ ...r, mean: t(r.mean), std_sample: t(r.std_sample), std_population: t(r.std_population) })),
    recommended: { ...raw.recommended, boresight: b(raw.recommended.boresight) },
  };
}
const f1 = (v) => Math.round(v * 10) / 10;

function niceTicks(lo, hi, count = 4) {
  if (!(hi > lo)) { hi = lo + 1; }
  const raw = (hi - lo) / count;
  const mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) || raw;
  const ticks = [];
  for (let t = Math.ceil(lo / step) * step; t <= hi + step * 1e-9; t += step) ticks.push(Math.abs(t) < step * 1e-9 ? 0 : t);
  return ticks;
}

function timeTicks(x0, x1) {
  const spanDays = (x1 - x0) / DAY_MS;
  const ticks = [];
  const d = new Date(x0);
  d.setUTCHours(0, 0, 0, 0);
  if (spanDays > 3 * 365) {
    d.setUTCMonth(0, 1);
    for (; d.getTime() <= x1; d.setUTCFullYear(d.getUTCFullYear() + 1)) if (d.getTime() >= x0) ticks.push([d.getTime(), String(d.getUTCFullYear())]);
  } else if (spanDays > 60) {
    d.setUTCDate(1);
    const step = spanDays > 720 ? 6 : spanDays > 240 ? 3 : 1;
    for (; d.getTime() <= x1; d.setUTCMonth(d.getUTCMonth() + step)) if (d.getTime() >= x0) ticks.push([d.getTime(), d.toISOString().slice(0, 7)]);
  } else {
    const step = spanDays > 20 ? 7 : 1;
    for (; d.getTime() <= x1; d.setUTCDate(d.getUTCDate() + step)) if (d.getTime() >= x0) ticks.push([d.getTime(), d.toISOString().slice(5, 10)]);
  }
  return ticks;
}

// ---------------------------------------------------------------------------------------------
// A time chart: frame, grid, events; the caller adds paths through `plot`.

function timeChart(svg, days, yRange, yDigits, yLabel = "") {
  svg.replaceChildren();
  const width = svg.clientWidth || 900;
  const height = svg.clientHeight || 180;
  svg.setAttribute("viewBox", `0 0 ${width} ${height}`);
  const xs = days.map(dayMs);
  const shown = days.filter(inZoom).map(dayMs);
  let x0 = state.zoom[0] ? dayMs(state.zoom[0]) : shown.length ? shown[0] : Date.now();
  let x1 = state.zoom[1] ? dayMs(state.zoom[1]) : shown.length ? shown[shown.length - 1] : x0 + DAY_MS;
  if (x1 - x0 < DAY_MS) { x0 -= DAY_MS; x1 += DAY_MS; }
  const pad = (x1 - x0) * 0.02;
  x0 -= pad; x1 += pad;
  let [y0, y1] = yRange;
  if (!(y1 > y0)) { y0 -= 1; y1 += 1; }
  const ypad = (y1 - y0) * 0.08;
  y0 -= ypad; y1 += ypad;
  const X = (t) => MARGIN.left + ((t - x0) / (x1 - x0)) * (width - MARGIN.left - MARGIN.right);
  const Y = (v) => height - MARGIN.bottom - ((v - y0) / (y1 - y0)) * (height - MARGIN.top - MARGIN.bottom);
  let grid = "";
  for (const t of niceTicks(y0, y1)) {
    grid += `M${MARGIN.left},${Y(t).toFixed(1)}H${width - MARGIN.right}`;
    svg.appendChild(svgEl("text", { x: MARGIN.left - 4, y: Y(t) + 4, "text-anchor": "end", class: "axis-label" }, t.toFixed(yDigits)));
  }
  for (const [t, label] of timeTicks(x0, x1)) {
    grid += `M${X(t).toFixed(1)},${MARGIN.top}V${height - MARGIN.bottom}`;
    svg.appendChild(svgEl("text", { x: X(t), y: height - 6, "text-anchor": "middle", class: "axis-label" }, label));
  }
  svg.insertBefore(svgEl("path", { class: "grid", d: grid }), svg.firstChild);
  if (yLabel) {
    const cy = (MARGIN.top + height - MARGIN.bottom) / 2;
    svg.appendChild(svgEl("text", { x: 10, y: cy, transform: `rotate(-90 10 ${cy})`, "text-anchor": "middle", class: "y-label" }, yLabel));
  }
  const plot = (cls, d) => { if (d) svg.appendChild(svgEl("path", { class: cls, d })); };
  const events = (state.report.events || []);
  let eventPath = "";
  for (const e of events) {
    const x = X(dayMs(e.day));
    if (x < MARGIN.left || x > width - MARGIN.right) continue;
    eventPath += `M${x.toFixed(1)},${MARGIN.top}V${height - MARGIN.bottom}`;
    const label = svgEl("text", { x: x + 3, y: MARGIN.top + 10, class: "event-label" }, e.kind.replace(/_/g, " "));
    label.appendChild(svgEl("title", {}, `${e.day} ${e.kind}: ${e.note}`));
    svg.appendChild(label);
  }
  plot("event", eventPath);
  return { X, Y, xs, width, height, plot };
}

const dot = (x, y) => `M${x.toFixed(1)},${y.toFixed(1)}h0`;

function attachHover(svg, chart, describe) {
  svg.onmousemove = (ev) => {
    const box = svg.getBoundingClientRect();
    const px = ((ev.clientX - box.left) / box.width) * chart.width;
    const i = nearest(chart.xs.map(chart.X), px);
    const tip = $("tooltip");
    if (i < 0) { tip.hidden = true; return; }
    tip.textContent = describe(i);
    tip.style.left = `${ev.clientX + 12}px`;
    tip.style.top = `${ev.clientY + 12}px`;
    tip.hidden = false;
  };
  svg.onmouseleave = () => { $("tooltip").hidden = true; };
  svg.onclick = (ev) => {
    const box = svg.getBoundingClientRect();
    const px = ((ev.clientX - box.left) / box.width) * chart.width;
    const i = nearest(chart.xs.map(chart.X), px);
    if (i >= 0) selectDay(i);
  };
}

function nearest(sorted, value) {
  if (!sorted.length) return -1;
  let lo = 0, hi = sorted.length - 1;
  while (hi - lo > 1) {
    const mid = (lo + hi) >> 1;
    if (sorted[mid] < value) lo = mid; else hi = mid;
  }
  return Math.abs(sorted[lo] - value) <= Math.abs(sorted[hi] - value) ? lo : hi;
}

// ---------------------------------------------------------------------------------------------
// Figure 7: deviation of each angle from the accepted mean.

function drawBoresight(report) {
  const days = report.days;
  const centre = (report.summary.accepted.mean || report.summary.all.mean || [0, 0, 0]);
  ANGLES.forEach((angle, a) => {
    const svg = $(`chart-${angle}`);
    const dev = days.map((d) => d.boresight[angle].value - centre[a]);
    const sig = days.map((d) => d.boresight[angle].sigma ?? null);
    const band = report.rolling.map((r) => (r.mean && r.std_sample ? [r.mean[a] - centre[a] - r.std_sample[a], r.mean[a] - centre[a] + r.std_sample[a]] : null));
    let lo = 0, hi = 0;
    dev.forEach((v, i) => { if (inZoom(days[i].day)) { lo = Math.min(lo, v - (sig[i] || 0)); hi = Math.max(hi, v + (sig[i] || 0)); } });
    band.forEach((b, i) => { if (b && inZoom(report.rolling[i].day)) { lo = Math.min(lo, b[0]); hi = Math.max(hi, b[1]); } });
    const chart = timeChart(svg, days.map((d) => d.day), [lo, hi], angleDigits(), `Δ${ANGLE_SYMBOLS[angle]} − mean [${report.angle_unit}]`);
    const { X, Y, xs } = chart;
    // Rolling band as one polygon per run of days that have it.
    let bandPath = "";
    let run = [];
    const flush = () => {
      if (run.length) {
        const top = run.map(([i, b]) => `${X(xs[i]).toFixed(1)},${Y(b[1]).toFixed(1)}`);
        const bottom = run.slice().reverse().map(([i, b]) => `${X(xs[i]).toFixed(1)},${Y(b[0]).toFixed(1)}`);
        bandPath += `M${top.join("L")}L${bottom.join("L")}Z`;
      }
      run = [];
    };
    band.forEach((b, i) => {
      if (!inZoom(days[i].day)) { flush(); return; }
      if (b && (i === 0 || days[i].segment === days[i - 1].segment)) run.push([i, b]); else { flush(); if (b) run.push([i, b]); }
    });
    flush();
    chart.plot("band", bandPath);
    chart.plot("zero", `M${MARGIN.left},${Y(0).toFixed(1)}H${chart.width - MARGIN.right}`);
    let sigmas = "", accepted = "", flagged = "", excluded = "", imported = "";
    let shown = 0;
    days.forEach((d, i) => {
      if (!inZoom(d.day)) return;
      shown++;
      const x = X(xs[i]), y = Y(dev[i]);
      if (sig[i]) sigmas += `M${x.toFixed(1)},${Y(dev[i] - sig[i]).toFixed(1)}V${Y(dev[i] + sig[i]).toFixed(1)}`;
      if (d.flags.length) flagged += dot(x, y); else if (isImported(d)) imported += dot(x, y); else accepted += dot(x, y);
      if (d.excluded) excluded += `M${(x - 5).toFixed(1)},${y.toFixed(1)}a5,5 0 1,0 10,0a5,5 0 1,0 -10,0`;
    });
    chart.plot("sigma", sigmas);
    chart.plot("dots accepted", accepted);
    chart.plot("dots imported", imported);
    chart.plot("dots flagged", flagged);
    chart.plot("excluded-ring", excluded);
    if (state.selected !== null && days[state.selected]) {
      const x = X(xs[state.selected]);
      chart.plot("selected", `M${x.toFixed(1)},${MARGIN.top}V${chart.height - MARGIN.bottom}`);
    }
    svg.dataset.points = String(shown);
    attachHover(svg, chart, (i) => {
      const d = days[i];
      const b = d.boresight[angle];
      return `${d.day}  ${d.flights.join(", ")}\nΔ${ANGLE_SYMBOLS[angle]} = ${fmt(b.value)} ${report.angle_unit}` +
        (b.sigma ? ` ± ${fmt(b.sigma)}` : "") + `\ndeviation ${fmt(dev[i])}` +
        (isImported(d) ? `\nimported from ${d.sources.join(", ")}` : "") +
        (d.flags.length ? `\n${d.flags.map((f) => f.kind).join(", ")}` : "") + (d.excluded ? "\nexcluded" : "");
    });
  });
}

// Three series (x, y, z or ω, φ, κ) per day, drawn as lines with dots.
function drawTriple(svgId, days, values, digits, unit, yLabel) {
  const svg = $(svgId);
  const rows = [];
  days.forEach((d, i) => { if (values[i] && inZoom(d.day)) rows.push(i); });
  let hi = 0;
  rows.forEach((i) => values[i].forEach((v) => { hi = Math.max(hi, v); }));
  const chart = timeChart(svg, days.map((d) => d.day), [0, hi], digits, yLabel);
  const { X, Y, xs } = chart;
  for (let k = 0; k < 3; k++) {
    let line = "", dots = "";
    rows.forEach((i, j) => {
      const x = X(xs[i]).toFixed(1), y = Y(values[i][k]).toFixed(1);
      line += `${j ? "L" : "M"}${x},${y}`;
      dots += `M${x},${y}h0`;
    });
    chart.plot(`line s${k}`, line);
    chart.plot(`dots s${k}`, dots);
  }
  svg.dataset.points = String(rows.length);
  attachHover(svg, chart, (i) => {
    const v = values[i];
    return `${days[i].day}\n${v ? v.map((x) => fmt(x, digits)).join("  ") + " " + unit : "no data"}`;
  });
}

function drawEo(report) {
  const days = report.days;
  drawTriple("chart-eo-position", days, days.map((d) => d.eo_std_position_m || null), 3, "m", "STD [m]");
  drawTriple("chart-eo-attitude", days, days.map((d) => d.eo_std_attitude || null), angleDigits(), report.angle_unit, `STD [${report.angle_unit}]`);
}

function drawDg(report) {
  const days = report.days;
  const byDay = new Map(report.dg_forecast.map((r) => [r.day, r.rms_m]));
  drawTriple("chart-dg", days, days.map((d) => byDay.get(d.day) || null), 3, "m", "RMS [m]");
  const s = report.dg_forecast_summary;
  $("dg-summary").textContent = s && s.mean_rms_m
    ? `Mean RMS over ${s.n} days: X ${fmt(s.mean_rms_m[0], 3)} m, Y ${fmt(s.mean_rms_m[1], 3)} m, Z ${fmt(s.mean_rms_m[2], 3)} m.`
    : "No day has a DG forecast yet.";
}

// ---------------------------------------------------------------------------------------------
// Summary cards and the days table

function drawSummary(report) {
  const unit = report.angle_unit;
  const box = $("summary");
  box.replaceChildren();
  const card = (title, rows, note) => {
    const c = el("div", { class: "card" });
    c.appendChild(el("h4", {}, title));
    const t = el("table");
    const head = el("tr");
    ["", "ω", "φ", "κ"].forEach((h) => head.appendChild(el("th", {}, h)));
    t.appendChild(head);
    rows.forEach(([label, vals]) => {
      const tr = el("tr");
      tr.appendChild(el("td", {}, label));
      [0, 1, 2].forEach((k) => tr.appendChild(el("td", {}, vals ? fmt(vals[k]) : "–")));
      t.appendChild(tr);
    });
    c.appendChild(t);
    if (note) c.appendChild(el("div", { class: "hint" }, note));
    box.appendChild(c);
  };
  for (const [name, s] of [["All days", report.summary.all], ["Accepted days", report.summary.accepted]]) {
    card(`${name} (n = ${s.n}) [${unit}]`, [["mean", s.mean], ["STD (n)", s.std_population], ["STD (n−1)", s.std_sample]]);
  }
  const rec = report.recommended;
  if (rec.boresight) {
    const b = rec.boresight;
    card(`Recommended calibration [${unit}]`, [
      ["value", ANGLES.map((a) => b[a].value)],
      ["σ", ANGLES.map((a) => b[a].sigma ?? NaN)],
    ], `mean of ${rec.days.length} accepted days${rec.segment ? ` since ${report.segments[rec.segment].from}` : ""}` +
      (rec.vertical_offset_m ? `; vertical offset c0 = ${fmt(rec.vertical_offset_m.value, 3)} m` : ""));
  } else {
    card(`Recommended calibration [${unit}]`, [], "no accepted day in the current segment");
  }
}

function drawTable(report) {
  const tbody = document.querySelector("#days-table tbody");
  tbody.replaceChildren();
  const days = report.days;
  // Newest first, PAGE_ROWS a page: every day is reachable.
  const pages = Math.max(1, Math.ceil(days.length / PAGE_ROWS));
  state.page = Math.min(Math.max(state.page, 0), pages - 1);
  const last = days.length - 1 - state.page * PAGE_ROWS;
  const first = Math.max(0, last - PAGE_ROWS + 1);
  $("page-info").textContent = days.length
    ? `days ${days.length - last}–${days.length - first} of ${days.length} (page ${state.page + 1} of ${pages})` : "no days";
  $("page-newer").disabled = state.page === 0;
  $("page-older").disabled = state.page >= pages - 1;
  const frag = document.createDocumentFragment();
  for (let i = last; i >= first; i--) {
    const d = days[i];
    const tr = el("tr", { "data-index": String(i) });
    if (d.excluded) tr.classList.add("is-excluded");
    if (i === state.selected) tr.classList.add("is-selected");
    const worse = new Set(d.flags.filter((f) => f.kind === "gnss_ins_quality").map((f) => f.parameter));
    tr.appendChild(el("td", {}, d.day));
    tr.appendChild(el("td", {}, d.flights.join(", ")));
    const source = el("td");
    if (isImported(d)) source.appendChild(el("span", { class: "badge" }, `imported: ${d.sources.join(", ")}`));
    else source.textContent = "dgcal";
    tr.appendChild(source);
    ANGLES.forEach((a) => tr.appendChild(el("td", {}, fmt(d.boresight[a].value))));
    ["x", "y", "z"].forEach((axis, k) => {
      const td = el("td", {}, d.eo_std_position_m ? fmt(d.eo_std_position_m[k], 3) : "–");
      if (worse.has(`eo_std_position.${axis}`)) td.classList.add("worse");
      tr.appendChild(td);
    });
    ANGLES.forEach((a, k) => {
      const td = el("td", {}, d.eo_std_attitude ? fmt(d.eo_std_attitude[k]) : "–");
      if (worse.has(`eo_std_attitude.${a}`)) td.classList.add("worse");
      tr.appendChild(td);
    });
    tr.appendChild(el("td", {}, fmt(d.sigma0, 2)));
    // The reasons, readable without a click.
    const flagCell = el("td", { class: "flags-cell" });
    for (const f of d.flags) {
      const reason = el("span", { class: `reason ${f.excludes === false ? "warning" : "excludes"}` });
      reason.appendChild(el("b", {}, `${f.kind.replace(/_/g, " ")} (${f.parameter}): `));
      reason.appendChild(document.createTextNode(f.message));
      flagCell.appendChild(reason);
    }
    tr.appendChild(flagCell);
    tr.appendChild(el("td", {}, d.review ? `${d.excluded ? "excluded" : "accepted"} by ${d.review.reviewer}: ${d.review.reason}` : d.excluded ? "excluded (flag)" : "accepted"));
    frag.appendChild(tr);
  }
  tbody.appendChild(frag);
  tbody.dataset.rows = String(last - first + 1);
  tbody.onclick = (ev) => {
    const tr = ev.target.closest("tr");
    if (tr) selectDay(Number(tr.dataset.index));
  };
}

// ---------------------------------------------------------------------------------------------
// Day detail: flags and the self-calibration deformation (figures 1 and 2)

async function selectDay(i) {
  const report = state.report;
  const d = report.days[i];
  if (!d) return;
  state.selected = i;
  drawBoresight(report);
  document.querySelectorAll("#days-table tr.is-selected").forEach((tr) => tr.classList.remove("is-selected"));
  const row = document.querySelector(`#days-table tr[data-index="${i}"]`);
  if (row) row.classList.add("is-selected");
  $("day-detail").hidden = false;
  $("day-title").textContent = `${d.day} — flights ${d.flights.join(", ")}${d.excluded ? " (excluded)" : ""}`;
  const list = $("day-flags");
  list.replaceChildren();
  if (!d.flags.length) list.appendChild(el("li", {}, "No automatic flag."));
  for (const f of d.flags) {
    const li = el("li");
    li.appendChild(el("span", { class: "kind" }, `${f.kind.replace(/_/g, " ")} `));
    li.appendChild(document.createTextNode(`${f.message} (statistic ${f1(f.statistic)}, threshold ${f1(f.threshold)})`));
    list.appendChild(li);
  }
  if (d.review) list.appendChild(el("li", {}, `Review: ${d.excluded ? "excluded" : "accepted"} by ${d.review.reviewer} at ${d.review.at}: ${d.review.reason}`));
  const svg = $("chart-deformation");
  svg.replaceChildren();
  svg.dataset.points = "0";
  $("deformation-note").textContent = "Loading the adjustment result…";
  $("deformation-scale").textContent = "";
  try {
    const result = await api.result(state.installation, d.flights[0]);
    const grid = result.self_calibration && result.self_calibration.deformation_grid;
    if (!grid || !grid.x_mm || !grid.x_mm.length) throw new Error("the result holds no deformation grid");
    drawDeformation(svg, grid);
    $("deformation-note").textContent = `Flight ${d.flights[0]}; largest deformation ${fmt(maxDeformation(grid), 1)} µm.`;
  } catch (err) {
    $("deformation-note").textContent = `No deformation plot: ${err.message}`;
  }
}

function maxDeformation(grid) {
  let m = 0;
  grid.dx_um.forEach((row, i) => row.forEach((dx, j) => { m = Math.max(m, Math.hypot(dx, grid.dy_um[i][j])); }));
  return m;
}

function drawDeformation(svg, grid) {
  const size = 520;
  svg.setAttribute("viewBox", `0 0 ${size} ${size}`);
  const xs = grid.x_mm, ys = grid.y_mm;
  const xmin = Math.min(...xs), xmax = Math.max(...xs), ymin = Math.min(...ys), ymax = Math.max(...ys);
  const span = Math.max(xmax - xmin, ymax - ymin) || 1;
  const inner = size - 80;
  const X = (x) => 40 + ((x - xmin) / span) * inner;
  const Y = (y) => size - 40 - ((y - ymin) / span) * inner;
  const cell = inner / Math.max(xs.length - 1, 1);
  const maxUm = maxDeformation(grid) || 1;
  // The largest vector spans 80 % of a grid cell.
  const scale = (0.8 * cell) / maxUm;
  let nodes = "", vectors = "";
  let count = 0;
  ys.forEach((y, i) => xs.forEach((x, j) => {
    const px = X(x), py = Y(y);
    const dx = grid.dx_um[i][j] * scale, dy = grid.dy_um[i][j] * scale;
    nodes += dot(px, py);
    const ex = px + dx, ey = py - dy;
    vectors += `M${px.toFixed(1)},${py.toFixed(1)}L${ex.toFixed(1)},${ey.toFixed(1)}`;
    // Arrow head.
    const len = Math.hypot(dx, dy);
    if (len > 3) {
      const ux = dx / len, uy = -dy / len, h = Math.min(6, len * 0.4);
      vectors += `M${(ex - h * ux + h * 0.5 * uy).toFixed(1)},${(ey - h * uy - h * 0.5 * ux).toFixed(1)}L${ex.toFixed(1)},${ey.toFixed(1)}L${(ex - h * ux - h * 0.5 * uy).toFixed(1)},${(ey - h * uy + h * 0.5 * ux).toFixed(1)}`;
    }
    count++;
  }));
  svg.appendChild(svgEl("rect", { x: X(xmin), y: Y(ymax), width: X(xmax) - X(xmin), height: Y(ymin) - Y(ymax), class: "grid" }));
  svg.appendChild(svgEl("path", { class: "grid-node", d: nodes }));
  svg.appendChild(svgEl("path", { class: "vector", d: vectors }));
  svg.appendChild(svgEl("text", { x: X(xmin), y: size - 14, class: "axis-label" }, `x ${xmin}…${xmax} mm`));
  svg.appendChild(svgEl("text", { x: 8, y: Y(ymax) - 8, class: "axis-label" }, `y ${ymin}…${ymax} mm`));
  svg.dataset.points = String(count);
  $("deformation-scale").textContent = `(vectors: 1 grid cell ≙ ${fmt(1.25 * maxUm, 1)} µm)`;
}

// ---------------------------------------------------------------------------------------------
// Views and routing

async function showInstallations() {
  $("view-installation").hidden = true;
  $("view-compare").hidden = true;
  $("view-installations").hidden = false;
  status("Loading installations…");
  const list = await api.overview();
  const ul = $("installations");
  ul.replaceChildren();
  const picked = [];
  const link = $("compare-link");
  link.hidden = true;
  for (const item of list) {
    const li = el("li");
    const a = el("a", { href: `#/installation/${encodeURIComponent(item.installation)}` });
    a.appendChild(el("div", { class: "id" }, item.installation));
    a.appendChild(el("div", { class: "description" }, item.description || ""));
    if (item.days !== undefined) {
      const age = item.recommendation_age_days;
      a.appendChild(el("div", { class: "status" },
        `last day ${item.last_day || "–"} · 30 days: ${item.accepted_30d} accepted, ${item.flagged_30d} flagged · ` +
        `recommendation ${age === undefined ? "none" : `${age} days old`}`));
      const alerts = el("div", { class: item.open_alerts ? "alerts" : "status" },
        item.open_alerts ? `${item.open_alerts} open alert${item.open_alerts === 1 ? "" : "s"} (flagged, not reviewed)` : "no open alerts");
      a.appendChild(alerts);
    }
    li.appendChild(a);
    const box = el("input", { type: "checkbox", "data-installation": item.installation });
    box.addEventListener("change", () => {
      const i = picked.indexOf(item.installation);
      if (box.checked && i < 0) picked.push(item.installation);
      if (!box.checked && i >= 0) picked.splice(i, 1);
      link.hidden = picked.length !== 2;
      if (picked.length === 2) link.href = `#/compare/${encodeURIComponent(picked[0])}/${encodeURIComponent(picked[1])}`;
    });
    const label = el("label");
    label.appendChild(box);
    label.appendChild(document.createTextNode(" compare"));
    li.appendChild(label);
    ul.appendChild(li);
  }
  ul.dataset.count = String(list.length);
  status(`${list.length} installation${list.length === 1 ? "" : "s"}`);
}

async function showCompare(a, b) {
  $("view-installations").hidden = true;
  $("view-installation").hidden = true;
  $("view-compare").hidden = false;
  $("compare-title").textContent = `${a} and ${b}`;
  status("Loading both reports…");
  const [ra, rb] = await Promise.all([api.stability(a), api.stability(b)]);
  // A common unit: the one chosen, else the first installation's.
  const unit = state.unit || ra.angle_unit;
  const reports = [convertReport(ra, unit), convertReport(rb, unit)];
  state.report = reports[0];
  document.querySelectorAll(".unit").forEach((u) => { u.textContent = unit; });
  const allDays = [...reports[0].days, ...reports[1].days].map((d) => d.day).sort();
  ANGLES.forEach((angle) => {
    const svg = $(`compare-${angle}`);
    let lo = Infinity, hi = -Infinity;
    reports.forEach((r) => r.days.forEach((d) => { lo = Math.min(lo, d.boresight[angle].value); hi = Math.max(hi, d.boresight[angle].value); }));
    const chart = timeChart(svg, allDays, [lo, hi], UNIT_DIGITS[unit] ?? 4, `Δ${ANGLE_SYMBOLS[angle]} [${unit}]`);
    let count = 0;
    reports.forEach((r, k) => {
      let line = "", dots = "", hollow = "";
      r.days.forEach((d, j) => {
        const px = chart.X(dayMs(d.day)), py = chart.Y(d.boresight[angle].value);
        const x = px.toFixed(1), y = py.toFixed(1);
        line += `${j ? "L" : "M"}${x},${y}`;
        if (d.excluded) hollow += `M${(px - 3).toFixed(1)},${y}a3,3 0 1,0 6,0a3,3 0 1,0 -6,0`;
        else dots += `M${x},${y}h0`;
        count++;
      });
      chart.plot(`line s${k}`, line);
      chart.plot(`dots s${k}`, dots);
      chart.plot(`hollow s${k}`, hollow);
    });
    svg.dataset.points = String(count);
  });
  const legend = $("compare-legend");
  legend.replaceChildren();
  [a, b].forEach((name, k) => legend.appendChild(el("span", { class: `c${k}` }, `■ ${name}`)));
  status(`${reports[0].days.length} and ${reports[1].days.length} days`);
  document.body.dataset.ready = "true";
}

async function showInstallation(id) {
  $("view-installations").hidden = true;
  $("view-compare").hidden = true;
  $("view-installation").hidden = false;
  $("day-detail").hidden = true;
  $("installation-title").textContent = id;
  status("Loading the stability report…");
  const started = performance.now();
  const raw = await api.stability(id);
  if (!raw) throw new Error(`no report for ${id}`);
  state.raw = raw;
  state.report = convertReport(raw, state.unit);
  const report = state.report;
  state.installation = id;
  state.selected = null;
  // The link's page on the first view, the newest page after.
  state.page = linkPage;
  linkPage = 0;
  $("band-definition").textContent =
    `rolling mean ± 1 sample STD of the accepted days in the trailing ${raw.window_days} days (per segment)`;
  render();
  const flagged = report.days.filter((d) => d.flags.length).length;
  status(`${report.days.length} days, ${flagged} flagged, ${report.summary.accepted.n} accepted — ${Math.round(performance.now() - started)} ms`);
  document.body.dataset.ready = "true";
}

function render() {
  const report = state.report;
  if (!report) return;
  document.querySelectorAll(".unit").forEach((u) => { u.textContent = report.angle_unit; });
  drawSummary(report);
  drawBoresight(report);
  drawEo(report);
  drawDg(report);
  drawTable(report);
}

async function route() {
  document.body.dataset.ready = "false";
  // `#/installation/ID`, or a link `?installation=ID` (bookmarks, the headless test).
  const compare = location.hash.match(/^#\/compare\/([^/]+)\/([^/]+)$/);
  const match = location.hash.match(/^#\/installation\/(.+)$/)
    || (!location.hash && new URLSearchParams(location.search).has("installation")
      ? [null, encodeURIComponent(new URLSearchParams(location.search).get("installation"))] : null);
  try {
    if (compare) await showCompare(decodeURIComponent(compare[1]), decodeURIComponent(compare[2]));
    else if (match) await showInstallation(decodeURIComponent(match[1]));
    else { await showInstallations(); document.body.dataset.ready = "true"; }
  } catch (err) {
    status(err.message, true);
    document.body.dataset.ready = "error";
  }
}

$("page-newer").addEventListener("click", () => { state.page--; if (state.report) drawTable(state.report); });
$("page-older").addEventListener("click", () => { state.page++; if (state.report) drawTable(state.report); });
const setZoom = () => {
  state.zoom = [$("zoom-from").value || null, $("zoom-to").value || null];
  render();
};
$("zoom-from").addEventListener("change", setZoom);
$("zoom-to").addEventListener("change", setZoom);
$("zoom-from").value = state.zoom[0] || "";
$("zoom-to").value = state.zoom[1] || "";
$("zoom-reset").addEventListener("click", () => { $("zoom-from").value = ""; $("zoom-to").value = ""; setZoom(); });
$("unit-select").value = state.unit;
$("unit-select").addEventListener("change", () => {
  state.unit = $("unit-select").value;
  localStorage.setItem("dgcal.unit", state.unit);
  if (state.raw && !$("view-installation").hidden) { state.report = convertReport(state.raw, state.unit); render(); }
  else route();
});
let resizeTimer = null;
window.addEventListener("resize", () => { clearTimeout(resizeTimer); resizeTimer = setTimeout(render, 150); });
window.addEventListener("hashchange", route);
route();

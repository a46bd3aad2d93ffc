// The read-only plant page: every cell's state, each tool's checks, drift chart and
// forecast, from `tcpcal plant`'s /api/plant (the statistics are computed there, by
// tcpcal_calib::drift; this file only draws them).

const SVG = "http://www.w3.org/2000/svg";
const DAY_US = 86400e6;
const AXES = ["X", "Y", "Z"];
const token = new URLSearchParams(location.hash.slice(1)).get("token");
const state = { data: null, axis: new Map() };

const $ = (id) => document.getElementById(id);
const el = (tag, attrs = {}, ...kids) => {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v;
    else e.setAttribute(k, v);
  }
  for (const k of kids) e.append(k);
  return e;
};
const svg = (tag, attrs = {}) => {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  return e;
};

/** "2026-12-24 06:10" in UTC: the time axis and the tables speak dates, not seconds. */
function when(t_us) {
  const d = new Date(t_us / 1000);
  return d.toISOString().slice(0, 16).replace("T", " ");
}
const day = (t_us) => new Date(t_us / 1000).toISOString().slice(0, 10);
const mm = (v) => (v == null ? "" : v.toFixed(3));

function dueText(d) {
  switch (d.reason) {
    case "not_checked": return "written, not checked since";
    case "last_check_failed": return "last check failed";
    case "overdue": return `last check ${Math.floor(d.days)} days ago`;
    case "drifts_out": return `drifts out of tolerance in ${Math.max(1, Math.round(d.days))} days`;
    case "out_of_control": return "breaks a control rule";
    default: return d.reason;
  }
}

function toolName(cell, n) {
  const t = state.data.tools.find((t) => t.cell === cell && t.tool.n === n);
  return t ? `T${n} ${t.tool.name}` : `T${n}`;
}

function verdict(outcome) {
  return el("span", { class: `badge ${outcome === "passed" ? "passed" : outcome === "failed" ? "failed" : ""}` }, outcome);
}

function renderCells(cells) {
  const body = $("cells").tBodies[0];
  body.replaceChildren();
  for (const c of cells) {
    const last = c.last_record
      ? el("span", {}, `${when(c.last_record.t_us)} ${c.last_record.kind} `, verdict(c.last_record.outcome))
      : el("span", { class: "muted" }, "none");
    const check = c.last_check
      ? el("span", {}, `${when(c.last_check.t_us)} ${toolName(c.name, c.last_check.n)} `, verdict(c.last_check.outcome))
      : el("span", { class: "muted" }, "never");
    const due = el("span", {});
    for (const n of c.tools_due) due.append(el("span", { class: "badge due" }, toolName(c.name, n)));
    if (!c.tools_due.length) due.append(el("span", { class: "muted" }, "none"));
    body.append(el("tr", { "data-cell": c.name },
      el("td", {}, c.name), el("td", {}, c.robot_model), el("td", {}, last), el("td", { class: "last-check" }, check),
      el("td", { class: "tools-due" }, due), el("td", {}, when(c.last_seen_us))));
  }
}

/** The drift chart of `axis` (0..2) of tool view `t`: dates on x, deviation mm on y. */
function chart(t, axis) {
  const W = 860, H = 250, L = 56, R = 16, T = 14, B = 34;
  const g = svg("svg", { viewBox: `0 0 ${W} ${H}`, class: "chart", role: "img", "aria-label": `${AXES[axis]} deviation of the checks over time` });
  const pts = t.checks;
  if (!pts.length) {
    g.setAttribute("viewBox", `0 0 ${W} 40`);
    const s = svg("text", { x: L, y: 24 });
    s.textContent = "no checks since the TCP was written";
    g.append(s);
    return g;
  }
  const a = t.axes[axis];
  const tol = t.tool.tolerance_mm;
  let t0 = pts[0].t_us, t1 = pts[pts.length - 1].t_us;
  const span = Math.max(t1 - t0, DAY_US);
  const leaves = t.forecast.axis === axis || t.forecast.axis != null ? t.leaves_tolerance_us : null;
  t1 = Math.max(t1, Math.min(leaves ?? t1, t1 + 2 * span), state.data.generated_us) + span * 0.04;
  t0 -= span * 0.04;
  const vals = pts.map((p) => p.deviation_mm[axis]);
  let lo = Math.min(-tol * 1.25, ...vals), hi = Math.max(tol * 1.25, ...vals);
  if (a.limits) { lo = Math.min(lo, a.limits.lower); hi = Math.max(hi, a.limits.upper); }
  const x = (u) => L + ((u - t0) / (t1 - t0)) * (W - L - R);
  const y = (v) => T + ((hi - v) / (hi - lo)) * (H - T - B);
  // The tolerance band around the reference (the stored TCP: deviation 0).
  g.append(svg("rect", { x: L, y: y(tol), width: W - L - R, height: y(-tol) - y(tol), fill: "#e3f4e6", class: "tolerance-band" }));
  g.append(svg("line", { x1: L, x2: W - R, y1: y(0), y2: y(0), stroke: "#2e7d32", "stroke-width": 1 }));
  const label = (text, yy, cls, color) => {
    const s = svg("text", { x: W - R - 4, y: yy - 3, "text-anchor": "end", class: cls, fill: color });
    s.textContent = text;
    g.append(s);
  };
  label(`tolerance +${tol.toFixed(3)} mm`, y(tol), "tol-label", "#2e7d32");
  label(`-${tol.toFixed(3)} mm`, y(-tol) + 13, "tol-label", "#2e7d32");
  // Control limits of the individuals chart.
  if (a.limits) {
    // Limits closer than a label's height share the mean's label.
    const apart = y(a.limits.lower) - y(a.limits.upper) > 24;
    for (const [v, name] of [[a.limits.upper, "UCL"], [a.limits.mean, "mean"], [a.limits.lower, "LCL"]]) {
      g.append(svg("line", { x1: L, x2: W - R, y1: y(v), y2: y(v), stroke: "#5c6bc0", "stroke-dasharray": name === "mean" ? "2 3" : "6 4", class: `limit limit-${name.toLowerCase()}` }));
      if (!apart && name !== "mean") continue;
      const s = svg("text", { x: L + 4, y: y(v) - 3, fill: "#3949ab" });
      s.textContent = apart ? `${name} ${v.toFixed(3)}` : `mean ${v.toFixed(3)} ± 3σ ${(3 * a.limits.sigma).toFixed(3)}`;
      g.append(s);
    }
  }
  // Axes: value ticks and date ticks.
  g.append(svg("line", { x1: L, x2: L, y1: T, y2: H - B, stroke: "#8a94a3" }));
  g.append(svg("line", { x1: L, x2: W - R, y1: H - B, y2: H - B, stroke: "#8a94a3" }));
  for (let i = 0; i <= 4; i++) {
    const v = lo + ((hi - lo) * i) / 4;
    const s = svg("text", { x: L - 6, y: y(v) + 4, "text-anchor": "end" });
    s.textContent = v.toFixed(2);
    g.append(s);
  }
  const yl = svg("text", { x: 12, y: T + (H - T - B) / 2, transform: `rotate(-90 12 ${T + (H - T - B) / 2})`, "text-anchor": "middle" });
  yl.textContent = `${AXES[axis]} deviation, mm`;
  g.append(yl);
  const ticks = 6;
  for (let i = 0; i <= ticks; i++) {
    const u = t0 + ((t1 - t0) * i) / ticks;
    const anchor = i === 0 ? "start" : i === ticks ? "end" : "middle";
    const s = svg("text", { x: x(u), y: H - B + 16, "text-anchor": anchor, class: "date-tick" });
    s.textContent = t1 - t0 < 2 * DAY_US ? when(u).slice(5) : day(u);
    g.append(s);
    g.append(svg("line", { x1: x(u), x2: x(u), y1: H - B, y2: H - B + 4, stroke: "#8a94a3" }));
  }
  // The trend, extended to the day it leaves the tolerance.
  if (a.trend && a.trend.significant) {
    const ta = pts[0].t_us, tb = Math.min(t1, Math.max(pts[pts.length - 1].t_us, leaves ?? 0));
    const f = (u) => a.trend.intercept + a.trend.slope_per_day * (u / DAY_US);
    g.append(svg("line", { x1: x(ta), y1: y(f(ta)), x2: x(tb), y2: y(f(tb)), stroke: "#d84315", "stroke-width": 1.5, "stroke-dasharray": "5 3", class: "trend" }));
  }
  if (leaves != null && leaves <= t1) {
    g.append(svg("line", { x1: x(leaves), x2: x(leaves), y1: T, y2: H - B, stroke: "#d84315", class: "leaves-marker" }));
    const s = svg("text", { x: x(leaves) - 4, y: H - B - 22, "text-anchor": "end", fill: "#d84315" });
    s.textContent = `leaves tolerance ${day(leaves)}`;
    g.append(s);
  }
  // The checks: failed ones as red crosses, rule breaks ringed.
  const broken = new Set(a.breaks.map((b) => b.index));
  pts.forEach((p, i) => {
    const cx = x(p.t_us), cy = y(p.deviation_mm[axis]);
    if (broken.has(i)) g.append(svg("circle", { cx, cy, r: 7, fill: "none", stroke: "#ef6c00", "stroke-width": 2, class: "rule-break" }));
    if (p.passed) {
      g.append(svg("circle", { cx, cy, r: 3.5, fill: "#1e4f91", class: "check passed" }));
    } else {
      const d = 4.5;
      g.append(svg("path", { d: `M${cx - d},${cy - d}L${cx + d},${cy + d}M${cx - d},${cy + d}L${cx + d},${cy - d}`, stroke: "#b00020", "stroke-width": 2.5, class: "check failed" }));
    }
  });
  return g;
}

function toolHistory(t) {
  const rows = state.data.records.filter((r) => r.cell === t.cell && r.record.n === t.tool.n);
  const table = el("table", { class: "history" },
    el("thead", {}, el("tr", {}, ...["When (UTC)", "Kind", "Outcome", "X", "Y", "Z", "Deviation mm"].map((h) => el("th", {}, h)))));
  const body = el("tbody");
  for (const r of rows.slice().reverse()) {
    const f = r.record.frame;
    const dev = r.record.kind === "check" ? mm(r.record.residual_mm) : "";
    body.append(el("tr", {}, el("td", {}, when(r.record.t_us)), el("td", {}, r.record.kind), el("td", {}, verdict(r.record.outcome)),
      el("td", {}, f ? mm(f.x) : ""), el("td", {}, f ? mm(f.y) : ""), el("td", {}, f ? mm(f.z) : ""), el("td", {}, dev)));
  }
  table.append(body);
  return el("details", {}, el("summary", {}, `history (${rows.length} records)`), table);
}

function renderTool(t) {
  const key = `${t.cell}/${t.tool.n}`;
  const axis = state.axis.get(key) ?? t.forecast.axis ?? 2;
  const card = el("article", { class: `tool${t.due.length ? " attention" : ""}`, "data-tool": key });
  const title = el("h3", {}, `${t.cell} · T${t.tool.n} ${t.tool.name}`);
  const last = t.checks[t.checks.length - 1];
  if (last) title.append(" ", el("span", { class: `badge ${last.passed ? "passed" : "failed"}` }, last.passed ? "last check passed" : "last check FAILED"));
  if (t.out_of_control) title.append(" ", el("span", { class: "badge ooc" }, "out of control"));
  for (const d of t.due) if (d.reason !== "out_of_control" && d.reason !== "last_check_failed") title.append(" ", el("span", { class: "badge due" }, dueText(d)));
  card.append(title);
  const drifting = t.forecast.axis != null;
  const fc = el("p", { class: `forecast${drifting ? " drifting" : ""}` }, t.forecast_text);
  if (t.leaves_tolerance_us != null && drifting) fc.append(el("span", { class: "leaves" }, ` (${day(t.leaves_tolerance_us)})`));
  card.append(el("p", { class: "muted" }, `tip ${t.tool.tip || "-"}, tolerance ${t.tool.tolerance_mm.toFixed(3)} mm, ${t.checks.length} checks since the TCP was written`));
  card.append(fc);
  const pick = el("div", { class: "axis-pick" }, "axis: ");
  AXES.forEach((name, i) => {
    const id = `ax-${key}-${i}`.replace(/[^a-zA-Z0-9-]/g, "_");
    const r = el("input", { type: "radio", name: `ax-${key}`, id, value: String(i) });
    r.checked = i === axis;
    r.addEventListener("change", () => { state.axis.set(key, i); render(); });
    pick.append(r, el("label", { for: id }, ` ${name} `));
  });
  card.append(pick, chart(t, axis), toolHistory(t));
  return card;
}

function filtered() {
  const cell = $("f-cell").value;
  const q = $("f-tool").value.trim().toLowerCase();
  const attention = $("f-attention").checked;
  const tools = state.data.tools.filter((t) =>
    (!cell || t.cell === cell) &&
    (!q || t.tool.name.toLowerCase().includes(q) || `t${t.tool.n}` === q || String(t.tool.n) === q) &&
    (!attention || t.due.length > 0));
  const cells = state.data.cells.filter((c) => !cell || c.name === cell);
  return { tools, cells };
}

function render() {
  if (!state.data) return;
  const { tools, cells } = filtered();
  renderCells(cells);
  $("tools").replaceChildren(...tools.map(renderTool));
  if (!tools.length) $("tools").append(el("p", { class: "muted" }, "no tool matches the filters"));
}

function csv() {
  const { tools } = filtered();
  const keep = new Set(tools.map((t) => `${t.cell}/${t.tool.n}`));
  const q = (s) => `"${String(s ?? "").replace(/"/g, '""')}"`;
  const lines = [["cell", "uid", "time_utc", "kind", "outcome", "tool", "x", "y", "z", "a", "b", "c", "dev_x", "dev_y", "dev_z", "tolerance_mm", "bound95_mm", "residual_mm"].join(",")];
  for (const r of state.data.records) {
    const rec = r.record;
    if (rec.n == null || !keep.has(`${r.cell}/${rec.n}`)) continue;
    const f = rec.frame || {};
    const dev = rec.detail && rec.detail.deviation_mm ? rec.detail.deviation_mm : ["", "", ""];
    lines.push([q(r.cell), r.uid, new Date(rec.t_us / 1000).toISOString(), rec.kind, rec.outcome, rec.n,
      f.x ?? "", f.y ?? "", f.z ?? "", f.a ?? "", f.b ?? "", f.c ?? "", ...dev, rec.detail?.tolerance_mm ?? "", rec.bound95_mm ?? "", rec.residual_mm ?? ""].join(","));
  }
  const a = el("a", { href: URL.createObjectURL(new Blob([lines.join("\n") + "\n"], { type: "text/csv" })), download: "tcpcal-plant.csv" });
  document.body.append(a);
  a.click();
  a.remove();
}

async function load() {
  try {
    const res = await fetch("/api/plant", { headers: token ? { Authorization: `Bearer ${token}` } : {} });
    const body = await res.json();
    if (!res.ok) throw new Error(body.error || res.statusText);
    state.data = body;
    const sel = $("f-cell");
    const chosen = sel.value;
    sel.replaceChildren(el("option", { value: "" }, "all cells"), ...body.cells.map((c) => el("option", { value: c.name }, c.name)));
    sel.value = chosen;
    $("status").className = "";
    $("status").textContent = `${body.cells.length} cells, ${body.tools.length} tools, ${body.records.length} records · updated ${when(body.generated_us)} UTC`;
    render();
  } catch (e) {
    $("status").className = "error";
    $("status").textContent = `cannot read the plant database: ${e.message}`;
  }
}

for (const id of ["f-cell", "f-tool", "f-attention"]) $(id).addEventListener("input", render);
$("csv").addEventListener("click", csv);
load();
setInterval(load, 10000);

// The joints against their limits along the path: per joint q, q̇ and τ over time with the robot
// document's limits (position `limits`, ±`velocity`, ±`effort`, where it has them) as dashed lines where
// they are near the data and named at the edge where they are not (limitsShown), the
// mechanical power Σ_j τ_j·q̇_j, a cursor at the 3D view's time on each, and the values at the pointer.

import { h, num } from "./dom.js";
import { colour, frame, series, svg } from "./chart.js";

const LIMIT = "#c81e1e";

/**
 * The smallest span a joint chart shows: a thousandth of its largest limit. A joint that moves less
 * than that (a wrist the path leaves still, whose q̇ is rounding residue of 1e-12 and below) is drawn
 * flat rather than its noise blown up to the chart's height; without limits, the data alone.
 */
export function leastSpan(limits) {
  return limits.length ? 1e-3 * Math.max(...limits.map(Math.abs)) : 0;
}

/**
 * Which limits a chart draws as lines: those within the data's range widened by its own span (at least
 * `least`) on each side. Drawn there, a limit still leaves the curve about a third of the chart's height or more; one
 * further off would squash the curve towards a line (a UR joint's ±2π against a few tenths of a
 * radian), so it is named at the chart's edge instead.
 */
export function limitsShown(values, limits, least = leastSpan(limits)) {
  const finite = values.filter(Number.isFinite);
  const lo = finite.length ? Math.min(...finite) : 0;
  const hi = finite.length ? Math.max(...finite) : 0;
  const span = Math.max(hi - lo, least);
  const near = (l) => l >= lo - span && l <= hi + span;
  // The range the chart shows without its limits: the data's, at least `least` about its middle.
  const mid = (lo + hi) / 2;
  const range = hi - lo >= least ? [lo, hi] : [mid - least / 2, mid + least / 2];
  return { drawn: limits.filter(near), off: limits.filter((l) => !near(l)), range };
}

/** One small chart of `values` (per sample) over `times`, with horizontal `limits` lines where near. */
function small({ times, values, limits, unit = "", title, yLabel, stroke, id, width, aspect = 0.6 }) {
  const { drawn, off, range } = limitsShown(values, limits);
  const f = frame({ width, height: Math.round(width * aspect), xs: times, ys: [...values, ...range, ...drawn], xLabel: "t (s)", yLabel, title });
  for (const l of drawn) {
    const line = svg("line", { x1: f.x(times[0]), x2: f.x(times[times.length - 1]), y1: f.y(l), y2: f.y(l), stroke: LIMIT, "stroke-width": 1.5, "stroke-dasharray": "6 4", class: "limit", "data-limit": String(l) });
    f.plot.append(line);
  }
  // A limit off the chart is still stated, at the edge it lies beyond (±L once, at the bottom, where a
  // symmetric pair lies beyond both: the pointer's readout takes the top right).
  const u = unit ? ` ${unit}` : "";
  const mid = (f.bounds.y0 + f.bounds.y1) / 2;
  const above = off.filter((l) => l > mid);
  const below = off.filter((l) => l <= mid);
  const label = (text, top, k, ls) => {
    const y = top ? f.y(f.bounds.y1) + 12 + 12 * k : f.y(f.bounds.y0) - 5 - 12 * k;
    const t = svg("text", { class: "limit-off", "data-limit": ls.join(","), x: f.x(f.bounds.x0) + 4, y, "font-size": 10, "font-family": "sans-serif", fill: LIMIT, stroke: "#ffffff", "stroke-width": 3, "paint-order": "stroke" });
    t.textContent = text;
    f.plot.append(t);
  };
  if (above.length === 1 && below.length === 1 && Math.abs(above[0] + below[0]) <= 1e-9 * above[0]) {
    label(`limits ±${num(above[0], 3)}${u}, off the chart`, false, 0, [below[0], above[0]]);
  } else {
    above.forEach((l, k) => label(`limit ${num(l, 3)}${u}, off the chart ↑`, true, k, [l]));
    below.forEach((l, k) => label(`limit ${num(l, 3)}${u}, off the chart ↓`, false, k, [l]));
  }
  series(f, times.map((t, i) => [t, values[i]]), { stroke, dots: false });
  const cursor = svg("line", { class: "cursor", y1: f.y(f.bounds.y0), y2: f.y(f.bounds.y1), x1: f.x(times[0]), x2: f.x(times[0]), stroke: "#222", "stroke-width": 1 });
  const dot = svg("circle", { class: "hover-dot", r: 3.5, fill: stroke, cx: -10, cy: -10 });
  const readout = svg("text", { class: "readout", x: f.width - 14, y: 44, "text-anchor": "end", "font-size": 11, "font-family": "sans-serif", fill: "#222" });
  f.plot.append(cursor, dot);
  f.root.append(readout);
  f.root.id = id;
  const mark = (t) => {
    const x = f.x(t);
    cursor.setAttribute("x1", x);
    cursor.setAttribute("x2", x);
    f.root.dataset.t = String(t);
  };
  // The value at the sample nearest the pointer.
  const hover = (e) => {
    const box = f.root.getBoundingClientRect();
    const x = ((e.clientX - box.left) / box.width) * f.width;
    let best = 0;
    times.forEach((t, i) => {
      if (Math.abs(f.x(t) - x) < Math.abs(f.x(times[best]) - x)) best = i;
    });
    dot.setAttribute("cx", f.x(times[best]));
    dot.setAttribute("cy", f.y(values[best]));
    readout.textContent = `t ${num(times[best], 3)} s: ${num(values[best], 4)}`;
    f.root.dataset.hover = String(best);
  };
  f.root.addEventListener("pointermove", hover);
  f.root.addEventListener("pointerleave", () => {
    dot.setAttribute("cx", -10);
    readout.textContent = "";
  });
  return { root: f.root, mark };
}

/**
 * `robot`: the robot document (its joints' limits); `samples`: per sample {t, q, qd, tau} (a result's
 * trajectory or an evaluation report's samples). Returns the node and `mark(t)`, which moves every
 * chart's cursor to time t.
 */
export function jointCharts({ robot, samples, id = "joints" }) {
  const times = samples.map((s) => s.t);
  const n = robot.joints.length;
  const width = Math.round(Math.max(300, Math.min(360, window.innerWidth - 48)));
  const charts = [];
  const peak = (values, lim) => {
    if (!lim) return "";
    let at = 0;
    values.forEach((v, i) => {
      if (Math.abs(v) > Math.abs(values[at])) at = i;
    });
    return `, peak ${Math.round((100 * Math.abs(values[at])) / lim)} % at ${num(times[at], 3)} s`;
  };
  const rows = [
    ["q", "Joint positions q", (j) => (j.limits ? [j.limits[0], j.limits[1]] : []), (s, i) => s.q[i], (j) => (j.type === "prismatic" ? "m" : "rad"), () => ""],
    ["qd", "Joint velocities q̇", (j) => (j.velocity ? [-j.velocity, j.velocity] : []), (s, i) => s.qd[i], (j) => (j.type === "prismatic" ? "m/s" : "rad/s"), (j, v) => peak(v, j.velocity)],
    ["tau", "Joint torques τ", (j) => (j.effort ? [-j.effort, j.effort] : []), (s, i) => s.tau[i], (j) => (j.type === "prismatic" ? "N" : "N·m"), (j, v) => peak(v, j.effort)],
  ];
  const sections = rows.map(([key, heading, limits, value, unit, note]) =>
    h(
      "div",
      { class: "joint-row" },
      h("h3", {}, heading),
      h(
        "div",
        { class: "joint-charts" },
        robot.joints.map((j, i) => {
          const values = samples.map((s) => value(s, i));
          const c = small({ times, values, limits: limits(j), unit: unit(j), title: `${key === "q" ? "q" : key === "qd" ? "q̇" : "τ"}${i + 1}${j.name ? ` ${j.name}` : ""}${note(j, values)}`, yLabel: unit(j), stroke: colour(i, n), id: `${id}-${key}-${i + 1}`, width });
          charts.push(c);
          return c.root;
        }),
      ),
    ),
  );
  // Σ_j τ_j·q̇_j: the mechanical power whose square f2 integrates (Eq. 4).
  const power = samples.map((s) => s.tau.reduce((sum, t, k) => sum + t * s.qd[k], 0));
  const p = small({ times, values: power, limits: [], title: "mechanical power Σ τ·q̇", yLabel: "W", stroke: "#1f5f8b", id: `${id}-power`, width: Math.round(Math.max(320, Math.min(640, window.innerWidth - 48))), aspect: 0.4 });
  charts.push(p);
  const node = h("div", { class: "card joints", id }, h("h2", {}, "The joints against their limits"), h("p", { class: "muted" }, "Dashed red: the robot's limits near the data; a limit further off is named at the chart's edge. The black line follows the 3D view's time; point at a chart for its values."), p.root, sections);
  return { node, mark: (t) => charts.forEach((c) => c.mark(t)) };
}

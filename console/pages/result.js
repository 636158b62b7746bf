// A succeeded job's result: the per-k table, the Pareto picture of the k sweep, f4 along the cycles, the
// task path before and after placement (top and side views, with the robot base), the equivalent base
// pose, and downloads.

import { api } from "../api.js";
import { download, h, num, placementText } from "../dom.js";
import { colour, frame, legend, series, svg, svgBlob } from "../chart.js";

const STOPPED = {
  patience: "no improvement for `patience` cycles",
  no_tunnel_point: "no tunnel point found",
  cycle_cap: "cycle cap",
  evaluation_cap: "evaluation cap",
};

function perKTable(r) {
  const chosen = r.best.k_index;
  return h(
    "div",
    { class: "table-wrap" },
    h(
      "table",
      { id: "per-k" },
      h(
        "thead",
        {},
        h("tr", {}, ["k", "f1", "f2", "f3", "f4", "placement (β, δx, δy, δz)", "cycles", "evaluations", "stopped"].map((c, i) => h("th", { class: i && i < 5 ? "num" : null }, c))),
      ),
      h(
        "tbody",
        {},
        r.per_k.map((o) =>
          h(
            "tr",
            { class: o.k_index === chosen ? "chosen" : null, "data-k": String(o.k) },
            h("td", {}, String(o.k), o.k_index === chosen ? " ← best" : ""),
            ...[o.f1, o.f2, o.f3, o.f4].map((v) => h("td", { class: "num" }, num(v))),
            h("td", {}, `(${o.placement.map((v) => num(v, 3)).join(", ")})`),
            h("td", { class: "num" }, String(o.cycles)),
            h("td", { class: "num" }, String(o.evaluations)),
            h("td", {}, STOPPED[o.stopped] || o.stopped || ""),
          ),
        ),
      ),
    ),
  );
}

/** f1 against f2 over the k sweep (more manipulability is better, less power too); the chosen k ringed. */
function paretoChart(r) {
  const f = frame({
    xs: r.per_k.map((o) => o.f2),
    ys: r.per_k.map((o) => o.f1),
    xLabel: "mechanical power f2",
    yLabel: "minimal manipulability f1",
    title: "The k sweep: f1 against f2",
  });
  series(f, r.per_k.map((o) => [o.f2, o.f1]), { stroke: "#9aa5b1", dots: false });
  r.per_k.forEach((o, i) => {
    const chosen = o.k_index === r.best.k_index;
    f.plot.append(svg("circle", { cx: f.x(o.f2), cy: f.y(o.f1), r: chosen ? 7 : 4, fill: chosen ? "none" : colour(i, r.per_k.length), stroke: chosen ? "#b3261e" : "none", "stroke-width": 2.5, "data-k": String(o.k) }));
    if (chosen) f.plot.append(svg("circle", { cx: f.x(o.f2), cy: f.y(o.f1), r: 3, fill: "#b3261e" }));
    const t = svg("text", { x: f.x(o.f2) + 8, y: f.y(o.f1) - 6, "font-size": 10, fill: chosen ? "#b3261e" : "#444", "font-family": "sans-serif" });
    t.textContent = chosen ? `k = ${o.k} (chosen: lowest f4)` : `k = ${o.k}`;
    f.plot.append(t);
  });
  f.root.id = "pareto-chart";
  return f.root;
}

/** f4 of each k's best placement after every cycle (the paper's Figures 3, 9, 14). */
function historyChart(r) {
  const all = r.per_k.map((o) => [[0, 2], ...o.history.map((c) => [c.cycle, c.f4])]);
  const f = frame({
    xs: all.flatMap((p) => p.map((q) => q[0])).concat([1]),
    ys: all.flatMap((p) => p.map((q) => q[1])),
    xLabel: "tunneling cycle",
    yLabel: "f4",
    title: "f4 along the tunneling cycles",
    legendWidth: 70,
  });
  all.forEach((p, i) => series(f, p, { stroke: colour(i, all.length), label: `k = ${r.per_k[i].k}` }));
  legend(f, r.per_k.map((o, i) => [`k = ${o.k}`, colour(i, all.length)]));
  f.root.id = "history-chart";
  return f.root;
}

/** The task path before and after placement in one view (axes `a`, `b` of the target points), with the base. */
function pathChart(before, after, a, b, title, id) {
  const names = ["x", "y", "z"];
  const pts = (rep) => rep.samples.map((s) => [s.target[a], s.target[b]]);
  const [p0, p1] = [pts(before), pts(after)];
  const f = frame({
    xs: [0, ...p0.map((p) => p[0]), ...p1.map((p) => p[0])],
    ys: [0, ...p0.map((p) => p[1]), ...p1.map((p) => p[1])],
    xLabel: `${names[a]} (m)`,
    yLabel: `${names[b]} (m)`,
    title,
    equal: true,
    legendWidth: 70,
  });
  series(f, p0, { stroke: "#8a96a3", dash: "5 4", label: "before" });
  series(f, p1, { stroke: "#1f5f8b", label: "after" });
  // The robot base at the world origin (the frame the task is given in).
  f.plot.append(svg("rect", { x: f.x(0) - 6, y: f.y(0) - 6, width: 12, height: 12, fill: "#333" }));
  const t = svg("text", { x: f.x(0) + 9, y: f.y(0) + 4, "font-size": 11, "font-family": "sans-serif", fill: "#333" });
  t.textContent = "robot base";
  f.plot.append(t);
  legend(f, [["before", "#8a96a3"], ["after", "#1f5f8b"]]);
  f.root.id = id;
  return f.root;
}

/** `raw`: the job's JSON as the server sent it, offered for download byte for byte. */
export async function resultView(job, raw) {
  const r = job.result;
  const b = r.best;
  // The placed path: the server evaluates the job at its initial placement and at the optimum, and
  // reports every sample's placed target point.
  const [before, after] = await Promise.all([
    api("POST", "/v1/evaluate", job.spec),
    api("POST", `/v1/evaluate?placement=${b.placement.join(",")}`, job.spec),
  ]);
  const charts = [
    ["history", historyChart(r)],
    ["pareto", paretoChart(r)],
    ["path-top", pathChart(before.data, after.data, 0, 1, "Task path, top view (x–y)", "path-top")],
    ["path-side", pathChart(before.data, after.data, 0, 2, "Task path, side view (x–z)", "path-side")],
  ];
  const pose = b.base_pose;
  return h(
    "section",
    { id: "result" },
    h("h2", {}, "Result"),
    h(
      "div",
      { class: "card" },
      h(
        "dl",
        { class: "kv" },
        h("dt", {}, "best k"),
        h("dd", { id: "best-k" }, String(b.k)),
        h("dt", {}, "f1, f2, f4"),
        h("dd", {}, `${num(b.f1)}, ${num(b.f2)}, ${num(b.f4)} (reference f1⁰ ${num(r.reference.f1)}, f2⁰ ${num(r.reference.f2)})`),
        h("dt", {}, "task placement"),
        h("dd", {}, placementText(b.placement)),
        h("dt", {}, "or move the robot base"),
        h("dd", { id: "base-pose" }, `turn ${num(pose.rotation_z)} rad about z, base origin at (${pose.translation.map((v) => num(v)).join(", ")}) m`),
      ),
    ),
    h("div", { class: "card" }, h("h2", {}, "Per k"), perKTable(r)),
    h("div", { class: "charts" }, charts.map(([, c]) => h("div", { class: "card" }, c))),
    h(
      "div",
      { class: "actions", id: "downloads" },
      h("button", { type: "button", class: "secondary", id: "download-json", onclick: () => download(`taskplace-${job.id}.json`, new Blob([raw], { type: "application/json" })) }, "Download the job with its result (JSON)"),
      charts.map(([name, c]) => h("button", { type: "button", class: "secondary", onclick: () => download(`taskplace-${job.id}-${name}.svg`, svgBlob(c)) }, `${name}.svg`)),
    ),
  );
}

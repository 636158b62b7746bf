// One job: while it runs, its status, a live chart of f4 against the tunneling cycle for each k (from the
// event stream), the best placement so far and a cancel button; once it succeeded, the result.

import { api, followEvents } from "../api.js";
import { h, num, placementText } from "../dom.js";
import { colour, frame, legend, series, svg } from "../chart.js";
import { resultView } from "./result.js";

const TERMINAL = ["succeeded", "failed", "cancelled"];

/**
 * The live chart's data: each k's iteration events by their number in its search (`step`), so an event
 * that arrives twice is stored once. Steps between cycle ends are placed between those cycles by their
 * evaluation count, so the x axis is the cycle of the paper's figures.
 */
export class LiveHistory {
  constructor() {
    this.byK = new Map(); // k_index → {k, events: Map(step → event)}
  }

  add(e) {
    if (e.phase === "feasibility") return;
    let s = this.byK.get(e.k_index);
    if (!s) this.byK.set(e.k_index, (s = { k: e.k, events: new Map() }));
    s.events.set(e.step, e);
  }

  /** Per k: [[x, f4], …] starting at the reference (cycle 0, f4 = 2 by Eq. 15), and the points' keys. */
  series() {
    return [...this.byK.entries()]
      .sort((a, b) => a[0] - b[0])
      .map(([kIndex, { k, events }]) => {
        const evs = [...events.values()].sort((a, b) => a.step - b.step);
        const ends = evs.filter((e) => e.cycle_end);
        const maxEval = Math.max(...evs.map((e) => e.evaluations));
        const points = [[0, 2]];
        const keys = [];
        let c = 0; // cycle ends before the current event
        for (const e of evs) {
          let x;
          if (e.cycle_end) {
            x = e.cycle;
            c++;
          } else {
            const from = c > 0 ? ends[c - 1].evaluations : 0;
            const to = c < ends.length ? ends[c].evaluations : maxEval + 1;
            x = c + (to > from ? Math.min(1, Math.max(0, (e.evaluations - from) / (to - from))) : 0.5);
          }
          points.push([x, e.f4]);
          keys.push(`${kIndex}:${e.step}`);
        }
        return { kIndex, k, points, keys };
      });
  }

  get size() {
    let n = 0;
    for (const s of this.byK.values()) n += s.events.size;
    return n;
  }
}

export function liveChart(history) {
  const all = history.series();
  const xs = [0, 1, ...all.flatMap((s) => s.points.map((p) => p[0]))];
  const ys = [2, ...all.flatMap((s) => s.points.map((p) => p[1]))];
  const f = frame({ xs, ys, xLabel: "tunneling cycle", yLabel: "f4 of the best placement so far", title: "f4 per k, live", legendWidth: all.length ? 70 : 0 });
  all.forEach((s, i) => {
    const g = series(f, s.points, { stroke: colour(i, all.length), dots: false, label: `k = ${s.k}` });
    // One dot per event received (the reference point has none), keyed by k and step.
    s.points.slice(1).forEach(([x, y], j) => {
      g.append(svg("circle", { cx: f.x(x), cy: f.y(y), r: 2.2, fill: colour(i, all.length), class: "pt", "data-key": s.keys[j] }));
    });
  });
  legend(f, all.map((s, i) => [`k = ${s.k}`, colour(i, all.length)]));
  f.root.id = "live-chart";
  f.root.dataset.points = String(history.size);
  return f.root;
}

export async function jobPage(id) {
  let job = (await api("GET", `/v1/jobs/${encodeURIComponent(id)}`)).data;
  const status = h("span", { class: `status ${job.status}`, id: "job-status" }, job.status);
  const progress = h("dl", { class: "kv", id: "job-progress" });
  const chartBox = h("div", { id: "live-chart-box" });
  const best = h("dl", { class: "kv", id: "best-so-far" });
  const result = h("div", { id: "job-result" });
  const cancel = h("button", { type: "button", class: "danger", id: "cancel" }, "Cancel");
  const connection = h("span", { class: "muted", id: "connection" });
  const history = new LiveHistory();
  let bestSoFar = null;
  let redraw = 0;
  const kDone = new Set(); // k indices whose k_done event came (the stream replays from the start)
  // What the events say of the progress, counted as the job document counts it: the events that end a
  // cycle (by event id, so a replayed event counts once) and, per k, the largest evaluation count reported.
  const cycleEnds = new Set();
  const evaluations = new Map();
  const countEvent = (eventId, data) => {
    if (data.cycle_end) cycleEnds.add(eventId);
    evaluations.set(data.k_index, Math.max(evaluations.get(data.k_index) || 0, data.evaluations || 0));
  };
  const evaluationsSeen = () => [...evaluations.values()].reduce((a, b) => a + b, 0);

  const showProgress = () => {
    const p = job.progress;
    progress.replaceChildren(
      h("dt", {}, "k values done"),
      h("dd", { id: "k-done" }, `${Math.max(p.k_done, kDone.size)} of ${p.k_total}`),
      h("dt", {}, "cycles"),
      h("dd", { id: "cycles" }, String(Math.max(p.cycles, cycleEnds.size))),
      h("dt", {}, "evaluations"),
      h("dd", { id: "evaluations" }, String(Math.max(p.evaluations, evaluationsSeen()))),
      h("dt", {}, "created"),
      h("dd", {}, job.created_at),
      ...(job.attempts > 1 ? [h("dt", {}, "attempts"), h("dd", {}, String(job.attempts))] : []),
    );
    cancel.hidden = TERMINAL.includes(job.status);
  };
  const showBest = () => {
    if (!bestSoFar) return best.replaceChildren(h("dt", {}, "best so far"), h("dd", {}, "none yet"));
    best.replaceChildren(
      h("dt", {}, "lowest f4"),
      h("dd", { id: "best-f4" }, num(bestSoFar.f4)),
      h("dt", {}, "at k"),
      h("dd", {}, String(bestSoFar.k)),
      h("dt", {}, "placement"),
      h("dd", {}, placementText(bestSoFar.placement)),
    );
  };
  const draw = () => {
    redraw = 0;
    chartBox.replaceChildren(liveChart(history));
  };
  const schedule = () => {
    if (!redraw) redraw = requestAnimationFrame(draw);
  };
  const note = (e) => {
    if (Number.isFinite(e.f4) && (!bestSoFar || e.f4 < bestSoFar.f4)) bestSoFar = { f4: e.f4, k: e.k, placement: e.placement };
  };
  const finished = async () => {
    const r = await api("GET", `/v1/jobs/${encodeURIComponent(id)}`);
    job = r.data;
    status.textContent = job.status;
    status.className = `status ${job.status}`;
    showProgress();
    if (job.status === "succeeded") result.replaceChildren(await resultView(job, r.raw));
    else if (job.error) {
      result.replaceChildren(
        h("p", { class: "notice bad", id: "job-error" }, `${job.error.code}: ${job.error.message}`),
        job.error.best_so_far?.best ? h("p", {}, `Best placement recorded: ${placementText(job.error.best_so_far.best.placement)} (f4 ${num(job.error.best_so_far.best.f4)})`) : null,
      );
    }
  };

  cancel.addEventListener("click", async () => {
    cancel.disabled = true;
    try {
      job = (await api("DELETE", `/v1/jobs/${encodeURIComponent(id)}`)).data;
    } catch (e) {
      connection.textContent = `Could not cancel: ${e.message}`;
    }
    cancel.disabled = false;
  });

  showProgress();
  showBest();
  draw();
  // Even a finished job's events draw its chart; a running one's keep coming until the terminal status,
  // which shows the result.
  const stream = followEvents(
    id,
    (name, eventId, data) => {
      if (name === "iteration") {
        history.add(data);
        note(data);
        countEvent(eventId, data);
        schedule();
        showBest();
        if (data.cycle_end) showProgress();
      } else if (name === "k_done") {
        // A k that the job's cancellation or timeout interrupted reports what it had found, but is not done.
        if (data.termination !== "cancelled" && data.termination !== "timeout") kDone.add(data.k_index);
        countEvent(eventId, { ...data, cycle_end: false });
        note(data);
        showProgress();
        showBest();
      } else if (name === "status") {
        job.status = data.status;
        status.textContent = data.status;
        status.className = `status ${data.status}`;
        showProgress();
        if (TERMINAL.includes(data.status)) finished();
      }
    },
    {
      onState: (s, e) => {
        connection.textContent = s === "open" ? "" : s === "reconnecting" ? "reconnecting…" : `event stream: ${e?.message || s}`;
      },
    },
  );

  return {
    node: h(
      "section",
      {},
      h("h1", {}, "Job ", h("code", {}, id), " ", status),
      h("div", { class: "card" }, progress, h("div", { class: "actions" }, cancel, connection)),
      h("div", { class: "card" }, chartBox),
      h("div", { class: "card" }, h("h2", {}, "Best placement so far"), best),
      result,
    ),
    leave: () => {
      stream.close();
      if (redraw) cancelAnimationFrame(redraw);
    },
  };
}

// The web console in a real headless Chromium (Debian's /usr/bin/chromium, driven by playwright-core)
// against the real server (the binary `cargo test` built). Run by scripts/browser-tests.sh from the
// repository root. Screenshots go to target/console-screenshots/.
//
// Every page of every test is watched: no request may leave the server's origin, and the page may log
// no error (only the HTTP errors a test provokes on purpose, 401 and 422, are expected).

import { after, before, test } from "node:test";
import assert from "node:assert/strict";
import { mkdirSync, mkdtempSync, readFileSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { chromium } from "playwright-core";

import { startServer } from "./serve.js";

const ROOT = new URL("../../", import.meta.url).pathname;
const SHOTS = join(ROOT, "target/console-screenshots");
const EXP1 = JSON.parse(readFileSync(join(ROOT, "examples/experiment1.json"), "utf8"));
const WAIT = 120_000;
// The console's Content-Security-Policy (src/api/console.rs), which no page may need loosened.
const CSP =
  "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self'; connect-src 'self'; font-src 'self'; " +
  "object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'";

let open; // a server without keys: one job computing at a time on one worker, so jobs last a while
const contexts = [];

before(async () => {
  mkdirSync(SHOTS, { recursive: true });
  open = await startServer({ flags: ["--workers", "1", "--max-running", "1"] });
});

after(async () => {
  for (const c of contexts) await c.close().catch(() => {});
  await open?.stop();
});

/** A fresh browser (its own user-data dir) and one page, with its request log and its errors. */
async function browser(base, { width = 1280, height = 900, expectHttp = [], allowNetworkErrors = false } = {}) {
  const profile = mkdtempSync(join(tmpdir(), "taskplace-chromium-"));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: "/usr/bin/chromium",
    headless: true,
    args: [
      "--headless",
      "--no-sandbox",
      "--disable-gpu",
      "--disable-background-networking",
      "--disable-component-update",
      "--disable-sync",
      "--disable-quic",
      "--no-first-run",
    ],
    viewport: { width, height },
    acceptDownloads: true,
  });
  contexts.push(context);
  const page = context.pages()[0] || (await context.newPage());
  const requests = [];
  const errors = [];
  const origin = new URL(base).origin;
  context.on("request", (r) => requests.push(r.url()));
  page.on("pageerror", (e) => errors.push(`page error: ${e.message}`));
  page.on("console", (m) => {
    if (m.type() !== "error") return;
    const expected =
      expectHttp.some((s) => m.text().includes(`status of ${s}`)) ||
      (allowNetworkErrors && /net::ERR_(CONNECTION_REFUSED|INCOMPLETE_CHUNKED_ENCODING|EMPTY_RESPONSE)/.test(m.text()));
    if (!expected) errors.push(`console error: ${m.text()}`);
  });
  const check = () => {
    const foreign = requests.filter((u) => new URL(u).origin !== origin);
    assert.deepEqual(foreign, [], "requests that left the server's origin");
    assert.deepEqual(errors, [], "errors on the page");
  };
  const close = async () => {
    await context.close();
    rmSync(profile, { recursive: true, force: true });
  };
  return { page, requests, errors, check, close };
}

async function shot(page, name) {
  await page.screenshot({ path: `${SHOTS}/${name}.png`, fullPage: true });
}

/** Fill the new-study form with a job document's robot, points, N, ε and k, as a person types them. */
async function fillStudy(page, job) {
  await page.selectOption("#robot", job.robot);
  const rows = job.task.points.length;
  while ((await page.locator("#points tbody tr").count()) < rows) await page.click("#add-point");
  for (let i = 0; i < rows; i++) {
    for (let j = 0; j < 4; j++) {
      await page.fill(`[data-field="task.points[${i}][${j}]"]`, String(job.task.points[i][j]));
    }
  }
  await page.fill("#samples", String(job.task.samples));
  await page.fill("#epsilon", String(job.epsilon));
  // The k grid 0, 0.1, …, 1 through the grid helper.
  await page.fill("#k-from", "0");
  await page.fill("#k-to", "1");
  await page.fill("#k-step", "0.1");
  await page.click("#k-fill");
}

async function api(base, method, path, body, key) {
  const headers = { "content-type": "application/json" };
  if (key) headers.authorization = `Bearer ${key}`;
  const r = await fetch(base + path, { method, headers, body: body && JSON.stringify(body) });
  return { status: r.status, data: await r.json() };
}

/**
 * The Pareto chart's k labels overlap neither one another nor a point, the chosen k's label is shown,
 * and every point has a tooltip naming its k.
 */
async function labelsDoNotOverlap(page, bestK) {
  const { labels, dots } = await page.evaluate(() => {
    const box = (e) => {
      const b = e.getBBox();
      return { x0: b.x, x1: b.x + b.width, y0: b.y, y1: b.y + b.height, k: e.dataset.k, text: e.textContent };
    };
    const chart = document.querySelector("#pareto-chart");
    return {
      labels: [...chart.querySelectorAll("text.k-label")].map(box),
      dots: [...chart.querySelectorAll("circle[data-k]")].map((c) => ({ ...box(c), tip: c.querySelector("title")?.textContent })),
    };
  });
  const hit = (a, b) => a.x0 < b.x1 && b.x0 < a.x1 && a.y0 < b.y1 && b.y0 < a.y1;
  assert.ok(labels.some((l) => l.k === String(bestK) && l.text.includes("chosen")), "the chosen k's label is shown");
  for (let i = 0; i < labels.length; i++) {
    for (let j = i + 1; j < labels.length; j++) assert.ok(!hit(labels[i], labels[j]), `labels ${labels[i].text} and ${labels[j].text} overlap`);
    for (const d of dots) assert.ok(!hit(labels[i], d), `label ${labels[i].text} covers the point of k = ${d.k}`);
  }
  for (const d of dots) assert.match(d.tip || "", new RegExp(`^k = ${d.k.replace(".", "\\.")}: f1 `), `tooltip of k = ${d.k}`);
}

/** Every event of a finished job, from its stream (which ends after the terminal status). */
async function allEvents(base, id, key) {
  const headers = key ? { authorization: `Bearer ${key}` } : {};
  const text = await (await fetch(`${base}/v1/jobs/${id}/events`, { headers })).text();
  return text
    .split("\n\n")
    .map((block) => {
      const ev = {};
      for (const line of block.split("\n")) {
        const [k, ...rest] = line.split(":");
        if (["id", "event", "data"].includes(k)) ev[k] = rest.join(":").trim();
      }
      return ev;
    })
    .filter((e) => e.event)
    .map((e) => ({ ...e, data: JSON.parse(e.data) }));
}

test("/ redirects to the console, served with a strict CSP, its content types and revalidation", async () => {
  const r = await fetch(`${open.base}/`, { redirect: "manual" });
  assert.equal(r.status, 308);
  assert.equal(r.headers.get("location"), "/console/");
  for (const [path, type] of [
    ["/console/", "text/html"],
    ["/console/app.js", "text/javascript"],
    ["/console/style.css", "text/css"],
    ["/console/icon.svg", "image/svg+xml"],
    // The vendored three.js and an addon whose bare `'three'` import the vendoring rewrote.
    ["/console/vendor/three/three.module.min.js", "text/javascript"],
    ["/console/vendor/three/addons/controls/OrbitControls.js", "text/javascript"],
  ]) {
    const f = await fetch(open.base + path);
    assert.equal(f.status, 200, path);
    assert.ok(f.headers.get("content-type").startsWith(type), `${path}: ${f.headers.get("content-type")}`);
    const csp = f.headers.get("content-security-policy");
    // The policy the 3D view must live with: only this origin, no inline script, no eval.
    assert.equal(csp, CSP, path);
    assert.match(csp, /default-src 'self'/);
    assert.doesNotMatch(csp, /unsafe-inline|unsafe-eval|\*/);
    assert.equal(f.headers.get("cache-control"), "no-cache");
    const etag = f.headers.get("etag");
    assert.ok(etag, path);
    assert.equal((await fetch(open.base + path, { headers: { "if-none-match": etag } })).status, 304);
  }
  assert.equal((await fetch(`${open.base}/console/nope.js`)).status, 404);
});

test("experiment 1 through the form: evaluate, solve, the chart fills while it runs, the table shows the best k", async () => {
  const b = await browser(open.base);
  const { page } = b;
  await page.goto(`${open.base}/`);
  assert.equal(new URL(page.url()).pathname, "/console/");
  await page.waitForSelector("#study");
  await fillStudy(page, EXP1);
  await shot(page, "new-study");

  // Evaluate shows what the server computes for the paper's experiment 1 file itself.
  const want = (await api(open.base, "POST", "/v1/evaluate", EXP1)).data;
  await page.click("#evaluate");
  await page.waitForSelector("#evaluation-result");
  assert.equal(await page.textContent("#eval-f1"), want.f1.toPrecision(4));
  assert.equal(await page.textContent("#eval-f2"), want.f2.toPrecision(4));
  assert.match(await page.textContent("#eval-feasible"), /^yes/);
  await shot(page, "evaluate");

  await page.click("#solve");
  await page.waitForURL(/#\/jobs\//);
  const id = decodeURIComponent(page.url().split("#/jobs/")[1]);
  // Record what the page shows each time the status or the chart changes.
  await page.waitForSelector("#live-chart");
  await page.evaluate(() => {
    window.__seen = [];
    const note = () => {
      const pts = document.querySelector("#live-chart")?.dataset.points;
      window.__seen.push([document.querySelector("#job-status")?.textContent, Number(pts || 0)]);
    };
    new MutationObserver(note).observe(document.querySelector("main"), { subtree: true, childList: true, characterData: true, attributes: true });
    note();
  });
  await page.waitForFunction(() => {
    const pts = Number(document.querySelector("#live-chart")?.dataset.points || 0);
    return document.querySelector("#job-status")?.textContent === "running" && pts > 0;
  }, null, { timeout: WAIT });
  await shot(page, "job-running");
  await page.waitForSelector("#per-k", { timeout: WAIT });
  const seen = await page.evaluate(() => window.__seen);
  const running = seen.filter(([s, n]) => s === "running" && n > 0).map(([, n]) => n);
  assert.ok(running.length >= 1, `the chart had points while the job ran: ${JSON.stringify(seen)}`);

  const job = (await api(open.base, "GET", `/v1/jobs/${id}`)).data;
  assert.equal(job.status, "succeeded");
  // The counters shown follow the events and end where the server's do.
  assert.equal(await page.textContent("#cycles"), String(job.progress.cycles));
  assert.equal(await page.textContent("#evaluations"), String(job.progress.evaluations));
  // The form sent experiment 1.
  assert.deepEqual(job.spec.task.points, EXP1.task.points);
  assert.deepEqual(job.spec.k, EXP1.k);
  assert.equal(job.spec.epsilon, EXP1.epsilon);
  const bestK = job.result.best.k;
  assert.equal(await page.textContent("#best-k"), String(bestK));
  assert.equal(await page.getAttribute("#per-k tr.chosen", "data-k"), String(bestK));
  assert.equal(await page.locator("#per-k tbody tr").count(), EXP1.k.length);
  // Each k says in words why its search stopped (its `termination`).
  const words = { patience: "no improvement for `patience` cycles", no_tunnel_point: "no tunnel point found", max_cycles: "max_cycles reached", max_evaluations: "max_evaluations reached" };
  const cells = await page.locator("#per-k tbody tr td:last-child").allTextContents();
  assert.deepEqual(cells, job.result.per_k.map((o) => words[o.termination]));
  // And which k's search saw the point a shared optimum continued from (empty for its own).
  const from = await page.locator("#per-k tbody tr td.from-k").allTextContents();
  assert.deepEqual(from, job.result.per_k.map((o) => (o.shared_from == null ? "" : String(o.shared_from))));
  // Once finished, the chart holds every iteration event the server recorded, each once.
  const its = (await allEvents(open.base, id)).filter((e) => e.event === "iteration");
  assert.equal(Number(await page.getAttribute("#live-chart", "data-points")), its.length);
  for (const sel of ["#pareto-chart", "#history-chart", "#path-top", "#path-side"]) await page.waitForSelector(sel);
  await shot(page, "result");
  await labelsDoNotOverlap(page, bestK);
  // Without a `base` in the robot model, the base is drawn at the world origin.
  assert.equal(await page.getAttribute("#path-top .robot-base", "data-at"), "0,0");

  // The job with its result downloads as the server sent it.
  const [dl] = await Promise.all([page.waitForEvent("download"), page.click("#download-json")]);
  assert.equal(readFileSync(await dl.path(), "utf8"), await (await fetch(`${open.base}/v1/jobs/${id}`)).text());

  // The other pages.
  await page.goto(`${open.base}/console/#/robots`);
  await page.waitForSelector('[data-robot="puma560"]');
  await shot(page, "robots");
  await page.click('[data-robot="scara"] a');
  await page.waitForSelector("#study");
  assert.equal(await page.inputValue("#robot"), "scara");
  await page.goto(`${open.base}/console/#/jobs`);
  await page.waitForSelector(`[data-job="${id}"]`);
  assert.match(await page.textContent("#queue-running"), /of at most 1 at once/);
  await page.selectOption("#status-filter", "failed");
  await page.waitForFunction(() => document.querySelector("#jobs-rows")?.textContent.includes("No jobs."));
  await page.selectOption("#status-filter", "succeeded");
  await page.waitForSelector(`[data-job="${id}"]`);
  await shot(page, "jobs");
  b.check();
  await b.close();
});

test("bad input shows the server's message next to the field it names", async () => {
  const b = await browser(open.base, { expectHttp: [422] });
  const { page } = b;
  await page.goto(`${open.base}/console/#/new`);
  await page.waitForSelector("#study");
  await fillStudy(page, EXP1);

  // ε = 0.
  await page.fill("#epsilon", "0");
  const bad = await api(open.base, "POST", "/v1/evaluate", { ...EXP1, epsilon: 0 });
  assert.equal(bad.status, 422);
  assert.equal(bad.data.error.field, "epsilon");
  await page.click("#evaluate");
  const epsError = page.locator('.field:has(#epsilon) .error');
  await epsError.waitFor();
  assert.equal(await epsError.textContent(), `epsilon: ${bad.data.error.message}`);
  assert.equal(await page.getAttribute("#epsilon", "aria-invalid"), "true");
  await shot(page, "bad-epsilon");

  // A non-increasing time: point 2 at the time of point 1.
  await page.fill("#epsilon", "0.001");
  await page.fill('[data-field="task.points[2][0]"]', "1");
  const points = structuredClone(EXP1.task.points);
  points[2][0] = 1;
  const bad2 = await api(open.base, "POST", "/v1/jobs", { ...EXP1, task: { ...EXP1.task, points } });
  assert.equal(bad2.status, 422);
  assert.equal(bad2.data.error.field, "task.points[2][0]");
  await page.click("#solve");
  await page.locator("#points-error").filter({ hasText: "strictly increasing" }).waitFor();
  assert.equal(await page.textContent("#points-error"), `task.points[2][0]: ${bad2.data.error.message}`);
  assert.equal(await page.getAttribute('[data-field="task.points[2][0]"]', "aria-invalid"), "true");
  // The earlier error is gone, and no job was created.
  assert.equal(await epsError.textContent(), "");
  assert.match(page.url(), /#\/new$/);
  await shot(page, "bad-time");
  b.check();
  await b.close();
});

test("a pasted robot, pasted CSV and an uploaded JSON job each make the document they describe", async () => {
  const b = await browser(open.base);
  const { page } = b;
  const want = (await api(open.base, "POST", "/v1/evaluate", EXP1)).data;
  const evaluated = async () => {
    await page.click("#evaluate");
    await page.waitForSelector("#evaluation-result");
    return page.textContent("#eval-f1");
  };

  // An uploaded job fills the whole form.
  await page.goto(`${open.base}/console/#/new`);
  await page.waitForSelector("#study");
  await page.setInputFiles("#upload", join(ROOT, "examples/experiment1.json"));
  await page.locator("#study-message").filter({ hasText: "Loaded experiment1.json" }).waitFor();
  assert.equal(await evaluated(), want.f1.toPrecision(4));

  // An uploaded job's optimiser fields reach the server as uploaded, those the form shows (directions,
  // restarts) and those it does not (share_k): the paper's method stays the paper's method.
  const paper = { ...EXP1, optimizer: { directions: 12, restarts: 0, share_k: false } };
  await page.setInputFiles("#upload", { name: "paper.json", mimeType: "application/json", buffer: Buffer.from(JSON.stringify(paper)) });
  await page.locator("#study-message").filter({ hasText: "Loaded paper.json" }).waitFor();
  assert.equal(await page.inputValue("#opt-restarts"), "0");
  const sent = page.waitForRequest((r) => r.url().endsWith("/v1/evaluate") && r.method() === "POST");
  await page.evaluate(() => document.getElementById("evaluation-result")?.remove());
  assert.equal(await evaluated(), want.f1.toPrecision(4));
  assert.deepEqual((await sent).postDataJSON().optimizer, paper.optimizer);

  // An uploaded job keeps what the form has no place for: the glue bead's nozzle-down requirement
  // reaches the server, whose report the page shows — the task measure, s_O — and, at a placement
  // where the path cannot be followed, why it fails, as the report's summary says.
  const glue = JSON.parse(readFileSync(join(ROOT, "examples/ur5e-glue-bead.json"), "utf8"));
  const glueReport = (await api(open.base, "POST", "/v1/evaluate", glue)).data;
  await page.reload();
  await page.waitForSelector("#study");
  await page.setInputFiles("#upload", join(ROOT, "examples/ur5e-glue-bead.json"));
  await page.locator("#study-message").filter({ hasText: "Loaded ur5e-glue-bead.json" }).waitFor();
  assert.equal(await evaluated(), glueReport.f1.toPrecision(4));
  assert.equal(await page.textContent("#eval-measure"), "task");
  assert.match(await page.textContent("#eval-sums"), /s_O = /);
  const far = { ...glue, initial: [0, 0.5, 0.5, 0.5] };
  const farReport = (await api(open.base, "POST", "/v1/evaluate", far)).data;
  assert.equal(farReport.feasible, false);
  await page.fill("#initial-dx", "0.5");
  await page.fill("#initial-dy", "0.5");
  await page.fill("#initial-dz", "0.5");
  await page.evaluate(() => document.getElementById("evaluation-result").remove());
  await evaluated();
  const why = await page.textContent("#eval-feasible");
  assert.ok(why.startsWith(`no: ${farReport.summary.failing_samples} of ${farReport.samples.length} samples fail (`), why);
  for (const [kind, n] of Object.entries(farReport.summary.by_kind)) if (n > 0) assert.ok(why.includes(`${kind.replace("_", " ")} ${n}`), why);
  assert.match(await page.textContent("#eval-worst"), new RegExp(`^sample ${farReport.summary.worst.sample} `));
  await shot(page, "evaluate-why");

  // CSV t,x,y,z (with a header line) fills the points table.
  await page.reload();
  await page.waitForSelector("#study");
  const csv = ["t,x,y,z", ...EXP1.task.points.map((p) => p.join(","))].join("\n");
  await page.selectOption("#robot", EXP1.robot);
  await page.fill("#csv", csv);
  await page.click("#use-csv");
  assert.equal(await page.locator("#points tbody tr").count(), EXP1.task.points.length);
  await page.fill("#samples", String(EXP1.task.samples));
  await page.fill("#epsilon", String(EXP1.epsilon));
  assert.equal(await evaluated(), want.f1.toPrecision(4));

  // A robot pasted as JSON (the SCARA's own model, renamed) shows its joints and serves a study inline.
  const scara = (await api(open.base, "GET", "/v1/robots/scara")).data;
  await page.goto(`${open.base}/console/#/robots`);
  await page.fill("#robot-json", JSON.stringify({ ...scara, name: "my-scara" }));
  await page.click("#robot-json-show");
  await page.waitForSelector('#pasted-robot [data-robot="my-scara"]');
  assert.equal(await page.locator('#pasted-robot [data-robot="my-scara"] tbody tr').count(), scara.joints.length);
  await shot(page, "robot-pasted");
  // Built-in URDF-form robots show their joints' origins and axes.
  assert.equal(await page.locator('[data-robot="ur5e"] tbody tr').count(), 6);
  assert.match(await page.textContent('[data-robot="ur5e"] thead'), /axis/);
  // A URDF file goes through the server's importer and then stands in the box like a pasted robot.
  const imported = (await api(open.base, "GET", "/v1/robots/ur5e")).data;
  await page.setInputFiles("#robot-urdf", join(ROOT, "scripts/catalogue/ur5e.urdf"));
  await page.locator("#robot-import-report").filter({ hasText: "Imported ur5e.urdf" }).waitFor();
  await page.waitForSelector('#pasted-robot [data-robot="ur5e"]');
  const got = JSON.parse(await page.inputValue("#robot-json"));
  assert.deepEqual(got.joints.map((j) => j.name), imported.joints.map((j) => j.name));
  await shot(page, "robot-imported");
  // Back to the pasted SCARA for the study below.
  await page.fill("#robot-json", JSON.stringify({ ...scara, name: "my-scara" }));
  await page.click("#robot-json-show");
  await page.waitForSelector('#pasted-robot [data-robot="my-scara"]');
  await page.click("#pasted-robot a");
  await page.waitForSelector("#study");
  assert.equal(await page.inputValue("#robot"), "__custom");
  await fillStudy(page, { ...EXP1, robot: "scara" });
  await page.selectOption("#robot", "__custom");
  assert.equal(await evaluated(), want.f1.toPrecision(4));
  b.check();
  await b.close();
});

test("with API keys the console asks for the key once and never puts it in a URL", async () => {
  const key = "console-test-" + "0123456789abcdef0123";
  const keyed = await startServer({ keys: { planner: key }, flags: ["--workers", "1"] });
  try {
    const b = await browser(keyed.base, { expectHttp: [401] });
    const { page, requests } = b;
    await page.goto(`${keyed.base}/console/#/new`);
    await page.waitForSelector("#key-dialog[open]");
    await shot(page, "key-dialog");
    await page.fill("#key-input", key);
    await page.click("#key-ok");
    await page.waitForSelector("#study");
    const small = { ...EXP1, k: [0.5] };
    await fillStudy(page, small);
    await page.fill("#k", "0.5");
    await page.fill("#opt-max_cycles", "2");
    await page.click("#solve");
    await page.waitForSelector("#per-k", { timeout: WAIT });
    await page.goto(`${keyed.base}/console/#/jobs`);
    await page.waitForSelector("#jobs-rows tr[data-job]");
    // Asked once: the key stays for this tab.
    assert.equal(await page.locator("#key-dialog[open]").count(), 0);
    assert.ok(requests.some((u) => u.includes("/events?ticket=")), "the stream was opened with a ticket");
    const leaks = requests.filter((u) => u.includes(key) || decodeURIComponent(u).includes(key));
    assert.deepEqual(leaks, [], "URLs with the key");
    assert.equal(await page.evaluate(() => sessionStorage.getItem("taskplace.apiKey")), key);
    await shot(page, "jobs-with-key");
    b.check();
    await b.close();
  } finally {
    await keyed.stop();
  }
});

// The k grid of the long jobs below: 101 values, 0 to 1.
const LONG_K = Array.from({ length: 101 }, (_, i) => i / 100);

test("a server restart and a reload during a running job resume the chart without gap or duplicate", async () => {
  // Experiment 3 with a large budget: long enough to restart the server and reload while it runs.
  const server = await startServer({ flags: ["--workers", "1"] });
  try {
    const exp3 = JSON.parse(readFileSync(join(ROOT, "examples/experiment3.json"), "utf8"));
    // Ten times the samples and 101 k values: the job lasts a minute or more (each k stops when no tunnel
    // point is found, whatever the budget; 11 k values can end within the seconds a test needs, and
    // cancelling a finished job is a 409).
    exp3.task.samples = 540;
    exp3.k = LONG_K;
    exp3.optimizer = { patience: 1000, max_cycles: 10000, seed: 5 };
    const { data: sub } = await api(server.base, "POST", "/v1/jobs", exp3);
    const b = await browser(server.base, { allowNetworkErrors: true });
    const { page } = b;
    const points = () => page.evaluate(() => Number(document.querySelector("#live-chart")?.dataset.points || 0));
    await page.goto(`${server.base}/console/#/jobs/${sub.id}`);
    await page.waitForFunction(() => Number(document.querySelector("#live-chart")?.dataset.points || 0) > 5, null, { timeout: WAIT });

    // The server stops (ending the stream; the job goes back to the queue) and starts again: the
    // EventSource reconnects from the last event it had, and the rerun adds only what is new.
    await server.restart();
    const before = await points();
    await page.waitForFunction((n) => Number(document.querySelector("#live-chart")?.dataset.points || 0) > n, before, { timeout: WAIT });
    const streams = b.requests.filter((u) => u.includes(`/v1/jobs/${sub.id}/events?`)).length;
    assert.ok(streams >= 2, `the stream was opened again after the restart (${streams} requests)`);
    assert.equal(await page.textContent("#job-status"), "running", "reconnected while it ran");

    // A reload starts from the beginning of the log.
    await page.reload();
    await page.waitForSelector("#live-chart");
    assert.equal(await page.textContent("#job-status"), "running", "reloaded while it ran");
    // The job's end: about a minute on an idle 2-core machine, twice that while other builds run.
    await page.waitForSelector("#per-k", { timeout: 4 * WAIT });
    const keys = await page.$$eval("#live-chart circle.pt", (cs) => cs.map((c) => c.dataset.key));
    assert.equal(new Set(keys).size, keys.length, "a point drawn twice");
    const its = (await allEvents(server.base, sub.id)).filter((e) => e.event === "iteration" && e.data.phase !== "feasibility");
    assert.deepEqual(new Set(keys), new Set(its.map((e) => `${e.data.k_index}:${e.data.step}`)));
    assert.equal((await api(server.base, "GET", `/v1/jobs/${sub.id}`)).data.attempts, 2);
    b.check();
    await b.close();
  } finally {
    await server.stop();
  }
});

test("cancel stops a running job", async () => {
  const exp3 = JSON.parse(readFileSync(join(ROOT, "examples/experiment3.json"), "utf8"));
  exp3.task.samples = 540;
  exp3.k = LONG_K;
  exp3.optimizer = { patience: 1000, max_cycles: 10000, seed: 6 };
  const { data: sub } = await api(open.base, "POST", "/v1/jobs", exp3);
  const b = await browser(open.base);
  const { page } = b;
  await page.goto(`${open.base}/console/#/jobs/${sub.id}`);
  await page.waitForFunction(() => document.querySelector("#job-status")?.textContent === "running", null, { timeout: WAIT });
  await page.click("#cancel");
  await page.waitForFunction(() => document.querySelector("#job-status")?.textContent === "cancelled", null, { timeout: WAIT });
  assert.equal(await page.isHidden("#cancel"), true);
  assert.equal((await api(open.base, "GET", `/v1/jobs/${sub.id}`)).data.status, "cancelled");
  await shot(page, "job-cancelled");
  b.check();
  await b.close();
});

test("the jobs list pages through the API's cursor, newest first, each job once", async () => {
  const server = await startServer({ flags: ["--workers", "1", "--max-running", "1"] });
  try {
    // 23 jobs: a page of 20, then 3. One k and one cycle each, so that they soon finish; the list's order
    // (newest first) does not depend on their state.
    const small = { ...EXP1, k: [0.5], optimizer: { max_cycles: 1 } };
    const ids = [];
    for (let i = 0; i < 23; i++) {
      const r = await api(server.base, "POST", "/v1/jobs", { ...small, optimizer: { ...small.optimizer, seed: i } });
      assert.equal(r.status, 202, JSON.stringify(r.data));
      ids.push(r.data.id);
    }
    const b = await browser(server.base);
    const { page } = b;
    const shown = () => page.$$eval("#jobs-rows tr[data-job]", (rs) => rs.map((r) => r.dataset.job));
    await page.goto(`${server.base}/console/#/jobs`);
    await page.waitForFunction(() => document.querySelectorAll("#jobs-rows tr[data-job]").length === 20);
    const first = await shown();
    assert.deepEqual(first, ids.slice(3).reverse(), "the first page: the 20 newest, newest first");
    assert.equal(await page.isDisabled("#prev-page"), true);
    assert.equal(await page.isDisabled("#next-page"), false);
    await page.click("#next-page");
    await page.waitForFunction(() => document.querySelectorAll("#jobs-rows tr[data-job]").length === 3);
    assert.deepEqual(await shown(), ids.slice(0, 3).reverse(), "the second page: the 3 oldest");
    assert.equal(await page.isDisabled("#next-page"), true);
    assert.match(await page.textContent(".pager"), /page 2/);
    await shot(page, "jobs-page-2");
    await page.click("#prev-page");
    await page.waitForFunction(() => document.querySelectorAll("#jobs-rows tr[data-job]").length === 20);
    assert.deepEqual(await shown(), first, "back to the first page");
    b.check();
    await b.close();
  } finally {
    await server.stop();
  }
});

test("the path views draw the robot base where the robot model's base pose puts it", async () => {
  // The SCARA moved to (0.25, -0.15, 0) in the world, and experiment 1's task moved with it.
  const scara = (await api(open.base, "GET", "/v1/robots/scara")).data;
  const [bx, by] = [0.25, -0.15];
  const robot = { ...scara, name: "scara-moved", base: [[1, 0, 0, bx], [0, 1, 0, by], [0, 0, 1, 0], [0, 0, 0, 1]] };
  const points = EXP1.task.points.map(([t, x, y, z]) => [t, x + bx, y + by, z]);
  const job = { ...EXP1, robot, task: { ...EXP1.task, points }, k: [0.5], optimizer: { max_cycles: 2 } };
  const { status, data: sub } = await api(open.base, "POST", "/v1/jobs", job);
  assert.equal(status, 202, JSON.stringify(sub));
  const b = await browser(open.base);
  const { page } = b;
  await page.goto(`${open.base}/console/#/jobs/${sub.id}`);
  await page.waitForSelector("#path-top .robot-base", { timeout: WAIT });
  assert.equal(await page.getAttribute("#path-top .robot-base", "data-at"), `${bx},${by}`);
  assert.equal(await page.getAttribute("#path-side .robot-base", "data-at"), `${bx},0`);
  await shot(page, "result-moved-base");
  b.check();
  await b.close();
});

/** The Puma 560 with collision geometry, as tests/support/cell_robot.rs builds it for the Rust tests. */
async function pumaWithGeometry(base) {
  const r = (await api(base, "GET", "/v1/robots/puma560")).data;
  const names = ["turret", "upper_arm", "elbow", "forearm", "wrist", "flange"];
  const radii = [0.1, 0.06, 0.06, 0.05, 0.04, 0.04];
  r.joints.forEach((j, i) => {
    const [a, alpha, d] = [j.a ?? 0, j.alpha ?? 0, j.d ?? 0];
    // Frame i−1's origin in frame i (standard DH).
    const from = [-a, -d * Math.sin(alpha), -d * Math.cos(alpha)];
    j.link = names[i];
    j.collision = Math.hypot(a, d) < 1e-9 ? [{ sphere: { center: [0, 0, 0], radius: radii[i] } }] : [{ capsule: { from, to: [0, 0, 0], radius: radii[i] } }];
  });
  r.base_collision = [{ cylinder: { radius: 0.12, length: 0.6, center: [0, 0, -0.4] } }];
  return r;
}

/** Points "x,y x,y …" of an SVG element as [[x, y], …]. */
const svgPoints = (text) => text.trim().split(/\s+/).map((p) => p.split(",").map(Number));

/** The least-squares line v ≈ s·u + o through pairs [u, v]. */
function fitLine(pairs) {
  const n = pairs.length;
  const [mu, mv] = pairs.reduce(([a, b], [u, v]) => [a + u / n, b + v / n], [0, 0]);
  const suv = pairs.reduce((a, [u, v]) => a + (u - mu) * (v - mv), 0);
  const suu = pairs.reduce((a, [u]) => a + (u - mu) * (u - mu), 0);
  return [suv / suu, mv - (suv / suu) * mu];
}

const bbox = (pts) => pts.reduce(([x0, x1, y0, y1], [u, v]) => [Math.min(x0, u), Math.max(x1, u), Math.min(y0, v), Math.max(y1, v)], [Infinity, -Infinity, Infinity, -Infinity]);

/**
 * Check a page's path view `id` (axes a, b) against the cell of `job` placed by `x`, all computed here:
 * the view's metres come from its pixels through the line fitted to the placed path it draws (the report's
 * targets, `targets`).
 */
async function checkCellView(page, id, [a, b], job, x, targets) {
  const drawn = await page.evaluate((id) => {
    const root = document.getElementById(id);
    const pts = (e) => e.getAttribute("points");
    return {
      path: pts(root.querySelector('g.series[data-label="after"] polyline')),
      obstacles: [...root.querySelectorAll("polygon.obstacle")].map((e) => ({ name: e.dataset.obstacle, points: pts(e), half: e.classList.contains("half-space") })),
      region: [...root.querySelectorAll("polygon.base-region")].map(pts),
      keepOut: [...root.querySelectorAll("polygon.keep-out")].map(pts),
      base: [...root.querySelectorAll("polygon.base-shape")].map(pts),
      notes: [...root.querySelectorAll("text.level-note, text.closest-note")].map((e) => e.textContent),
    };
  }, id);
  const path = svgPoints(drawn.path);
  assert.equal(path.length, targets.length, `${id}: the placed path`);
  const [sx, ox] = fitLine(targets.map((t, i) => [t[a], path[i][0]]));
  const [sy, oy] = fitLine(targets.map((t, i) => [t[b], path[i][1]]));
  assert.ok(Math.abs(sx + sy) < 0.01 * sx, `${id}: equal scales, y up (${sx}, ${sy})`);
  const back = ([px, py]) => [(px - ox) / sx, (py - oy) / sy];
  const tol = 1 / sx;
  const near = (u, v) => u.every((p, i) => Math.abs(p - v[i]) <= tol);

  const [c, s] = [Math.cos(x[0]), Math.sin(x[0])];
  const place = ([px, py, pz]) => [c * px - s * py + x[1], s * px + c * py + x[2], pz + x[3]];
  const rpy = ([r, p, y] = [0, 0, 0]) => {
    // Rz(yaw)·Ry(pitch)·Rx(roll), applied to v.
    return (v) => {
      const v1 = [v[0], Math.cos(r) * v[1] - Math.sin(r) * v[2], Math.sin(r) * v[1] + Math.cos(r) * v[2]];
      const v2 = [Math.cos(p) * v1[0] + Math.sin(p) * v1[2], v1[1], -Math.sin(p) * v1[0] + Math.cos(p) * v1[2]];
      return [Math.cos(y) * v2[0] - Math.sin(y) * v2[1], Math.sin(y) * v2[0] + Math.cos(y) * v2[1], v2[2]];
    };
  };
  const shape = (name) => job.cell.obstacles.find((o) => o.name === name);
  const outline = (name) => drawn.obstacles.find((o) => o.name === name).points;

  // The box: every vertex one of its placed corners, and their extent.
  const bx = shape("fixture").box;
  const turn = rpy(bx.rpy);
  const corners = [...Array(8).keys()].map((k) => {
    const e = [0, 1, 2].map((i) => ((k >> i) & 1 ? 0.5 : -0.5) * bx.size[i]);
    const p = place(turn(e).map((v, i) => v + bx.center[i]));
    return [p[a], p[b]];
  });
  const box = svgPoints(outline("fixture")).map(back);
  assert.ok(near(bbox(box), bbox(corners)), `${id}: the box spans ${bbox(box)}, not ${bbox(corners)}`);
  for (const v of box) assert.ok(corners.some((q) => Math.hypot(q[0] - v[0], q[1] - v[1]) <= 1.5 * tol), `${id}: ${v} is no corner`);
  // The sphere: a circle about its placed centre.
  const sp = shape("ball").sphere;
  const centre = place(sp.center);
  const ball = svgPoints(outline("ball")).map(back);
  assert.ok(ball.length >= 24);
  for (const v of ball) assert.ok(Math.abs(Math.hypot(v[0] - centre[a], v[1] - centre[b]) - sp.radius) <= 1.5 * tol, `${id}: ${v} off the sphere`);
  // The floor: parallel to the top view (a note), crossing the side view as the region below its height.
  const floor = -0.9 + x[3];
  const half = drawn.obstacles.find((o) => o.name === "floor");
  if (b === 1) {
    assert.equal(half, undefined);
    assert.ok(drawn.notes.includes(`floor: z ≤ ${floor.toPrecision(3)} m`), `${id}: ${drawn.notes}`);
  } else {
    assert.ok(half?.half, `${id}: the floor's half-plane`);
    const top = Math.max(...svgPoints(half.points).map(back).map((p) => p[1]));
    assert.ok(Math.abs(top - floor) <= tol, `${id}: the floor's top at ${top}, not ${floor}`);
  }
  // The base region: from above its placed polygon and keep-out polygon; from the side its extent at
  // the allowed heights, moved by δz.
  const flat = (poly) => poly.map(([px, py]) => place([px, py, 0]));
  const region = job.cell.base_region;
  assert.equal(drawn.region.length, 1, id);
  const got = svgPoints(drawn.region[0]).map(back);
  if (b === 1) {
    flat(region.polygon).forEach((p, i) => assert.ok(Math.hypot(got[i][0] - p[0], got[i][1] - p[1]) <= 1.5 * tol, `${id}: region vertex ${i}`));
    const keep = svgPoints(drawn.keepOut[0]).map(back);
    flat(region.exclude[0]).forEach((p, i) => assert.ok(Math.hypot(keep[i][0] - p[0], keep[i][1] - p[1]) <= 1.5 * tol, `${id}: keep-out vertex ${i}`));
  } else {
    const xs = flat(region.polygon).map((p) => p[a]);
    assert.ok(near(bbox(got), [Math.min(...xs), Math.max(...xs), region.z[0] + x[3], region.z[1] + x[3]]), `${id}: region ${bbox(got)}`);
  }
  // The base's column (radius 0.12, 0.6 long, its centre 0.4 below the origin).
  assert.equal(drawn.base.length, 1, id);
  const column = bbox(svgPoints(drawn.base[0]).map(back));
  assert.ok(near(column, b === 1 ? [-0.12, 0.12, -0.12, 0.12] : [-0.12, 0.12, -0.7, -0.1]), `${id}: the base's column ${column}`);
  return drawn;
}

test("a cell job's path views draw its obstacles, base region and base where the placement puts them", async () => {
  const exp3 = JSON.parse(readFileSync(join(ROOT, "examples/experiment3.json"), "utf8"));
  const job = {
    ...exp3,
    robot: await pumaWithGeometry(open.base),
    k: [0.5],
    optimizer: { max_cycles: 1, max_evaluations: 300, restarts: 0, seed: 1 },
    cell: {
      obstacles: [
        { name: "fixture", box: { size: [0.3, 0.2, 0.25], center: [0.75, -0.1, -0.3], rpy: [0.2, 0, 0.4] } },
        { name: "ball", sphere: { center: [0.6, 0.45, 0.2], radius: 0.08 } },
        { name: "floor", halfspace: { normal: [0, 0, 1], offset: -0.9 } },
      ],
      base_contacts: ["floor"],
      base_region: { polygon: [[-0.5, -0.5], [0.3, -0.5], [0.3, 0.5], [-0.5, 0.5]], exclude: [[[0.15, -0.1], [0.25, -0.1], [0.25, 0.1], [0.15, 0.1]]], z: [-0.2, 0.2] },
    },
  };
  const { status, data: sub } = await api(open.base, "POST", "/v1/jobs", job);
  assert.equal(status, 202, JSON.stringify(sub));
  const b = await browser(open.base);
  const { page } = b;
  await page.goto(`${open.base}/console/#/jobs/${sub.id}`);
  await page.waitForSelector("#path-side polygon.base-shape", { timeout: WAIT });
  const done = (await api(open.base, "GET", `/v1/jobs/${sub.id}`)).data;
  const x = done.result.best.placement;
  const at = (await api(open.base, "POST", `/v1/evaluate?placement=${x.join(",")}`, job)).data;
  const targets = at.samples.map((s) => s.target);
  await checkCellView(page, "path-top", [0, 1], job, x, targets);
  const side = await checkCellView(page, "path-side", [0, 2], job, x, targets);
  // The closest pair the report names, under the side view.
  const least = at.samples.reduce((m, s) => (s.clearance < m.clearance ? s : m));
  assert.ok(side.notes.some((n) => n.startsWith(`closest: ${least.closest.link} – ${least.closest.other}, `)), `${side.notes}`);
  await shot(page, "result-cell");
  for (const id of ["path-top", "path-side"]) await page.locator(`#${id}`).screenshot({ path: `${SHOTS}/result-cell-${id}.png` });

  // The study page's evaluation draws the same cell at the initial placement (a turned one: the task's
  // x is constant, so that the path alone would not fix the top view's scale).
  const study = { ...job, initial: [0.3, 0.05, -0.1, 0.02] };
  await page.goto(`${open.base}/console/#/new`);
  await page.waitForSelector("#study");
  await page.setInputFiles("#upload", { name: "cell.json", mimeType: "application/json", buffer: Buffer.from(JSON.stringify(study)) });
  await page.locator("#study-message").filter({ hasText: "Loaded cell.json" }).waitFor();
  await page.click("#evaluate");
  await page.waitForSelector("#eval-top polygon.obstacle");
  const initial = (await api(open.base, "POST", "/v1/evaluate", study)).data;
  await checkCellView(page, "eval-top", [0, 1], job, study.initial, initial.samples.map((s) => s.target));
  await checkCellView(page, "eval-side", [0, 2], job, study.initial, initial.samples.map((s) => s.target));
  await page.locator("#evaluation-result").scrollIntoViewIfNeeded();
  await shot(page, "evaluate-cell");
  await page.locator("#eval-side").screenshot({ path: `${SHOTS}/evaluate-cell-side.png` });
  b.check();
  await b.close();

  // At a phone's width the views stay within the screen.
  const phone = await browser(open.base, { width: 390, height: 844 });
  await phone.page.goto(`${open.base}/console/#/jobs/${sub.id}`);
  await phone.page.waitForSelector("#path-side polygon.base-shape", { timeout: WAIT });
  assert.ok((await phone.page.evaluate(() => document.documentElement.scrollWidth)) <= 390);
  await checkCellView(phone.page, "path-top", [0, 1], job, x, targets);
  await shot(phone.page, "phone-result-cell");
  await phone.page.locator("#path-top").screenshot({ path: `${SHOTS}/phone-result-cell-path-top.png` });
  phone.check();
  await phone.close();
});

test("an expired event-stream ticket is replaced when the stream reconnects, without gap or duplicate", async () => {
  const key = "console-ticket-" + "0123456789abcdef0123";
  // Tickets that open streams for one second: the stream the page opened stays open, and after the
  // restart the browser's own reconnect (with the old ticket) is refused, so the page must ask again.
  const server = await startServer({ keys: { planner: key }, flags: ["--workers", "1", "--ticket-ttl", "1s"] });
  try {
    const exp3 = JSON.parse(readFileSync(join(ROOT, "examples/experiment3.json"), "utf8"));
    exp3.task.samples = 540;
    exp3.k = LONG_K;
    exp3.optimizer = { patience: 1000, max_cycles: 10000, seed: 7 };
    const { data: sub } = await api(server.base, "POST", "/v1/jobs", exp3, key);
    const b = await browser(server.base, { allowNetworkErrors: true, expectHttp: [401] });
    const { page, requests } = b;
    await page.addInitScript((k) => sessionStorage.setItem("taskplace.apiKey", k), key);
    const points = () => page.evaluate(() => Number(document.querySelector("#live-chart")?.dataset.points || 0));
    await page.goto(`${server.base}/console/#/jobs/${sub.id}`);
    await page.waitForFunction(() => Number(document.querySelector("#live-chart")?.dataset.points || 0) > 3, null, { timeout: WAIT });
    // Past the ticket's lifetime the open stream still delivers.
    await new Promise((r) => setTimeout(r, 2500));
    const live = await points();
    await page.waitForFunction((n) => Number(document.querySelector("#live-chart")?.dataset.points || 0) > n, live, { timeout: WAIT });
    const tickets = () => requests.filter((u) => u.endsWith(`/v1/jobs/${sub.id}/events/ticket`)).length;
    assert.equal(tickets(), 1, "one ticket while the stream stayed open");

    await server.restart();
    const before = await points();
    await page.waitForFunction((n) => Number(document.querySelector("#live-chart")?.dataset.points || 0) > n, before, { timeout: WAIT });
    assert.ok(tickets() >= 2, `a new ticket after the restart (${tickets()} asked)`);
    const streams = requests.filter((u) => u.includes(`/v1/jobs/${sub.id}/events?ticket=`));
    assert.ok(new Set(streams.map((u) => new URL(u).searchParams.get("ticket"))).size >= 2, "the stream reopened with the new ticket");
    assert.ok(streams.some((u) => /[?&]after=\d+/.test(u)), "reopened from the last event it had");

    // Let it finish quickly: cancel with the key, then check what the chart holds.
    const c = await fetch(`${server.base}/v1/jobs/${sub.id}`, { method: "DELETE", headers: { authorization: `Bearer ${key}` } });
    assert.ok(c.ok, `cancel: ${c.status}`);
    await page.waitForFunction(() => document.querySelector("#job-status")?.textContent === "cancelled", null, { timeout: WAIT });
    const keys = await page.$$eval("#live-chart circle.pt", (cs) => cs.map((c) => c.dataset.key));
    assert.equal(new Set(keys).size, keys.length, "a point drawn twice");
    const its = (await allEvents(server.base, sub.id, key)).filter((e) => e.event === "iteration" && e.data.phase !== "feasibility");
    assert.deepEqual(new Set(keys), new Set(its.map((e) => `${e.data.k_index}:${e.data.step}`)), "every event once, none missing");
    const leaks = requests.filter((u) => u.includes(key) || decodeURIComponent(u).includes(key));
    assert.deepEqual(leaks, [], "URLs with the key");
    b.check();
    await b.close();
  } finally {
    await server.stop();
  }
});

test("the study form's orientation, limits and cell: an uploaded cell job round-trips, and the server's errors land at their fields", async () => {
  const b = await browser(open.base, { expectHttp: [422] });
  const { page } = b;
  const cellJob = JSON.parse(readFileSync(join(ROOT, "examples/ur10e-cell.json"), "utf8"));
  await page.goto(`${open.base}/console/#/new`);
  await page.waitForSelector("#study");
  await page.setInputFiles("#upload", join(ROOT, "examples/ur10e-cell.json"));
  await page.locator("#study-message").filter({ hasText: "Loaded ur10e-cell.json" }).waitFor();
  // The fields show the job's constraints ...
  assert.equal(await page.inputValue("#orientation-mode"), "axis");
  assert.equal(await page.inputValue("#orientation-tolerance"), String(cellJob.task.orientation.tolerance_deg));
  assert.ok(await page.isChecked("#cell-on"));
  assert.equal(await page.locator("#obstacles tr").count(), cellJob.cell.obstacles.length);
  assert.equal(await page.inputValue("#cell-clearance"), String(cellJob.cell.clearance));
  // ... and send them back as they were.
  const evaluate = async () => {
    const sent = page.waitForRequest((r) => r.url().endsWith("/v1/evaluate") && r.method() === "POST");
    await page.click("#evaluate");
    return (await sent).postDataJSON();
  };
  let body = await evaluate();
  assert.deepEqual(body.cell, cellJob.cell);
  assert.deepEqual(body.task.orientation, cellJob.task.orientation);
  assert.equal(body.limits, undefined);
  await page.waitForSelector("#evaluation-result", { timeout: WAIT });
  await page.locator("#constraints").screenshot({ path: `${SHOTS}/new-study-constraints.png` });
  // A bad obstacle size: the server's error at the obstacles table.
  await page.locator("#obstacles tr").nth(0).locator(".obstacle-size").fill("0.4, -0.6, 0.7");
  await evaluate();
  await page.waitForSelector('#study [data-error-for="cell.obstacles[0].box.size[1]"]', { timeout: WAIT });
  await page.locator("#obstacles tr").nth(0).locator(".obstacle-size").fill("0.4, 0.6, 0.7");
  // A tolerance out of range: at the tolerance field.
  await page.fill("#orientation-tolerance", "200");
  await evaluate();
  await page.waitForSelector('#study [data-error-for="task.orientation.tolerance_deg"]', { timeout: WAIT });
  await page.fill("#orientation-tolerance", "5");
  // No orientation, no cell, and a speed limit on a robot that has none: at the switch.
  await page.selectOption("#orientation-mode", "");
  await page.setChecked("#cell-on", false);
  assert.ok(await page.locator("#cell-fields").isHidden());
  await page.selectOption("#robot", "puma560");
  await page.setChecked("#limits-velocity", true);
  body = await evaluate();
  assert.equal(body.task.orientation, undefined);
  assert.equal(body.cell, undefined);
  assert.deepEqual(body.limits, { velocity: true, effort: false });
  await page.waitForSelector('#study [data-error-for="limits.velocity"]', { timeout: WAIT });
  b.check();
  await b.close();
});

test("compare: candidates from the catalogue are ranked, and the arm that cannot reach says why", async () => {
  const b = await browser(open.base);
  const { page } = b;
  await page.goto(`${open.base}/console/#/compare`);
  await page.waitForSelector("#compare-form");
  // A line 1.6 m long: the UR10e reaches it, the UR3e (0.5 m) never does.
  const job = {
    task: { points: [[0, -0.8, 0.5, 0.3], [2, 0, 0.5, 0.3], [4, 0.8, 0.5, 0.3]], samples: 13 },
    epsilon: 0.001,
    k: [0.5],
    optimizer: { max_cycles: 1, max_evaluations: 2000, seed: 2 },
  };
  await page.fill("#compare-job", JSON.stringify(job));
  for (const r of ["ur5e", "ur10e", "ur3e"]) await page.setChecked(`[data-robot="${r}"]`, r !== "ur5e");
  await page.click("#compare-submit");
  await page.waitForSelector("#study-table tbody tr", { timeout: WAIT });
  const rows = await page.$$eval("#study-table tbody tr[data-robot]", (trs) => trs.map((tr) => ({ robot: tr.dataset.robot, cells: [...tr.cells].map((c) => c.textContent) })));
  assert.deepEqual(rows.map((r) => r.robot), ["ur10e", "ur3e"]);
  assert.equal(rows[0].cells[0], "1");
  assert.match(await page.textContent('#study-table tr.reason-row[data-for="ur3e"]'), /not placed \(infeasible everywhere\): .*no placement/);
  assert.equal(await page.locator("#study-table tr.reason-row").count(), 1, "only the candidate not placed has a reason");
  // The numbers are the API's: the energy cell shows the study's own figure.
  const id = decodeURIComponent(page.url().split("#/studies/")[1]);
  const study = (await api(open.base, "GET", `/v1/studies/${id}`)).data;
  assert.equal(study.status, "succeeded");
  const energy = study.result.ranking[0].figures.energy;
  assert.equal(Number(rows[0].cells[2]), Number(energy.toPrecision(4)));
  assert.equal(await page.locator('#study-scatter circle[data-robot="ur10e"]').count(), 1);
  assert.ok((await page.locator('#study-bars rect[data-robot="ur10e"]').count()) >= 4, "a bar per figure");
  assert.equal(await page.textContent("#study-status"), "succeeded");
  // No value is shown as JavaScript's null or undefined, and every column of the candidates' table has
  // its heading.
  assert.doesNotMatch(await page.evaluate(() => document.body.innerText), /\b(null|undefined|NaN)\b/);
  const widths = await page.$$eval("#study-candidates", (b) => [b[0].closest("table").tHead.rows[0].cells.length, b[0].rows[0].cells.length]);
  assert.equal(widths[0], widths[1], "a heading per column");
  // Each candidate links to its job's page.
  await page.click('#study-candidates tr[data-candidate="1"] a');
  await page.waitForSelector("#per-k", { timeout: WAIT });
  assert.match(page.url(), new RegExp(`#/jobs/${study.candidates[1].job}$`));
  await page.goBack();
  await page.waitForSelector("#study-table");
  await shot(page, "compare");
  b.check();
  await b.close();
});

test("compare: a job's document loads into the form, and a robot of your own and JSON candidates join the catalogue's", async () => {
  const b = await browser(open.base, { expectHttp: [422] });
  const { page } = b;
  const line = {
    robot: "ur10e",
    task: { points: [[0, -0.3, 0.5, 0.3], [2, 0, 0.5, 0.3], [4, 0.3, 0.5, 0.3]], samples: 11 },
    epsilon: 0.001,
    k: [0.5],
    optimizer: { max_cycles: 1, max_evaluations: 1500, seed: 3 },
  };
  const earlier = (await api(open.base, "POST", "/v1/jobs", line)).data.id;
  // The UR10e's own document under another name, pasted on the Robots page.
  const ur10e = (await api(open.base, "GET", "/v1/robots/ur10e")).data;
  await page.goto(`${open.base}/console/#/robots`);
  await page.fill("#robot-json", JSON.stringify({ ...ur10e, name: "my-ur10e" }));
  await page.click("#robot-json-show");
  await page.goto(`${open.base}/console/#/compare`);
  await page.waitForSelector("#compare-form");
  await page.selectOption("#compare-from-job", earlier);
  await page.waitForFunction(() => document.querySelector("#compare-job").value.includes('"max_evaluations": 1500'), null, { timeout: WAIT });
  const loaded = JSON.parse(await page.inputValue("#compare-job"));
  assert.equal(loaded.robot, undefined, "the job's robot is left out");
  assert.deepEqual(loaded.task.points, line.task.points);
  for (const el of await page.$$("#candidates input:checked")) await el.setChecked(false);
  await page.setChecked('[data-own="true"]', true);
  // Not a list: named at the field before anything is sent.
  await page.fill("#compare-more", '{"robot": "ur10e"}');
  await page.click("#compare-submit");
  await page.waitForSelector('#compare-form [data-error-for="candidates"]');
  // A candidate the server refuses: its message at the field.
  await page.fill("#compare-more", '[{"robot": "ur10e", "mount": "sideways"}]');
  await page.click("#compare-submit");
  await page.waitForSelector('#compare-form [data-error-for="candidates[1].mount"]', { timeout: WAIT });
  // The same arm on the floor written as a pose: the same placement as the pasted copy on the floor; and
  // once more on a raised, turned pedestal.
  const pedestal = { rpy: [0, 0, 0.5], xyz: [0.1, 0, 0.3] };
  await page.fill("#compare-more", JSON.stringify([{ robot: "ur10e", mount: { rpy: [0, 0, 0], xyz: [0, 0, 0] } }, { robot: "ur10e", mount: pedestal }]));
  await page.click("#compare-submit");
  await page.waitForSelector("#study-table tbody tr[data-robot]", { timeout: WAIT });
  const id = decodeURIComponent(page.url().split("#/studies/")[1]);
  const study = (await api(open.base, "GET", `/v1/studies/${id}`)).data;
  assert.deepEqual(study.candidates.map((c) => c.robot), ["my-ur10e", "ur10e", "ur10e"]);
  assert.equal(study.spec.candidates[0].robot.name, "my-ur10e", "the pasted model goes inline");
  const ranking = study.result.ranking;
  assert.ok(ranking.every((c) => c.feasible), JSON.stringify(study.result));
  const onFloor = ranking.filter((c) => !c.mount || c.mount.xyz?.[2] === 0);
  assert.equal(onFloor.length, 2, JSON.stringify(ranking.map((c) => c.mount)));
  assert.deepEqual(onFloor[0].figures, onFloor[1].figures, "one arm, one mount: the same figures");
  // The pedestal's candidate in 3D: the page's kinematics, with the mount, puts the tool where the
  // server's evaluation of that candidate's job puts it.
  const raised = ranking.findIndex((c) => c.mount?.xyz?.[2] === 0.3);
  await page.locator("#study-table button.show-arm").nth(raised).click();
  await page.waitForSelector("#study-view3d[data-frames]", { timeout: WAIT });
  const spec = (await api(open.base, "GET", `/v1/jobs/${ranking[raised].job}`)).data.spec;
  assert.deepEqual(spec.mount, pedestal);
  const at = (await api(open.base, "POST", `/v1/evaluate?placement=${ranking[raised].best.placement.join(",")}`, spec)).data;
  await checkKinematics(page, "study-view3d", at);
  const px = await canvasPixels(page, "#study-view3d");
  assert.ok(px.off > 0.03 * px.total, `${px.off} of ${px.total} pixels drawn`);
  b.check();
  await b.close();
});

test("the pages work at a phone's width (390 px)", async () => {
  const b = await browser(open.base, { width: 390, height: 844 });
  const { page } = b;
  const { data } = await api(open.base, "GET", "/v1/jobs?status=succeeded&limit=1");
  const studies = (await api(open.base, "GET", "/v1/studies?limit=1")).data.studies;
  for (const [hash, name, sel] of [
    ["#/new", "phone-new-study", "#study"],
    ["#/compare", "phone-compare", "#compare-form"],
    [`#/studies/${studies[0].id}`, "phone-study", "#study-table"],
    [`#/jobs/${data.jobs[0].id}`, "phone-result", "#per-k"],
    ["#/jobs", "phone-jobs", "#jobs"],
  ]) {
    await page.goto(`${open.base}/console/${hash}`);
    await page.waitForSelector(sel, { timeout: WAIT });
    // Nothing wider than the screen but the tables, which scroll in their own box.
    const wide = await page.evaluate(() => document.documentElement.scrollWidth);
    assert.ok(wide <= 390, `${name}: the page is ${wide} px wide`);
    await shot(page, name);
  }
  b.check();
  await b.close();
});

// The 3D view and the joint charts. The view's background colour (view3d.js), which a blank canvas shows
// everywhere.
const BACKGROUND = [0xf4, 0xf6, 0xf8];

/** Submit a job and wait until it is finished; returns the job document. */
async function finishedJob(base, spec) {
  const { status, data } = await api(base, "POST", "/v1/jobs", spec);
  assert.equal(status, 202, JSON.stringify(data));
  const deadline = Date.now() + WAIT;
  for (;;) {
    const job = (await api(base, "GET", `/v1/jobs/${data.id}`)).data;
    if (["succeeded", "failed", "cancelled"].includes(job.status)) return job;
    assert.ok(Date.now() < deadline, `job ${data.id} still ${job.status}`);
    await new Promise((r) => setTimeout(r, 200));
  }
}

/**
 * The canvas of the view `sel` as the page drew it: how many pixels differ from the background, and a
 * coarse picture (48 × 32 grey levels) to compare two frames by.
 */
async function canvasPixels(page, sel) {
  return page.evaluate(([s, bg]) => {
    const c = document.querySelector(`${s} canvas`);
    const t = document.createElement("canvas");
    [t.width, t.height] = [c.width, c.height];
    const g = t.getContext("2d");
    g.drawImage(c, 0, 0);
    const d = g.getImageData(0, 0, t.width, t.height).data;
    let off = 0;
    for (let i = 0; i < d.length; i += 4) if (Math.abs(d[i] - bg[0]) + Math.abs(d[i + 1] - bg[1]) + Math.abs(d[i + 2] - bg[2]) > 24) off++;
    const small = document.createElement("canvas");
    [small.width, small.height] = [48, 32];
    const sg = small.getContext("2d");
    sg.drawImage(c, 0, 0, 48, 32);
    const sd = sg.getImageData(0, 0, 48, 32).data;
    const grey = [];
    for (let i = 0; i < sd.length; i += 4) grey.push(Math.round((sd[i] + sd[i + 1] + sd[i + 2]) / 3));
    return { off, total: d.length / 4, grey };
  }, [sel, BACKGROUND]);
}

/** How many cells of two coarse pictures differ by more than a few grey levels. */
const changed = (a, b) => a.grey.filter((v, i) => Math.abs(v - b.grey[i]) > 8).length;

/** Move the view's slider to sample i, as a person drags it (an `input` event). */
async function scrub(page, id, i) {
  await page.evaluate(([id, i]) => {
    const s = document.getElementById(`${id}-slider`);
    s.value = String(i);
    s.dispatchEvent(new Event("input", { bubbles: true }));
  }, [id, i]);
  await page.waitForFunction(([id, i]) => document.getElementById(id)?.dataset.sample === String(i), [id, i]);
}

/**
 * The page's own forward kinematics (`data-fk`, `data-fk-axis` of view `id`) puts the tool point on the
 * server's placed target and the tool axis on the server's reached axis, at every sample.
 */
async function checkKinematics(page, id, report) {
  const fk = JSON.parse(await page.getAttribute(`#${id}`, "data-fk"));
  const axes = JSON.parse(await page.getAttribute(`#${id}`, "data-fk-axis"));
  assert.equal(fk.length, report.samples.length, `${id}: a point per sample`);
  report.samples.forEach((s, i) => {
    // The server's `ik_error` is the distance its tool point stands from the target: 0 to rounding where
    // the path is followed, the whole miss where it is not.
    const err = Math.hypot(...fk[i].map((v, k) => v - s.target[k]));
    assert.ok(Math.abs(err - s.ik_error) <= 1e-6, `${id}: sample ${i}: the page's tool point is ${err} m from the target, the server's ${s.ik_error} m`);
    if (s.tool_axis) assert.ok(Math.hypot(...axes[i].map((v, k) => v - s.tool_axis[k])) <= 1e-6, `${id}: sample ${i}: tool axis ${axes[i]} vs ${s.tool_axis}`);
  });
}

/**
 * A joint chart follows its data: the curve fills at least a quarter of the plot's height where the data
 * spans a thousandth of the largest limit or more (less is drawn flat); each of the robot's limits is
 * stated once, as a dashed line where it lies within the data's range widened by the range's own span
 * (that thousandth at least), else as a label at the edge; every line is inside the plot.
 */
async function checkJointChart(page, id, values, limits, what) {
  const c = await page.$eval(`#${id}`, (svg) => {
    const plot = svg.querySelector("g.axes rect").getBBox();
    const curve = svg.querySelector("g.series polyline").getBBox();
    return {
      plot: { y0: plot.y, y1: plot.y + plot.height },
      curve: { y0: curve.y, y1: curve.y + curve.height },
      lines: [...svg.querySelectorAll("line.limit")].map((l) => ({ v: Number(l.dataset.limit), y: Number(l.getAttribute("y1")) })),
      off: [...svg.querySelectorAll("text.limit-off")].map((t) => ({ vs: t.dataset.limit.split(",").map(Number), text: t.textContent })),
    };
  });
  const lo = Math.min(...values);
  const hi = Math.max(...values);
  const drawn = c.lines.map((l) => l.v);
  const stated = c.off.flatMap((o) => o.vs);
  assert.deepEqual([...drawn, ...stated].sort((a, b) => a - b), [...limits].sort((a, b) => a - b), `${what}: each limit once (${JSON.stringify(c)})`);
  const least = limits.length ? 1e-3 * Math.max(...limits.map(Math.abs)) : 0;
  const span = Math.max(hi - lo, least);
  for (const v of drawn) assert.ok(v >= lo - span && v <= hi + span, `${what}: limit ${v} drawn, the data spans [${lo}, ${hi}]`);
  for (const v of stated) assert.ok(v < lo - span || v > hi + span, `${what}: limit ${v} left off, the data spans [${lo}, ${hi}]`);
  const h = c.plot.y1 - c.plot.y0;
  const fill = c.curve.y1 - c.curve.y0;
  if (hi - lo >= least && hi - lo > 1e-9) assert.ok(fill >= 0.25 * h, `${what}: the curve fills ${fill} of the plot's ${h}`);
  // Less than the least span is drawn flat, not its rounding noise blown up.
  else if (least > 0) assert.ok(fill <= (h * (hi - lo)) / least + 1, `${what}: [${lo}, ${hi}] fills ${fill} of ${h}`);
  for (const l of c.lines) assert.ok(l.y >= c.plot.y0 - 1e-6 && l.y <= c.plot.y1 + 1e-6, `${what}: limit ${l.v} drawn outside the plot`);
  for (const o of c.off) assert.match(o.text, /off the chart/, what);
}

test("the 3D view follows the path with the arm where the server puts it, for a URDF and a DH robot, with the joints against their limits", async () => {
  const glue = JSON.parse(readFileSync(join(ROOT, "examples/ur5e-glue-bead.json"), "utf8"));
  const ur5e = (await api(open.base, "GET", "/v1/robots/ur5e")).data;
  // The Puma without its collision shapes: drawn as capsules between its joint origins.
  const puma = (await api(open.base, "GET", "/v1/robots/puma560")).data;
  const bare = { ...puma, name: "puma-bare", joints: puma.joints.map(({ collision, link, ...j }) => j) };
  delete bare.base_collision;
  delete bare.collision_ignore;
  const exp3 = JSON.parse(readFileSync(join(ROOT, "examples/experiment3.json"), "utf8"));
  const dh = { ...exp3, robot: bare, k: [0.5], optimizer: { max_cycles: 1, max_evaluations: 400, restarts: 0, seed: 3 } };

  const b = await browser(open.base);
  const { page } = b;
  for (const [name, spec, robot] of [["ur5e-glue-bead", glue, ur5e], ["puma560-dh", dh, bare]]) {
    const job = await finishedJob(open.base, spec);
    assert.equal(job.status, "succeeded", name);
    const x = job.result.best.placement;
    const at = (await api(open.base, "POST", `/v1/evaluate?placement=${x.join(",")}`, spec)).data;
    await page.goto(`${open.base}/console/#/jobs/${job.id}`);
    await page.waitForSelector("#view3d[data-frames]", { timeout: WAIT });
    assert.equal(await page.getAttribute("#view3d", "data-webgl"), "2");
    await checkKinematics(page, "view3d", at);
    // Not blank, and the arm moves with the slider.
    const first = await canvasPixels(page, "#view3d");
    assert.ok(first.off > 0.03 * first.total, `${name}: ${first.off} of ${first.total} pixels drawn`);
    const last = at.samples.length - 1;
    await scrub(page, "view3d", last);
    const end = await canvasPixels(page, "#view3d");
    assert.ok(changed(first, end) >= 3, `${name}: the picture did not change with the slider`);
    assert.match(await page.textContent("#view3d-time"), new RegExp(`sample ${last + 1} of ${at.samples.length}`));
    // The joint charts: three per joint and the power; each with the robot's limits, and its cursor at
    // the slider's time.
    const n = robot.joints.length;
    assert.equal(await page.locator("#joints svg.chart").count(), 3 * n + 1, name);
    for (let j = 0; j < n; j++) {
      const jt = robot.joints[j];
      for (const [key, limits] of [
        ["q", jt.limits || []],
        ["qd", jt.velocity ? [-jt.velocity, jt.velocity] : []],
        ["tau", jt.effort ? [-jt.effort, jt.effort] : []],
      ]) {
        const values = job.result.best.trajectory.map((s) => s[key][j]);
        await checkJointChart(page, `joints-${key}-${j + 1}`, values, limits, `${name}: ${key}${j + 1}`);
      }
    }
    const tEnd = job.result.best.trajectory[last].t;
    assert.equal(Number(await page.getAttribute("#joints-tau-1", "data-t")), tEnd);
    // Pointing at a chart shows the value of the nearest sample.
    const chart = page.locator("#joints-tau-2");
    await chart.scrollIntoViewIfNeeded();
    const box = await chart.boundingBox();
    await page.mouse.move(box.x + box.width * 0.5, box.y + box.height * 0.5);
    const k = Number(await chart.getAttribute("data-hover"));
    const want = job.result.best.trajectory[k].tau[1];
    assert.ok(Number.isInteger(k), name);
    assert.match(await chart.locator("text.readout").textContent(), /^t .* s: /);
    const shown = Number((await chart.locator("text.readout").textContent()).split(": ")[1]);
    assert.ok(Math.abs(shown - want) <= 1e-3 * Math.max(1, Math.abs(want)), `${name}: hover shows ${shown}, τ2 is ${want}`);
    // The power chart is Σ τ·q̇ at the hovered sample.
    const power = page.locator("#joints-power");
    await power.scrollIntoViewIfNeeded();
    const pbox = await power.boundingBox();
    await page.mouse.move(pbox.x + pbox.width * 0.4, pbox.y + pbox.height * 0.5);
    const pk = Number(await power.getAttribute("data-hover"));
    const s = job.result.best.trajectory[pk];
    const pw = s.tau.reduce((sum, t, i) => sum + t * s.qd[i], 0);
    const pShown = Number((await power.locator("text.readout").textContent()).split(": ")[1]);
    assert.ok(Math.abs(pShown - pw) <= 1e-3 * Math.max(1e-3, Math.abs(pw)), `${name}: power ${pShown} vs ${pw}`);
    if (name === "ur5e-glue-bead") {
      await scrub(page, "view3d", 15);
      await page.locator("#view3d").scrollIntoViewIfNeeded();
      await page.locator("#view3d").screenshot({ path: `${SHOTS}/view3d-ur5e-glue-bead.png` });
      // Play at 4× runs through the path in real time: the samples' 6 s in about 1.5 s.
      await scrub(page, "view3d", 0);
      await page.selectOption("#view3d-speed", "4");
      const started = Date.now();
      await page.click("#view3d-play");
      await page.waitForFunction((i) => document.getElementById("view3d").dataset.sample === String(i) && document.getElementById("view3d-play").textContent === "Play", last, { timeout: WAIT });
      const took = (Date.now() - started) / 1000;
      assert.ok(took >= 0.9 * (tEnd / 4) && took < 10, `4× play took ${took} s`);
      // The presets turn the camera: the top view differs from the front view.
      await page.click('#view3d [data-view="top"]');
      const top = await canvasPixels(page, "#view3d");
      await page.click('#view3d [data-view="front"]');
      const front = await canvasPixels(page, "#view3d");
      assert.ok(changed(top, front) >= 3, "top and front views look the same");
      await scrub(page, "view3d", 15);
      await page.locator("#view3d").scrollIntoViewIfNeeded();
      await page.locator('#view3d [data-view="side"]').click();
      await page.click("#view3d-follow");
      await page.locator("#view3d").screenshot({ path: `${SHOTS}/view3d-ur5e-glue-bead-side.png` });
      await page.locator("#joints").screenshot({ path: `${SHOTS}/joints-ur5e-glue-bead.png` });
    } else {
      await page.locator("#view3d").screenshot({ path: `${SHOTS}/view3d-puma560-capsules.png` });
    }
  }
  b.check();
  await b.close();
});

test("the 3D view draws the required tool axis at every sample of an axes job, as the report gives it", async () => {
  // The glue bead with the nozzle tilted 15° toward −x, vertical, 15° toward +y, vertical at its four
  // points: the required axis turns along the path.
  const glue = JSON.parse(readFileSync(join(ROOT, "examples/ur5e-glue-bead.json"), "utf8"));
  const t15 = Math.tan((15 * Math.PI) / 180);
  const axes = [[-t15, 0, -1], [0, 0, -1], [0, t15, -1], [0, 0, -1]];
  const spec = { ...glue, task: { ...glue.task, orientation: { axes, tolerance_deg: 2 } }, k: [0.5], optimizer: { max_cycles: 2, seed: 1 } };
  const job = await finishedJob(open.base, spec);
  assert.equal(job.status, "succeeded", JSON.stringify(job.error));
  const x = job.result.best.placement;
  const at = (await api(open.base, "POST", `/v1/evaluate?placement=${x.join(",")}`, spec)).data;
  // The report's first axis is the task's, turned by β.
  const unit = (v) => v.map((c) => c / Math.hypot(...v));
  const [c, s] = [Math.cos(x[0]), Math.sin(x[0])];
  const a0 = unit(axes[0]);
  const turned = [c * a0[0] - s * a0[1], s * a0[0] + c * a0[1], a0[2]];
  assert.ok(Math.hypot(...turned.map((v, k) => v - at.samples[0].required_axis[k])) < 1e-9, `${at.samples[0].required_axis} vs ${turned}`);
  const b = await browser(open.base);
  const { page } = b;
  await page.goto(`${open.base}/console/#/jobs/${job.id}`);
  await page.waitForSelector("#view3d[data-frames]", { timeout: WAIT });
  await checkKinematics(page, "view3d", at);
  // A stroke at every sample, along the reported required axis.
  const drawn = JSON.parse(await page.getAttribute("#view3d", "data-required-axes"));
  assert.equal(drawn.length, at.samples.length, "a required axis per sample");
  const angle = (u, v) => Math.acos(Math.max(-1, Math.min(1, u.reduce((sum, x, k) => sum + x * v[k], 0) / Math.hypot(...u) / Math.hypot(...v))));
  drawn.forEach((d, i) => assert.ok(angle(d, at.samples[i].required_axis) < 1e-4, `sample ${i}: drawn ${d}, reported ${at.samples[i].required_axis}`));
  const spread = Math.max(...drawn.map((d) => angle(d, drawn[0])));
  assert.ok(spread > (20 * Math.PI) / 180, `the strokes turn by ${spread} rad along the path`);
  // The arrow at the sample shown follows the slider.
  for (const i of [0, 10, at.samples.length - 1]) {
    await scrub(page, "view3d", i);
    const shown = JSON.parse(await page.getAttribute("#view3d", "data-required-shown"));
    assert.ok(angle(shown, at.samples[i].required_axis) < 1e-6, `sample ${i}: arrow ${shown}, reported ${at.samples[i].required_axis}`);
  }
  await scrub(page, "view3d", 8);
  await page.locator("#view3d").scrollIntoViewIfNeeded();
  await page.locator("#view3d").screenshot({ path: `${SHOTS}/view3d-axes.png` });
  b.check();
  await b.close();
});

test("a result page left and opened again gives its WebGL context back: twenty visits, no context lost", async () => {
  const glue = JSON.parse(readFileSync(join(ROOT, "examples/ur5e-glue-bead.json"), "utf8"));
  const job = await finishedJob(open.base, glue);
  const b = await browser(open.base);
  const { page } = b;
  const warnings = [];
  page.on("console", (m) => {
    // What Chromium says when it drops a live context (a view's own release of its context on leaving
    // is three's "Context Lost", which is expected).
    if (/Too many active WebGL contexts/.test(m.text())) warnings.push(m.text());
  });
  // Chromium keeps 16 contexts and drops the oldest beyond: more visits than that.
  for (let i = 0; i < 20; i++) {
    await page.goto(`${open.base}/console/#/jobs`);
    await page.waitForSelector("#jobs");
    await page.goto(`${open.base}/console/#/jobs/${job.id}`);
    await page.waitForSelector("#view3d[data-frames]", { timeout: WAIT });
  }
  assert.deepEqual(warnings, []);
  const px = await canvasPixels(page, "#view3d");
  assert.ok(px.off > 0.03 * px.total, `${px.off} of ${px.total} pixels drawn after twenty visits`);
  b.check();
  await b.close();
});

test("the 3D view of a cell job draws its cell and names the closest pair; a failing sample is red with its violation", async () => {
  const cellJob = JSON.parse(readFileSync(join(ROOT, "examples/ur10e-cell.json"), "utf8"));
  const job = await finishedJob(open.base, cellJob);
  assert.equal(job.status, "succeeded");
  const x = job.result.best.placement;
  const at = (await api(open.base, "POST", `/v1/evaluate?placement=${x.join(",")}`, cellJob)).data;
  const b = await browser(open.base);
  const { page } = b;
  await page.goto(`${open.base}/console/#/jobs/${job.id}`);
  await page.waitForSelector("#view3d[data-frames]", { timeout: WAIT });
  await checkKinematics(page, "view3d", at);
  // At the sample of least clearance the note names its pair and distance, and the cell's clearance.
  const least = at.samples.reduce((m, s, i) => (s.clearance < at.samples[m].clearance ? i : m), 0);
  await scrub(page, "view3d", least);
  const c = at.samples[least].closest;
  assert.equal(await page.textContent("#view3d-note"), `closest: ${c.link} – ${c.other}, ${c.distance.toPrecision(3)} m (clearance ${cellJob.cell.clearance.toPrecision(3)} m)`);
  // The segment between the pair's closest points, where the report puts them, as long as the distance.
  const want = at.samples[least].closest_points;
  assert.ok(want, "the report gives the closest points");
  const seg = JSON.parse(await page.getAttribute("#view3d", "data-closest-points"));
  seg.forEach((p, k) => assert.ok(Math.hypot(...p.map((v, j) => v - want[k][j])) < 1e-6, `end ${k}: drawn ${p}, reported ${want[k]}`));
  assert.ok(Math.abs(Math.hypot(...seg[0].map((v, j) => v - seg[1][j])) - Math.abs(c.distance)) < 1e-6, "the segment is as long as the distance");
  const pixels = await canvasPixels(page, "#view3d");
  assert.ok(pixels.off > 0.03 * pixels.total);
  await page.locator("#view3d").scrollIntoViewIfNeeded();
  await page.locator("#view3d").screenshot({ path: `${SHOTS}/view3d-cell.png` });

  // The evaluate page: at a placement the glue bead cannot be followed from, the sample shown is red
  // with its violations named, as the report gives them.
  const glue = JSON.parse(readFileSync(join(ROOT, "examples/ur5e-glue-bead.json"), "utf8"));
  const far = { ...glue, initial: [0, 0.5, 0.5, 0.5] };
  const report = (await api(open.base, "POST", "/v1/evaluate", far)).data;
  await page.goto(`${open.base}/console/#/new`);
  await page.waitForSelector("#study");
  await page.setInputFiles("#upload", { name: "far.json", mimeType: "application/json", buffer: Buffer.from(JSON.stringify(far)) });
  await page.locator("#study-message").filter({ hasText: "Loaded far.json" }).waitFor();
  await page.click("#evaluate");
  await page.waitForSelector("#eval-view3d[data-frames]", { timeout: WAIT });
  await checkKinematics(page, "eval-view3d", report);
  const s0 = report.samples[0];
  assert.ok(s0.violations.length > 0);
  const note = await page.textContent("#eval-view3d-note");
  assert.ok(note.startsWith("sample 1 fails: "), note);
  for (const v of s0.violations) assert.ok(note.includes(`${v.value.toPrecision(3)} > ${v.limit.toPrecision(3)}`), note);
  assert.match(await page.getAttribute("#eval-view3d-note", "class"), /\bbad\b/);
  await page.locator("#eval-view3d").scrollIntoViewIfNeeded();
  await page.locator("#eval-view3d").screenshot({ path: `${SHOTS}/view3d-evaluate-fails.png` });
  b.check();
  await b.close();

  // At a phone's width the view fits the screen and still draws.
  const phone = await browser(open.base, { width: 390, height: 844 });
  await phone.page.goto(`${open.base}/console/#/jobs/${job.id}`);
  await phone.page.waitForSelector("#view3d[data-frames]", { timeout: WAIT });
  assert.ok((await phone.page.evaluate(() => document.documentElement.scrollWidth)) <= 390);
  const small = await canvasPixels(phone.page, "#view3d");
  assert.ok(small.off > 0.03 * small.total);
  await phone.page.locator("#view3d").scrollIntoViewIfNeeded();
  await phone.page.locator("#view3d").screenshot({ path: `${SHOTS}/phone-view3d-cell.png` });
  phone.check();
  await phone.close();
});

test("without WebGL 2 the 3D view draws with WebGL 1; without WebGL the page keeps its 2D views", async () => {
  const { data } = await api(open.base, "GET", "/v1/jobs?status=succeeded&limit=1");
  const id = data.jobs[0].id;
  for (const missing of [["webgl2"], ["webgl2", "webgl", "experimental-webgl"]]) {
    const b = await browser(open.base);
    const { page } = b;
    // The browser as one without those contexts.
    await page.addInitScript((names) => {
      const get = HTMLCanvasElement.prototype.getContext;
      HTMLCanvasElement.prototype.getContext = function (kind, ...rest) {
        return names.includes(kind) ? null : get.call(this, kind, ...rest);
      };
    }, missing);
    await page.goto(`${open.base}/console/#/jobs/${id}`);
    await page.waitForSelector("#path-top", { timeout: WAIT });
    if (missing.length === 1) {
      await page.waitForSelector("#view3d[data-frames]");
      assert.equal(await page.getAttribute("#view3d", "data-webgl"), "1");
      const px = await canvasPixels(page, "#view3d");
      assert.ok(px.off > 0.03 * px.total, `WebGL 1: ${px.off} pixels drawn`);
    } else {
      assert.equal(await page.locator("#view3d").count(), 0);
      assert.ok((await page.locator("#joints svg.chart").count()) > 0, "the joint charts need no WebGL");
      // No three.js was even loaded.
      assert.ok(!b.requests.some((u) => u.includes("/vendor/three/")), "three.js loaded without WebGL");
    }
    b.check();
    await b.close();
  }
});

test("the robots page previews a built-in and an imported URDF robot in 3D at home", async () => {
  const b = await browser(open.base);
  const { page } = b;
  await page.goto(`${open.base}/console/#/robots`);
  await page.click('[data-robot="puma560"] [data-preview="puma560"]');
  await page.waitForSelector("#preview-puma560[data-frames]", { timeout: WAIT });
  const puma = await canvasPixels(page, "#preview-puma560");
  assert.ok(puma.off > 0.03 * puma.total, `puma560: ${puma.off} pixels drawn`);
  await page.setInputFiles("#robot-urdf", join(ROOT, "scripts/catalogue/ur5e.urdf"));
  await page.locator("#robot-import-report").filter({ hasText: "Imported ur5e.urdf" }).waitFor();
  await page.click('#pasted-robot [data-preview="ur5e"]');
  await page.waitForSelector("#pasted-robot #preview-ur5e[data-frames]", { timeout: WAIT });
  const ur = await canvasPixels(page, "#pasted-robot #preview-ur5e");
  assert.ok(ur.off > 0.03 * ur.total, `imported ur5e: ${ur.off} pixels drawn`);
  await page.locator("#pasted-robot #preview-ur5e").screenshot({ path: `${SHOTS}/view3d-robot-preview.png` });
  b.check();
  await b.close();
});

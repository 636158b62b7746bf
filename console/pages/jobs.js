// Jobs: the list, newest first, with a status filter and paging (the API's cursor), and the queue at a
// glance (GET /v1/queue). Refreshed every few seconds while shown.

import { api } from "../api.js";
import { h, num } from "../dom.js";

const STATUSES = ["", "queued", "running", "succeeded", "failed", "cancelled"];
const PAGE = 20;

export async function jobsPage() {
  const filter = h("select", { id: "status-filter", "aria-label": "status" }, STATUSES.map((s) => h("option", { value: s }, s || "every status")));
  const queue = h("div", { class: "card", id: "queue" });
  const rows = h("tbody", { id: "jobs-rows" });
  const pager = h("div", { class: "pager" });
  // Cursors of the pages seen, so that "previous" goes back without the API needing one.
  let cursors = [null];
  let page = 0;

  const showQueue = async () => {
    const q = (await api("GET", "/v1/queue")).data;
    queue.replaceChildren(
      h(
        "dl",
        { class: "kv" },
        h("dt", {}, "queued"),
        h("dd", { id: "queue-depth" }, `${q.queued} of at most ${q.queue_capacity}`),
        h("dt", {}, "running"),
        h("dd", { id: "queue-running" }, `${q.running} of at most ${q.max_running} at once`),
        h("dt", {}, "finished"),
        h("dd", {}, `${q.succeeded} succeeded, ${q.failed} failed, ${q.cancelled} cancelled`),
      ),
    );
  };
  const showPage = async () => {
    const params = new URLSearchParams({ limit: String(PAGE) });
    if (filter.value) params.set("status", filter.value);
    if (cursors[page]) params.set("cursor", cursors[page]);
    const list = (await api("GET", `/v1/jobs?${params}`)).data;
    cursors[page + 1] = list.next_cursor || null;
    rows.replaceChildren(
      ...list.jobs.map((j) =>
        h(
          "tr",
          { "data-job": j.id },
          h("td", {}, h("a", { href: `#/jobs/${encodeURIComponent(j.id)}` }, j.id.slice(0, 8))),
          h("td", {}, h("span", { class: `status ${j.status}` }, j.status)),
          h("td", {}, j.created_at.replace("T", " ").slice(0, 19)),
          h("td", { class: "num" }, `${j.progress.k_done}/${j.progress.k_total}`),
          h("td", { class: "num" }, num(j.progress.best_f4)),
          h("td", {}, j.error ? `${j.error.code}: ${j.error.message}`.slice(0, 80) : ""),
        ),
      ),
    );
    if (!list.jobs.length) rows.append(h("tr", {}, h("td", { colspan: 6, class: "muted" }, "No jobs.")));
    pager.replaceChildren(
      h("button", { type: "button", class: "secondary", id: "prev-page", disabled: page === 0, onclick: () => (page--, showPage()) }, "← newer"),
      h("span", { class: "muted" }, `page ${page + 1}`),
      h("button", { type: "button", class: "secondary", id: "next-page", disabled: !list.next_cursor, onclick: () => (page++, showPage()) }, "older →"),
    );
  };
  filter.addEventListener("change", () => {
    cursors = [null];
    page = 0;
    showPage();
  });
  await Promise.all([showQueue(), showPage()]);
  const timer = setInterval(() => {
    showQueue().catch(() => {});
    showPage().catch(() => {});
  }, 3000);
  return {
    node: h(
      "section",
      {},
      h("h1", {}, "Jobs"),
      queue,
      h("div", { class: "actions" }, h("label", { for: "status-filter" }, "Show "), filter),
      h(
        "div",
        { class: "table-wrap card" },
        h("table", { id: "jobs" }, h("thead", {}, h("tr", {}, ["job", "status", "created (UTC)", "k done", "best f4", ""].map((c, i) => h("th", { class: i === 3 || i === 4 ? "num" : null }, c)))), rows),
      ),
      pager,
    ),
    leave: () => clearInterval(timer),
  };
}

// Robots: the built-in ones with their joints and limits, and a robot pasted as JSON (used inline by a
// new study; the server checks it when the study is evaluated or submitted).

import { api } from "../api.js";
import { h, num } from "../dom.js";

export const CUSTOM_ROBOT = "taskplace.customRobot";

export function jointsTable(robot) {
  const deg = (v) => `${num((v * 180) / Math.PI, 4)}°`;
  return h(
    "div",
    { class: "table-wrap" },
    h(
      "table",
      { class: "joints" },
      h("thead", {}, h("tr", {}, ["joint", "type", "a (m)", "α (rad)", "d (m)", "θ", "limits", "mass (kg)"].map((c) => h("th", {}, c)))),
      h(
        "tbody",
        {},
        robot.joints.map((j, i) =>
          h(
            "tr",
            {},
            h("td", {}, String(i + 1)),
            h("td", {}, j.type),
            h("td", { class: "num" }, num(j.a)),
            h("td", { class: "num" }, num(j.alpha)),
            h("td", { class: "num" }, num(j.d)),
            h("td", { class: "num" }, num(j.theta)),
            h(
              "td",
              {},
              j.type === "prismatic"
                ? `${num(j.limits[0])} to ${num(j.limits[1])} m`
                : `${deg(j.limits[0])} to ${deg(j.limits[1])}`,
            ),
            h("td", { class: "num" }, num(j.mass)),
          ),
        ),
      ),
    ),
  );
}

function robotCard(robot, extra) {
  return h(
    "div",
    { class: "card robot", "data-robot": robot.name },
    h("h2", {}, robot.name, ` — ${robot.joints.length} joints`),
    robot.description ? h("p", { class: "muted" }, robot.description) : null,
    jointsTable(robot),
    extra || null,
  );
}

export async function robotsPage() {
  const list = (await api("GET", "/v1/robots")).data.robots;
  const models = await Promise.all(list.map((r) => api("GET", `/v1/robots/${encodeURIComponent(r.name)}`)));
  const pasted = h("div", { id: "pasted-robot" });
  const text = h("textarea", { rows: 8, id: "robot-json", placeholder: '{"name": "my-arm", "convention": "standard", "home": [...], "joints": [...]}' });
  const error = h("div", { class: "error", id: "robot-json-error" });
  const saved = sessionStorage.getItem(CUSTOM_ROBOT);
  if (saved) text.value = saved;
  const show = () => {
    error.textContent = "";
    pasted.replaceChildren();
    if (!text.value.trim()) return;
    let robot;
    try {
      robot = JSON.parse(text.value);
      if (!Array.isArray(robot.joints)) throw new Error("a robot has a `joints` list");
    } catch (e) {
      error.textContent = `Not a robot document: ${e.message}`;
      return;
    }
    sessionStorage.setItem(CUSTOM_ROBOT, text.value);
    pasted.append(
      robotCard(
        { ...robot, name: robot.name || "pasted robot" },
        h("div", { class: "actions" }, h("a", { href: "#/new?robot=custom" }, "Use it in a new study →")),
      ),
    );
  };
  if (saved) show();
  return {
    node: h(
      "section",
      {},
      h("h1", {}, "Robots"),
      ...models.map((m) => robotCard(m.data, h("div", { class: "actions" }, h("a", { href: `#/new?robot=${encodeURIComponent(m.data.name)}` }, `New study with ${m.data.name} →`)))),
      h(
        "div",
        { class: "card" },
        h("h2", {}, "A robot of your own"),
        h("p", { class: "muted" }, "Paste a robot model as JSON (the shape of GET /v1/robots/{name}); a new study can then use it inline."),
        h("div", { class: "field" }, text, error),
        h("div", { class: "actions" }, h("button", { type: "button", id: "robot-json-show", onclick: show }, "Show its joints")),
        pasted,
      ),
    ),
  };
}

// The API key of this tab: set, replace or forget it.

import { apiKey, setApiKey } from "../api.js";
import { h } from "../dom.js";

export async function keyPage() {
  const state = h("p", { id: "key-state" });
  const input = h("input", { type: "password", id: "key-page-input", autocomplete: "off" });
  const show = () => {
    state.textContent = apiKey()
      ? "This tab has an API key (kept in sessionStorage; it goes away with the tab)."
      : "No API key in this tab: a server without keys needs none; one with keys asks for it.";
  };
  show();
  const form = h(
    "form",
    {
      class: "card",
      onsubmit: (e) => {
        e.preventDefault();
        setApiKey(input.value.trim() || null);
        input.value = "";
        show();
      },
    },
    state,
    h("div", { class: "field" }, h("label", { for: "key-page-input" }, "API key"), input),
    h(
      "div",
      { class: "actions" },
      h("button", { type: "submit" }, "Keep this key"),
      h("button", { type: "button", class: "secondary", onclick: () => (setApiKey(null), show()) }, "Forget the key"),
    ),
  );
  return { node: h("section", {}, h("h1", {}, "API key"), form) };
}

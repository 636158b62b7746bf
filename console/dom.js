// Small DOM helpers: elements from code (never from HTML strings, so no markup is ever injected).

/** h("div", {class: "x", onclick: f}, child, "text", …) */
export function h(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith("on") && typeof v === "function") e.addEventListener(k.slice(2), v);
    else if (k === "value") e.value = v;
    else if (k === "checked") e.checked = !!v;
    else e.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) if (c !== null && c !== undefined && c !== false) e.append(c);
  return e;
}

/** A number for a table: `digits` significant digits, exponent form for the very large and small. */
export function num(v, digits = 4) {
  if (v === null || v === undefined || !Number.isFinite(v)) return "–";
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-4 || a >= 1e6)) return v.toExponential(digits - 1);
  return a >= 1000 ? v.toFixed(1) : v.toPrecision(digits);
}

/** A placement [β, δx, δy, δz] (rad, m). */
export function placementText(p) {
  if (!p) return "–";
  return `β ${num(p[0])} rad, δ (${num(p[1])}, ${num(p[2])}, ${num(p[3])}) m`;
}

/** Offer `blob` as a file download. */
export function download(name, blob) {
  const url = URL.createObjectURL(blob);
  const a = h("a", { href: url, download: name });
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
}

/**
 * Show a server validation error next to the field it names. Elements with `data-field` name paths of
 * the job document (`epsilon`, `task.points`, `task.points[2][0]`, …); the one whose path is the longest
 * prefix of the error's field gets it, and its `.field` block shows the message.
 */
export function showFieldError(form, field, message) {
  let best = null;
  for (const e of form.querySelectorAll("[data-field]")) {
    const f = e.dataset.field;
    const hit = field === f || field.startsWith(f + ".") || field.startsWith(f + "[");
    if (hit && (!best || f.length > best.dataset.field.length)) best = e;
  }
  const target = best || form.querySelector("[data-field-default]");
  if (!target) return null;
  target.classList.add("invalid");
  target.setAttribute("aria-invalid", "true");
  const block = target.closest(".field") || target;
  const slot = block.querySelector(".error") || block.appendChild(h("div", { class: "error" }));
  slot.textContent = `${field}: ${message}`;
  slot.dataset.errorFor = field;
  return slot;
}

export function clearFieldErrors(form) {
  for (const e of form.querySelectorAll(".invalid")) {
    e.classList.remove("invalid");
    e.removeAttribute("aria-invalid");
  }
  for (const e of form.querySelectorAll(".error")) {
    e.textContent = "";
    delete e.dataset.errorFor;
  }
}

// The helpers every page shares: finding and building DOM nodes, formatting numbers, times and
// ids. Importing this module touches nothing (the DOM is reached only when a helper is called),
// so the pages' view functions can be imported and tested in Node.
//
// Pages build their DOM with `el(...)`: text from the server always lands in `textContent` or an
// attribute, never in parsed HTML, so a fault id or an error message cannot inject markup.

const DASH = "–";

/** The first element matching `selector` under `root` (the document by default). */
export function $(selector, root = document) {
  return root.querySelector(selector);
}

/**
 * A new element: `el("td", { className: "num", dataset: { job: id } }, "text", child, ...)`.
 *
 * `props` keys: `className`, `text`, `dataset` (an object), `attrs` (attribute name → value;
 * `false`, `null` and `undefined` leave the attribute out, `true` sets it empty), `on` (event
 * name → listener), and any other key is set as a property (`hidden`, `disabled`, `colSpan`,
 * `type`, ...). Children are nodes or strings (text nodes); `null`, `undefined` and `false` are
 * skipped, so `cond && el(...)` reads as "only when".
 */
export function el(tag, props = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(props)) {
    if (value === undefined) continue;
    if (key === "className") node.className = value;
    else if (key === "text") node.textContent = String(value);
    else if (key === "dataset") Object.assign(node.dataset, value);
    else if (key === "attrs") {
      for (const [name, v] of Object.entries(value)) {
        if (v === false || v === null || v === undefined) continue;
        node.setAttribute(name, v === true ? "" : String(v));
      }
    } else if (key === "on") {
      for (const [event, listener] of Object.entries(value)) node.addEventListener(event, listener);
    } else node[key] = value;
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined || child === false) continue;
    node.append(child);
  }
  return node;
}

/** A status badge: `<span class="badge STATUS">STATUS</span>` (the class colours it). */
export function badge(status, text = status) {
  return el("span", { className: `badge ${status ?? ""}`.trim(), text: text ?? "" });
}

/** One row spanning `columns` cells with a muted sentence: what an empty table says. */
export function emptyRow(columns, sentence) {
  return el("tr", {}, el("td", { colSpan: columns, className: "muted", text: sentence }));
}

/** A value or "–" when the server sent none. */
export function orDash(value) {
  return value === null || value === undefined || value === "" ? DASH : String(value);
}

/** An age in seconds as a person reads it: "42 s", "12 min", "3.5 h", "4 d". */
export function formatAge(seconds) {
  if (seconds === null || seconds === undefined) return DASH;
  const s = Math.max(0, Math.round(seconds));
  if (s < 90) return `${s} s`;
  if (s < 5400) return `${Math.round(s / 60)} min`;
  if (s < 172800) return `${(s / 3600).toFixed(1)} h`;
  return `${Math.round(s / 86400)} d`;
}

/** Time left of a running job: "40 s", "3 min" (whole minutes, rounded down); "–" otherwise. */
export function formatEta(seconds, status) {
  if (status !== "running" || seconds === null || seconds === undefined) return DASH;
  const s = Math.max(0, Math.round(seconds));
  return s < 90 ? `${s} s` : `${Math.floor(s / 60)} min`;
}

/** A fraction in [0, 1] as a whole percentage ("87 %"); "–" when unknown. */
export function formatPercent(fraction) {
  if (fraction === null || fraction === undefined) return DASH;
  return `${Math.round(100 * fraction)} %`;
}

/** A number with fixed decimals, "+" before non-negative values when `sign`; "–" when unknown. */
export function formatNumber(value, digits = 3, sign = true) {
  if (value === null || value === undefined) return DASH;
  return `${sign && value >= 0 ? "+" : ""}${Number(value).toFixed(digits)}`;
}

/** Steps done of a job: "1,024 / 4,096", or "1,024" when the total is unknown. */
export function formatSteps(step, total) {
  return total ? `${step.toLocaleString()} / ${total.toLocaleString()}` : step.toLocaleString();
}

/**
 * A studio route with every interpolated id URL-encoded:
 * route`/api/faults/${id}/claim` → "/api/faults/f%2F1/claim" for the id "f/1".
 */
export function route(strings, ...ids) {
  return strings.reduce((out, part, i) => out + encodeURIComponent(ids[i - 1]) + part);
}

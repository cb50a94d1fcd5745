// Shared helpers of the console's views: the message line, refusals, number formatting, tables.
import { ApiError, get } from "./api.js";

export const $ = (id) => document.getElementById(id);

export function say(text, kind = "info") {
  const el = $("message");
  el.textContent = text;
  el.dataset.kind = kind;
}

export function refusal(action, error) {
  if (error instanceof ApiError) {
    const why = error.status === 403 ? "refused (403)" : error.status === 409 ? "conflict (409)" : `failed (${error.status})`;
    say(`${action}: ${why}: ${error.detail}`, "error");
  } else {
    say(`${action}: ${error}`, "error");
  }
}

// A 422's problems, each with where it is ("parameters → supply.pressure_mpa: ..."; `whole`
// names the body itself); any other error as its one text.
export function fieldErrors(error, whole) {
  const detail = Array.isArray(error.raw) ? error.raw : null;
  if (!detail) return [error.detail];
  return detail.map((d) => `${(d.loc || []).filter((part) => part !== "body").join(" → ") || whole}: ${d.msg}`);
}

export const fmt = (v, digits = 4) => (typeof v === "number" ? (Number.isInteger(v) ? String(v) : v.toPrecision(digits)) : v === null || v === undefined ? "–" : typeof v === "object" ? JSON.stringify(v) : String(v));

let metricRegistry;
// The metric registry (GET /metrics), fetched once: name -> {unit, description, criterion, at_hz}.
export function metricInfo() {
  metricRegistry ??= get("/metrics").then((rows) => Object.fromEntries(rows.map((m) => [m.name, m])));
  return metricRegistry;
}

// A two-column table of key/value rows (metrics, timing); with the registry's `info`, each key
// shows its unit and, on hover, its description.
export function metricsTable(table, metrics, info = {}) {
  table.replaceChildren();
  for (const [key, value] of Object.entries(metrics || {})) {
    const row = table.insertRow();
    const th = document.createElement("th");
    th.scope = "row";
    const entry = info[key];
    th.textContent = entry && entry.unit ? `${key} (${entry.unit})` : key;
    if (entry) th.title = entry.description;
    row.append(th);
    row.insertCell().textContent = fmt(value);
  }
}

// A table from column headings and rows of cells; an optional caption names it.
export function fillTable(table, headings, rows) {
  table.replaceChildren();
  const head = table.createTHead().insertRow();
  for (const heading of headings) {
    const th = document.createElement("th");
    th.scope = "col";
    th.textContent = heading;
    head.append(th);
  }
  const body = table.createTBody();
  for (const cells of rows) {
    const row = body.insertRow();
    for (const cell of cells) row.insertCell().textContent = fmt(cell);
  }
}

// An element with attributes and children: el("button", { type: "button" }, "Save").
export function el(tag, attributes = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attributes)) {
    if (value === undefined || value === null || value === false) continue;
    if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
    else if (key in node && typeof value !== "string") node[key] = value;
    else node.setAttribute(key, value === true ? "" : value);
  }
  node.append(...children);
  return node;
}

export const PLOT_CONFIG = { displaylogo: false, responsive: true };

// A link to `target` in the header's field `field` (or the text `empty`), rebuilt only when it
// changes (frames come 25 times a second).
const headerLinks = new Map();
export function headerLink(field, text, target, empty = "none") {
  const key = `${text}|${target}`;
  if (headerLinks.get(field) === key) return;
  headerLinks.set(field, key);
  $(field).replaceChildren(text ? el("a", { href: target }, text) : empty);
}

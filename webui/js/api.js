// The studio's REST client shared by every page: the token, JSON requests, errors and toasts.
import { el } from "./util.js";

const TOKEN_KEY = "avstudio.token";
const OPERATOR_KEY = "avstudio.operator";

/** Move `#token=...` from the URL into localStorage (the link `avstudio serve` prints). */
export function adoptTokenFromUrl() {
  const hash = new URLSearchParams(window.location.hash.slice(1));
  const token = hash.get("token");
  if (token) {
    setToken(token);
    hash.delete("token");
    const rest = hash.toString();
    const url = window.location.pathname + window.location.search + (rest ? `#${rest}` : "");
    window.history.replaceState(null, "", url);
  }
  return getToken();
}

export function getToken() {
  return window.localStorage.getItem(TOKEN_KEY) || "";
}

export function setToken(token) {
  if (token) window.localStorage.setItem(TOKEN_KEY, token.trim());
  else window.localStorage.removeItem(TOKEN_KEY);
}

export function getOperator() {
  return window.localStorage.getItem(OPERATOR_KEY) || "operator";
}

export function setOperator(name) {
  window.localStorage.setItem(OPERATOR_KEY, name.trim() || "operator");
}

/** An answer the server refused; `detail` is the server's own sentence. */
export class ApiError extends Error {
  constructor(status, detail) {
    super(`${status}: ${detail}`);
    this.status = status;
    this.detail = detail;
  }
}

/** The sentence to show for a refused answer: the server's `detail` (FastAPI's 422 list joined). */
export function detailText(body, status) {
  if (!body || body.detail === undefined) return `the server answered ${status}`;
  const d = body.detail;
  if (typeof d === "string") return d;
  // FastAPI's 422: a list of {loc, msg}.
  if (Array.isArray(d)) {
    return d.map((e) => `${(e.loc || []).filter((p) => p !== "body").join(".")}: ${e.msg}`).join("; ");
  }
  return JSON.stringify(d);
}

/** `fetch` a studio route: JSON in and out, the bearer token on every call. */
export async function api(path, { method = "GET", body, raw = false } = {}) {
  const headers = {};
  const token = getToken();
  if (token) headers.Authorization = `Bearer ${token}`;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  let res;
  try {
    res = await fetch(path, {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
    });
  } catch (err) {
    throw new ApiError(0, `cannot reach the studio server (${err.message})`);
  }
  if (!res.ok) {
    let parsed = null;
    try {
      parsed = await res.json();
    } catch {
      parsed = null;
    }
    let detail = detailText(parsed, res.status);
    if (res.status === 401 && !token) detail += " (enter the studio token on the start page)";
    throw new ApiError(res.status, detail);
  }
  if (raw) return res;
  if (res.status === 204) return null;
  const type = res.headers.get("content-type") || "";
  return type.includes("json") ? res.json() : res.text();
}

/**
 * Give this browser the viser cookie (`POST /api/login` with the token). viser is served under
 * `/viser/` on this origin and opens only with that cookie (HttpOnly: scripts never see it).
 * Resolves to true when the cookie was set, false without a token. The operator goes with it:
 * a tab opened straight at `/viser/` records under this operator's name.
 */
export async function loginViser() {
  if (!getToken()) return false;
  await api("/api/login", { method: "POST", body: { operator: getOperator() } });
  return true;
}

/**
 * The page a session opens in viser, on this page's own origin (`viser_url` may name the host
 * differently, e.g. localhost vs 127.0.0.1, and the viser cookie belongs to this origin).
 */
export function viserSessionUrl(session, base = window.location.href) {
  if (!session.viser_url) throw new Error("the server runs without viser (no viser_url)");
  const given = new URL(session.viser_url, base);
  const url = new URL(given.pathname + given.search, base);
  if (!url.searchParams.get("session")) url.searchParams.set("session", session.id);
  return url.toString();
}

/** Open a session's viser page in a new tab, after making sure the viser cookie is set. */
export async function openViser(session, label = "the session in viser") {
  await loginViser();
  return openTab(viserSessionUrl(session), label);
}

/**
 * The WebXR client for a session, on this page's own origin: the pages and the API share a port,
 * and the token lives in this origin's localStorage (`xr_url` may name the host differently).
 */
export function xrSessionUrl(session, { emulate = false, base = window.location.href } = {}) {
  const given = new URL(session.xr_url || "/xr.html", base);
  const url = new URL(given.pathname + given.search, base);
  if (!url.searchParams.get("session")) url.searchParams.set("session", session.id);
  if (emulate) url.searchParams.set("emulate", "1");
  return url.toString();
}

/** Open a URL in a new tab; if the browser blocks it, offer a link in a toast instead. */
export function openTab(url, label) {
  const win = window.open(url, "_blank");
  if (!win) {
    const link = el("a", { href: url, target: "_blank", text: label });
    toast(el("span", {}, "Pop-up blocked: ", link), "info", 15000);
  }
  return win;
}

function toastBox() {
  let box = document.getElementById("toasts");
  if (!box) {
    box = el("div", { id: "toasts", attrs: { role: "status", "aria-live": "polite" } });
    document.body.append(box);
  }
  return box;
}

/** A short message in the corner (text, or a node such as a link); errors stay longer. */
export function toast(message, kind = "info", ms = kind === "error" ? 8000 : 3000) {
  const box = el("div", { className: `toast ${kind}` }, message);
  box.addEventListener("click", () => box.remove());
  toastBox().append(box);
  window.setTimeout(() => box.remove(), ms);
  return box;
}

/** What to tell a person about a failure: the server's `detail`, else the error's message. */
export function errorText(err) {
  if (err instanceof ApiError) return err.detail;
  return err?.detail || err?.message || String(err);
}

/** Run an async action from a button; show the server's `detail` when it fails. */
export async function guarded(what, fn) {
  try {
    return await fn();
  } catch (err) {
    toast(`${what} failed: ${errorText(err)}`, "error");
    return undefined;
  }
}

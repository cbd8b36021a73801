// The landing page: studio status, operator and token, the live sessions, the buttons that open
// work. `healthView` and `sessionRow` are pure views; `main()` (index.html) wires the page.
import {
  adoptTokenFromUrl,
  api,
  errorText,
  getOperator,
  getToken,
  guarded,
  loginViser,
  openTab,
  openViser,
  setOperator,
  setToken,
  toast,
  xrSessionUrl,
} from "./api.js";
import { $, badge, el, emptyRow, orDash, route } from "./util.js";

const REFRESH_MS = 5000;
const SESSION_COLUMNS = 7;

/** The status panel's texts for a `GET /api/health` answer (`base`: this page's URL). */
export function healthView(health, base) {
  return {
    status: health.status,
    badgeClass: `badge ${health.status === "ok" ? "ok" : "bad"}`,
    version: health.version ? `version ${health.version}` : "",
    sessions: orDash(health.sessions),
    demos: orDash(health.counts?.demos),
    faults: faultsCountText(health.counts),
    policy: health.active_policy || "none",
    // on this page's origin: the viser cookie belongs to it (see api.js viserSessionUrl)
    viserUrl: health.viser_url ? new URL(new URL(health.viser_url).pathname, base).toString() : null,
  };
}

/** The active faults: open and claimed ones, "3", or "1 (1 claimed)" while someone holds one. */
export function faultsCountText(counts) {
  if (!counts || counts.faults_open === undefined) return orDash(undefined);
  const claimed = counts.faults_claimed || 0;
  const active = counts.faults_open + claimed;
  return claimed ? `${active} (${claimed} claimed)` : String(active);
}

/** The status panel when the server cannot be asked. */
export function unreachableView(err) {
  return { status: "unreachable", badgeClass: "badge bad", version: errorText(err) };
}

/** One live session: id, mode, operator, input, step, recording, and its three buttons. */
export function sessionRow(session, { onViser, onXr, onClose }) {
  const button = (text, act, onclick, className) =>
    el("button", { dataset: { act }, className, onclick }, text);
  return el(
    "tr",
    { dataset: { session: session.id } },
    el("td", { className: "mono", text: session.id }),
    el("td", { text: session.mode }),
    el("td", { text: session.operator }),
    el("td", { text: session.input_device }),
    el("td", { className: "num", text: orDash(session.state?.step) }),
    el("td", {}, badge(session.state?.recording)),
    el(
      "td",
      {},
      el(
        "div",
        { className: "row" },
        button("viser", "viser", onViser),
        button("WebXR", "xr", onXr),
        button("Close", "close", onClose, "danger"),
      ),
    ),
  );
}

/** The sessions table's rows: one a session, or a sentence when there is none. */
export function sessionRows(sessions, actionsFor) {
  if (!sessions.length) return [emptyRow(SESSION_COLUMNS, "No sessions. Open one above.")];
  return sessions.map((s) => sessionRow(s, actionsFor(s)));
}

function showHealth(view) {
  const status = $("#status");
  status.textContent = view.status;
  status.className = view.badgeClass;
  $("#version").textContent = view.version;
  if (!("sessions" in view)) return; // unreachable: the counts keep what was last known
  $("#sessions-count").textContent = view.sessions;
  $("#demos-count").textContent = view.demos;
  $("#faults-count").textContent = view.faults;
  $("#active-policy").textContent = view.policy;
  const link = $("#viser-link");
  if (view.viserUrl) {
    link.href = view.viserUrl;
    link.textContent = view.viserUrl;
  } else {
    link.removeAttribute("href");
    link.textContent = "not running";
  }
}

function showTokenState() {
  $("#token-state").textContent = getToken()
    ? "A token is saved in this browser."
    : "No token saved: the studio can be looked at but not changed.";
}

/** Set the viser cookie whenever a token is known (the viser link then opens directly). */
function loginQuietly() {
  loginViser().catch((err) => toast(`viser sign-in failed: ${errorText(err)}`, "error"));
}

function openSession(inputDevice) {
  return api("/api/sessions", {
    method: "POST",
    // closed by the studio once its tab has been gone for the grace period
    body: { mode: "vr", operator: getOperator(), input_device: inputDevice, close_with_tab: true },
  });
}

/** Wire the landing page: forms, buttons, and a refresh every few seconds. */
export function main() {
  const emulated = () => $("#emulate").checked;

  async function refreshHealth() {
    try {
      showHealth(healthView(await api("/api/health"), window.location.href));
    } catch (err) {
      showHealth(unreachableView(err));
    }
  }

  const actionsFor = (s) => ({
    onViser: () => guarded("Opening viser", () => openViser(s, "viser")),
    onXr: () => openTab(xrSessionUrl(s, { emulate: emulated() }), "WebXR client"),
    onClose: () =>
      guarded("Closing the session", async () => {
        await api(route`/api/sessions/${s.id}`, { method: "DELETE" });
        toast(`Session ${s.id} closed`, "ok");
        refresh();
      }),
  });

  async function refreshSessions() {
    let sessions;
    try {
      sessions = await api("/api/sessions");
    } catch {
      return;
    }
    $("#sessions tbody").replaceChildren(...sessionRows(sessions, actionsFor));
  }

  function refresh() {
    refreshHealth();
    refreshSessions();
  }

  adoptTokenFromUrl();
  loginQuietly();
  $("#operator").value = getOperator();
  $("#token").value = getToken();
  showTokenState();
  $("#token-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    setOperator($("#operator").value);
    setToken($("#token").value);
    showTokenState();
    loginQuietly();
    toast("Saved", "ok");
  });
  $("#open-vr").addEventListener("click", () =>
    guarded("Opening a VR session", async () => {
      const s = await openSession("keyboard");
      await openViser(s);
      refresh();
    }),
  );
  $("#open-xr").addEventListener("click", () =>
    guarded("Opening the WebXR client", async () => {
      const s = await openSession("webxr");
      openTab(xrSessionUrl(s, { emulate: emulated() }), "the WebXR client");
      refresh();
    }),
  );
  refresh();
  window.setInterval(refresh, REFRESH_MS);
}

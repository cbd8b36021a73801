// The landing page: studio status, operator and token, and the buttons that open work.
import {
  adoptTokenFromUrl,
  api,
  escapeHtml,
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

const $ = (sel) => document.querySelector(sel);

function showTokenState() {
  $("#token-state").textContent = getToken()
    ? "A token is saved in this browser."
    : "No token saved: the studio can be looked at but not changed.";
}

async function refreshHealth() {
  try {
    const h = await api("/api/health");
    const badge = $("#status");
    badge.textContent = h.status;
    badge.className = `badge ${h.status === "ok" ? "ok" : "bad"}`;
    $("#version").textContent = h.version ? `version ${h.version}` : "";
    $("#sessions-count").textContent = h.sessions ?? "–";
    $("#demos-count").textContent = h.counts?.demos ?? "–";
    $("#faults-count").textContent = h.counts?.faults_open ?? "–";
    $("#active-policy").textContent = h.active_policy || "none";
    const link = $("#viser-link");
    if (h.viser_url) {
      // on this page's origin: the viser cookie belongs to it (see api.js viserSessionUrl)
      const url = new URL(new URL(h.viser_url).pathname, window.location.href).toString();
      link.href = url;
      link.textContent = url;
    } else {
      link.removeAttribute("href");
      link.textContent = "not running";
    }
  } catch (err) {
    const badge = $("#status");
    badge.textContent = "unreachable";
    badge.className = "badge bad";
    $("#version").textContent = err.detail || err.message;
  }
}

async function refreshSessions() {
  let sessions;
  try {
    sessions = await api("/api/sessions");
  } catch {
    return;
  }
  const body = $("#sessions tbody");
  body.innerHTML = sessions.length
    ? ""
    : '<tr><td colspan="7" class="muted">No sessions. Open one above.</td></tr>';
  for (const s of sessions) {
    const tr = document.createElement("tr");
    tr.dataset.session = s.id;
    tr.innerHTML = `<td class="mono">${escapeHtml(s.id)}</td><td>${escapeHtml(s.mode)}</td>
      <td>${escapeHtml(s.operator)}</td><td>${escapeHtml(s.input_device)}</td>
      <td class="num">${s.state?.step ?? "–"}</td>
      <td><span class="badge ${escapeHtml(s.state?.recording)}">${escapeHtml(s.state?.recording)}</span></td>
      <td><div class="row"><button data-act="viser">viser</button><button data-act="xr">WebXR</button>
        <button data-act="close" class="danger">Close</button></div></td>`;
    tr.querySelector('[data-act="viser"]').onclick = () =>
      guarded("Opening viser", () => openViser(s, "viser"));
    tr.querySelector('[data-act="xr"]').onclick = () =>
      openTab(xrSessionUrl(s, { emulate: $("#emulate").checked }), "WebXR client");
    tr.querySelector('[data-act="close"]').onclick = () =>
      guarded("Closing the session", async () => {
        await api(`/api/sessions/${encodeURIComponent(s.id)}`, { method: "DELETE" });
        toast(`Session ${s.id} closed`, "ok");
        refresh();
      });
    body.append(tr);
  }
}

function refresh() {
  refreshHealth();
  refreshSessions();
}

async function openSession(inputDevice) {
  return api("/api/sessions", {
    method: "POST",
    body: { mode: "vr", operator: getOperator(), input_device: inputDevice },
  });
}

/** Set the viser cookie whenever a token is known (the viser link then opens directly). */
function loginQuietly() {
  loginViser().catch((err) => toast(`viser sign-in failed: ${err.detail || err.message}`, "error"));
}

function init() {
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
      openTab(xrSessionUrl(s, { emulate: $("#emulate").checked }), "the WebXR client");
      refresh();
    }),
  );
  refresh();
  window.setInterval(refresh, 5000);
}

init();

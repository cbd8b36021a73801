// The fault-queue review page: faults, claiming into an AV session, reviewing their demos.
// The rows are queue_views.js; this module holds the claims, the actions and the refresh loop,
// and `main()` (queue.html) starts it.
import {
  adoptTokenFromUrl,
  api,
  errorText,
  getOperator,
  guarded,
  loginViser,
  openTab,
  openViser,
  toast,
  xrSessionUrl,
} from "./api.js";
import { detailRow, discardRow, emptyQueueRow, faultRow, faultsPath, visibleFaults } from "./queue_views.js";
import { $, route } from "./util.js";

const CLAIMS_KEY = "avstudio.claims"; // {fault_id: {token, session_id, expires_at}}
const REFRESH_MS = 3000;

/** The claims this browser holds, as saved by `saveClaim` (a broken entry reads as none). */
export function parseClaims(text) {
  try {
    const all = JSON.parse(text || "{}");
    return all && typeof all === "object" && !Array.isArray(all) ? all : {};
  } catch {
    return {};
  }
}

function claims() {
  return parseClaims(window.localStorage.getItem(CLAIMS_KEY));
}

function saveClaim(faultId, claim) {
  const all = claims();
  if (claim) all[faultId] = claim;
  else delete all[faultId];
  window.localStorage.setItem(CLAIMS_KEY, JSON.stringify(all));
}

/** This browser's AV session for a fault, or null when it has none (or it was closed). */
async function mySession(fault) {
  const mine = claims()[fault.id];
  if (!mine?.session_id) return null;
  try {
    return await api(route`/api/sessions/${mine.session_id}`);
  } catch (err) {
    if (err.status === 404) return null;
    throw err;
  }
}

/** Claim a fault and open its AV session (the claim is given back if no session opens). */
async function claim(fault) {
  const c = await api(route`/api/faults/${fault.id}/claim`, {
    method: "POST",
    body: { operator: getOperator() },
  });
  let session;
  try {
    session = await api("/api/sessions", {
      method: "POST",
      body: {
        mode: "av",
        operator: getOperator(),
        input_device: "keyboard",
        fault_id: fault.id,
        claim_token: c.token,
      },
    });
  } catch (err) {
    // Do not keep a claim nobody can work on.
    await api(route`/api/faults/${fault.id}/release`, {
      method: "POST",
      body: { token: c.token },
    }).catch(() => {});
    throw err;
  }
  saveClaim(fault.id, { token: c.token, session_id: session.id, expires_at: c.expires_at });
  toast(`Claimed ${fault.id}: AV session ${session.id}`, "ok");
  return session;
}

/** Close this browser's AV session for the fault and give its claim back. */
async function release(fault) {
  const mine = claims()[fault.id];
  if (mine?.session_id) {
    // Closing an AV session releases its claim.
    await api(route`/api/sessions/${mine.session_id}`, { method: "DELETE" }).catch((err) => {
      if (err.status !== 404) throw err;
    });
  }
  const now = await api(route`/api/faults/${fault.id}`);
  if (now.status === "claimed" && mine?.token) {
    await api(route`/api/faults/${fault.id}/release`, {
      method: "POST",
      body: { token: mine.token },
    });
  }
  saveClaim(fault.id, null);
  toast(`Released ${fault.id}`, "ok");
}

/** Wire the queue page: the filter, the refresh loop and every row's actions. */
export function main() {
  const expanded = new Set(); // fault ids whose demo list is open
  const discarding = new Map(); // fault id → the discard reason being typed
  let shown = ""; // the table's last HTML, to leave an unchanged table alone
  let loading = null; // the load in flight
  let again = false; // another load was asked for meanwhile

  /** Reload the table; a call during a load makes one more load after it. */
  function load() {
    if (loading) {
      again = true;
      return loading;
    }
    loading = render().finally(() => {
      loading = null;
      if (again) {
        again = false;
        load();
      }
    });
    return loading;
  }

  const faultActions = (fault) => ({
    mine: claims()[fault.id],
    expanded: expanded.has(fault.id),
    onClaim: () =>
      guarded("Claiming the fault", async () => {
        const session = await claim(fault);
        expanded.add(fault.id);
        await openViser(session, "the AV session in viser");
        await load();
      }),
    onRelease: () =>
      guarded("Releasing the fault", async () => {
        await release(fault);
        await load();
      }),
    onToggleDemos: () => {
      if (expanded.has(fault.id)) expanded.delete(fault.id);
      else expanded.add(fault.id);
      load();
    },
    onDiscard: () => {
      if (!discarding.has(fault.id)) discarding.set(fault.id, "");
      load();
    },
  });

  const discardActions = (fault) => ({
    onInput: (reason) => discarding.set(fault.id, reason),
    onSubmit: (reason) =>
      guarded("Discarding the fault", async () => {
        await api(route`/api/faults/${fault.id}/discard`, { method: "POST", body: { reason } });
        discarding.delete(fault.id);
        saveClaim(fault.id, null);
        toast(`Fault ${fault.id} discarded`, "ok");
        await load();
      }),
    onCancel: (row) => {
      discarding.delete(fault.id);
      row.remove();
    },
  });

  const demoActions = (fault) => (demo) => ({
    onReview: (verb) =>
      guarded(`${verb === "accept" ? "Accepting" : "Rejecting"} the demo`, async () => {
        await api(route`/api/demos/${demo.id}/${verb}`, {
          method: "POST",
          body: { reviewer: getOperator() },
        });
        toast(`Demo ${demo.id} ${verb === "accept" ? "accepted" : "rejected"}`, "ok");
        await load();
      }),
    onReplay: () =>
      guarded("Replaying the demo", async () => {
        const session = await mySession(fault);
        await api(route`/api/demos/${demo.id}/replay`, {
          method: "POST",
          body: session ? { session_id: session.id } : {},
        });
        toast(session ? `Replaying in session ${session.id}` : "Replaying in viser", "ok");
        if (session) await openViser(session);
      }),
  });

  const sessionActions = (session) => ({
    onViser: () => guarded("Opening viser", () => openViser(session, "viser")),
    onXr: () => openTab(xrSessionUrl(session), "WebXR client"),
    onXrEmulated: () => openTab(xrSessionUrl(session, { emulate: true }), "WebXR client"),
  });

  async function expandedRow(fault) {
    const [demos, session] = await Promise.all([
      api(route`/api/demos?fault_id=${fault.id}&limit=200`),
      mySession(fault).catch(() => null),
    ]);
    return detailRow(fault, {
      demos,
      session,
      sessionActions: session && sessionActions(session),
      demoActions: demoActions(fault),
    });
  }

  async function render() {
    try {
      const filter = $("#filter").value;
      const faults = visibleFaults(await api(faultsPath(filter)), filter);
      const rows = [];
      for (const f of faults) {
        rows.push(faultRow(f, faultActions(f)));
        if (discarding.has(f.id)) rows.push(discardRow(f, discarding.get(f.id), discardActions(f)));
        if (expanded.has(f.id)) rows.push(await expandedRow(f));
      }
      const body = $("#faults tbody");
      const html = rows.map((r) => r.outerHTML).join("");
      if (!faults.length) {
        shown = "";
        body.replaceChildren(emptyQueueRow(filter));
      } else if (html !== shown) {
        // Keep the keyboard focus (a reason being typed) across the refresh.
        const focusOf = document.activeElement?.closest?.("tr[data-discard-of]")?.dataset.discardOf;
        body.replaceChildren(...rows);
        shown = html;
        if (focusOf) {
          const input = body.querySelector(`tr[data-discard-of="${CSS.escape(focusOf)}"] input`);
          input?.focus({ preventScroll: true });
        }
      }
      $("#updated").textContent = `updated ${new Date().toLocaleTimeString()}`;
      document.body.dataset.loaded = String(Date.now());
    } catch (err) {
      toast(`Loading the queue failed: ${errorText(err)}`, "error");
    }
  }

  adoptTokenFromUrl();
  loginViser().catch(() => {}); // the viser cookie, before any viser link is opened
  $("#operator-name").textContent = getOperator();
  const params = new URLSearchParams(window.location.search);
  if (params.has("status")) $("#filter").value = params.get("status");
  $("#filter").onchange = load;
  $("#refresh").onclick = load;
  window.setInterval(() => {
    if ($("#auto").checked && !document.hidden) load();
  }, REFRESH_MS);
  load();
}

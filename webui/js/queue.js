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
import { patchRows } from "./patch.js";
import {
  confirmRow,
  detailRow,
  discardQuestion,
  discardRow,
  emptyQueueRow,
  faultRow,
  faultsPath,
  heldByOther,
  takeOverQuestion,
  visibleFaults,
} from "./queue_views.js";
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
  return openAvSession(fault, c, `Claimed ${fault.id}`);
}

/** Take a fault over from its holder (who is told) and open an AV session on it. */
async function takeOver(fault) {
  const c = await api(route`/api/faults/${fault.id}/takeover`, {
    method: "POST",
    body: { operator: getOperator() },
  });
  return openAvSession(fault, c, `Took ${fault.id} over from ${c.taken_from || "nobody"}`);
}

/**
 * The claim's AV session, closed with its tab (`close_with_tab`); the claim is given back if no
 * session opens.
 */
async function openAvSession(fault, c, what) {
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
        close_with_tab: true,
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
  toast(`${what}: AV session ${session.id}`, "ok");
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
  const discarding = new Map(); // fault id → { reason, confirming }: the discard being asked
  const takingOver = new Set(); // fault ids whose take-over question is shown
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
    operator: getOperator(),
    onCopy: () =>
      guarded("Copying the fault id", async () => {
        await navigator.clipboard.writeText(fault.id);
        toast(`Copied ${fault.id}`, "ok");
      }),
    onTakeOver: () => {
      takingOver.add(fault.id);
      load();
    },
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
      if (!discarding.has(fault.id)) discarding.set(fault.id, { reason: "", confirming: false });
      load();
    },
  });

  const discardActions = (fault) => ({
    onInput: (reason) => discarding.set(fault.id, { reason, confirming: false }),
    onSubmit: (reason) => {
      discarding.set(fault.id, { reason, confirming: true }); // asked once more before it goes
      load();
    },
    onCancel: (row) => {
      discarding.delete(fault.id);
      row.remove();
    },
  });

  const confirmDiscard = (fault, reason) => ({
    kind: "discard",
    question: discardQuestion(fault, reason),
    yes: "Yes, discard",
    onYes: () =>
      guarded("Discarding the fault", async () => {
        const body = { reason, operator: getOperator() };
        if (claims()[fault.id]?.token) body.token = claims()[fault.id].token;
        await api(route`/api/faults/${fault.id}/discard`, { method: "POST", body });
        discarding.delete(fault.id);
        saveClaim(fault.id, null);
        toast(`Fault ${fault.id} discarded`, "ok");
        await load();
      }),
    onNo: () => {
      discarding.set(fault.id, { reason, confirming: false });
      load();
    },
  });

  const confirmTakeOver = (fault) => ({
    kind: "takeover",
    question: takeOverQuestion(fault),
    yes: "Yes, take over",
    onYes: () =>
      guarded("Taking the fault over", async () => {
        takingOver.delete(fault.id);
        const session = await takeOver(fault);
        expanded.add(fault.id);
        await openViser(session, "the AV session in viser");
        await load();
      }),
    onNo: () => {
      takingOver.delete(fault.id);
      load();
    },
  });

  /** Tell this browser's operator, once, that a fault they held was taken over. */
  function noticeTakeOvers(faults) {
    for (const f of faults) {
      const mine = claims()[f.id];
      if (!mine || mine.told || !heldByOther(f, getOperator())) continue;
      saveClaim(f.id, { ...mine, told: true });
      // stays until clicked away (10 min at most): it may come while the operator looks elsewhere
      toast(`${f.claimed_by} took fault ${f.id} over: your recordings no longer count for it`, "error", 600000);
    }
  }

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
      noticeTakeOvers(faults);
      const rows = [];
      for (const f of faults) {
        rows.push(faultRow(f, faultActions(f)));
        const discard = discarding.get(f.id);
        if (discard?.confirming) rows.push(confirmRow(f, confirmDiscard(f, discard.reason)));
        else if (discard) rows.push(discardRow(f, discard.reason, discardActions(f)));
        if (takingOver.has(f.id) && heldByOther(f, getOperator())) rows.push(confirmRow(f, confirmTakeOver(f)));
        if (expanded.has(f.id)) rows.push(await expandedRow(f));
      }
      const body = $("#faults tbody");
      if (!faults.length) {
        body.replaceChildren(emptyQueueRow(filter));
      } else {
        // Patched in place (patch.js): the buttons under the pointer stay the same elements.
        // Keep the keyboard focus (a reason being typed) when the rows are rebuilt.
        const focusOf = document.activeElement?.closest?.("tr[data-discard-of]")?.dataset.discardOf;
        patchRows(body, rows);
        if (focusOf && !body.contains(document.activeElement)) {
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

// The fault-queue review page: faults, claiming into an AV session, reviewing their demos.
import {
  adoptTokenFromUrl,
  api,
  escapeHtml,
  formatAge,
  getOperator,
  guarded,
  loginViser,
  openTab,
  openViser,
  toast,
  xrSessionUrl,
} from "./api.js";

const $ = (sel, root = document) => root.querySelector(sel);
const CLAIMS_KEY = "avstudio.claims"; // {fault_id: {token, session_id, expires_at}}
const expanded = new Set(); // fault ids whose demo list is open
const discarding = new Map(); // fault id → the discard reason being typed
let shown = ""; // the table's last HTML, to leave an unchanged table alone
let loading = null; // the load in flight
let again = false; // another load was asked for meanwhile

function claims() {
  try {
    return JSON.parse(window.localStorage.getItem(CLAIMS_KEY) || "{}");
  } catch {
    return {};
  }
}

function saveClaim(faultId, claim) {
  const all = claims();
  if (claim) all[faultId] = claim;
  else delete all[faultId];
  window.localStorage.setItem(CLAIMS_KEY, JSON.stringify(all));
}

const enc = encodeURIComponent;

async function claim(fault) {
  const c = await api(`/api/faults/${enc(fault.id)}/claim`, {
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
    await api(`/api/faults/${enc(fault.id)}/release`, {
      method: "POST",
      body: { token: c.token },
    }).catch(() => {});
    throw err;
  }
  saveClaim(fault.id, { token: c.token, session_id: session.id, expires_at: c.expires_at });
  expanded.add(fault.id);
  toast(`Claimed ${fault.id}: AV session ${session.id}`, "ok");
  await openViser(session, "the AV session in viser");
  await load();
}

async function release(fault) {
  const mine = claims()[fault.id];
  if (mine?.session_id) {
    // Closing an AV session releases its claim.
    await api(`/api/sessions/${enc(mine.session_id)}`, { method: "DELETE" }).catch((err) => {
      if (err.status !== 404) throw err;
    });
  }
  const now = await api(`/api/faults/${enc(fault.id)}`);
  if (now.status === "claimed" && mine?.token) {
    await api(`/api/faults/${enc(fault.id)}/release`, {
      method: "POST",
      body: { token: mine.token },
    });
  }
  saveClaim(fault.id, null);
  toast(`Released ${fault.id}`, "ok");
  await load();
}

async function mySession(fault) {
  const mine = claims()[fault.id];
  if (!mine?.session_id) return null;
  try {
    return await api(`/api/sessions/${enc(mine.session_id)}`);
  } catch (err) {
    if (err.status === 404) return null;
    throw err;
  }
}

function demoRow(demo, fault) {
  const tr = document.createElement("tr");
  tr.dataset.demo = demo.id;
  const ret = typeof demo.return === "number" ? demo.return.toFixed(3) : "–";
  tr.innerHTML = `<td class="mono">${escapeHtml(demo.id)}</td>
    <td><span class="badge ${escapeHtml(demo.status)}">${escapeHtml(demo.status)}</span></td>
    <td>${escapeHtml(demo.operator)}</td><td>${escapeHtml(demo.input_device)}</td>
    <td class="num">${demo.n_steps ?? "–"}</td><td>${demo.success ? "yes" : "no"}</td>
    <td class="num">${ret}</td>
    <td><div class="row">
      <button data-act="accept" ${demo.status === "accepted" ? "disabled" : ""}>Accept</button>
      <button data-act="reject" class="danger" ${demo.status === "rejected" ? "disabled" : ""}>Reject</button>
      <button data-act="replay">Replay in viser</button>
    </div></td>`;
  const review = (verb) =>
    guarded(`${verb === "accept" ? "Accepting" : "Rejecting"} the demo`, async () => {
      await api(`/api/demos/${enc(demo.id)}/${verb}`, {
        method: "POST",
        body: { reviewer: getOperator() },
      });
      toast(`Demo ${demo.id} ${verb === "accept" ? "accepted" : "rejected"}`, "ok");
      await load();
    });
  $('[data-act="accept"]', tr).onclick = () => review("accept");
  $('[data-act="reject"]', tr).onclick = () => review("reject");
  $('[data-act="replay"]', tr).onclick = () =>
    guarded("Replaying the demo", async () => {
      const session = await mySession(fault);
      await api(`/api/demos/${enc(demo.id)}/replay`, {
        method: "POST",
        body: session ? { session_id: session.id } : {},
      });
      toast(session ? `Replaying in session ${session.id}` : "Replaying in viser", "ok");
      if (session) await openViser(session);
    });
  return tr;
}

async function detailRow(fault) {
  const tr = document.createElement("tr");
  tr.className = "detail";
  tr.dataset.detailOf = fault.id;
  const td = document.createElement("td");
  td.colSpan = 9;
  tr.append(td);
  const [demos, session] = await Promise.all([
    api(`/api/demos?fault_id=${enc(fault.id)}&limit=200`),
    mySession(fault).catch(() => null),
  ]);
  const sessionLine = session
    ? `<div class="row session" data-session="${escapeHtml(session.id)}">Your AV session
         <span class="mono">${escapeHtml(session.id)}</span>
         · step ${session.state?.step ?? "–"} · <span class="badge ${escapeHtml(session.state?.recording)}">${escapeHtml(session.state?.recording)}</span>
         <button data-act="viser">Open in viser</button>
         <button data-act="xr">Open the WebXR client</button>
         <button data-act="xr-emulate">WebXR (emulated headset)</button></div>`
    : "";
  td.innerHTML = `${sessionLine}
    <table class="demos"><thead><tr><th>Demo</th><th>Status</th><th>Operator</th><th>Input</th>
      <th class="num">Steps</th><th>Success</th><th class="num">Return</th><th></th></tr></thead><tbody></tbody></table>`;
  if (session) {
    $('[data-act="viser"]', td).onclick = () =>
      guarded("Opening viser", () => openViser(session, "viser"));
    $('[data-act="xr"]', td).onclick = () => openTab(xrSessionUrl(session), "WebXR client");
    $('[data-act="xr-emulate"]', td).onclick = () =>
      openTab(xrSessionUrl(session, { emulate: true }), "WebXR client");
  }
  const body = $("tbody", td);
  if (!demos.length) {
    body.innerHTML = '<tr><td colspan="8" class="muted">No demonstrations recorded for this fault yet.</td></tr>';
  }
  for (const d of demos) body.append(demoRow(d, fault));
  return tr;
}

function discardRow(fault) {
  const tr = document.createElement("tr");
  tr.className = "detail";
  tr.dataset.discardOf = fault.id;
  tr.innerHTML = `<td colspan="9"><form class="row discard-form">
      <label>Why does this fault need no demonstrations?
        <input name="reason" required minlength="3" size="50" placeholder="e.g. sensor glitch, part missing"></label>
      <button type="submit" class="danger">Discard fault</button>
      <button type="button" data-act="cancel">Cancel</button></form></td>`;
  const form = $("form", tr);
  form.reason.value = discarding.get(fault.id) || "";
  form.reason.oninput = () => discarding.set(fault.id, form.reason.value);
  form.onsubmit = (ev) => {
    ev.preventDefault();
    guarded("Discarding the fault", async () => {
      const reason = form.reason.value.trim();
      await api(`/api/faults/${enc(fault.id)}/discard`, { method: "POST", body: { reason } });
      discarding.delete(fault.id);
      saveClaim(fault.id, null);
      toast(`Fault ${fault.id} discarded`, "ok");
      await load();
    });
  };
  $('[data-act="cancel"]', tr).onclick = () => {
    discarding.delete(fault.id);
    tr.remove();
  };
  return tr;
}

function faultRow(fault) {
  const mine = claims()[fault.id];
  const tr = document.createElement("tr");
  tr.dataset.fault = fault.id;
  const thumb = fault.thumbnail_url
    ? `<img class="thumb" alt="top view of ${escapeHtml(fault.scene_id)}" src="${escapeHtml(fault.thumbnail_url)}" loading="lazy">`
    : '<span class="muted">–</span>';
  const active = fault.status === "open" || fault.status === "claimed";
  tr.innerHTML = `<td>${thumb}</td>
    <td class="mono">${escapeHtml(fault.id)}</td>
    <td><span class="badge ${escapeHtml(fault.status)}">${escapeHtml(fault.status)}</span></td>
    <td class="age">${formatAge(fault.age_s)}</td>
    <td>${escapeHtml(fault.policy_version || "–")}</td>
    <td class="num accepted">${fault.accepted_demos} / ${fault.required_demos}</td>
    <td class="num pending">${fault.pending_demos}</td>
    <td>${escapeHtml(fault.claimed_by || "–")}</td>
    <td><div class="row">
      ${fault.status === "open" ? '<button data-act="claim" class="primary">Claim</button>' : ""}
      ${fault.status === "claimed" && mine ? '<button data-act="release">Release</button>' : ""}
      <button data-act="demos">${expanded.has(fault.id) ? "Hide demos" : "Demos"}</button>
      ${active ? '<button data-act="discard" class="danger">Discard…</button>' : ""}
    </div></td>`;
  const btn = (act) => $(`[data-act="${act}"]`, tr);
  if (btn("claim")) btn("claim").onclick = () => guarded("Claiming the fault", () => claim(fault));
  if (btn("release")) btn("release").onclick = () => guarded("Releasing the fault", () => release(fault));
  btn("demos").onclick = () => {
    if (expanded.has(fault.id)) expanded.delete(fault.id);
    else expanded.add(fault.id);
    load();
  };
  if (btn("discard")) {
    btn("discard").onclick = () => {
      if (!discarding.has(fault.id)) discarding.set(fault.id, "");
      load();
    };
  }
  return tr;
}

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

async function render() {
  try {
    const status = $("#filter").value;
    const server = status === "active" || status === "" ? "" : `?status=${enc(status)}`;
    let faults = await api(`/api/faults${server}`);
    if (status === "active") faults = faults.filter((f) => f.status === "open" || f.status === "claimed");
    const rows = [];
    for (const f of faults) {
      rows.push(faultRow(f));
      if (discarding.has(f.id)) rows.push(discardRow(f));
      if (expanded.has(f.id)) rows.push(await detailRow(f));
    }
    const body = $("#faults tbody");
    const html = rows.map((r) => r.outerHTML).join("");
    if (html !== shown || !faults.length) {
      // Keep the keyboard focus (a reason being typed) across the refresh.
      const focusedRow = document.activeElement?.closest?.("tr[data-discard-of]");
      const focusOf = focusedRow?.dataset.discardOf;
      body.replaceChildren(...rows);
      shown = html;
      if (focusOf) {
        const input = body.querySelector(`tr[data-discard-of="${CSS.escape(focusOf)}"] input`);
        input?.focus({ preventScroll: true });
      }
    }
    if (!faults.length) {
      shown = "";
      body.innerHTML = `<tr><td colspan="9" class="muted">No ${escapeHtml(status === "active" ? "open or claimed" : status)} faults.</td></tr>`;
    }
    $("#updated").textContent = `updated ${new Date().toLocaleTimeString()}`;
    document.body.dataset.loaded = String(Date.now());
  } catch (err) {
    toast(`Loading the queue failed: ${err.detail || err.message}`, "error");
  }
}

function init() {
  adoptTokenFromUrl();
  loginViser().catch(() => {}); // the viser cookie, before any viser link is opened
  $("#operator-name").textContent = getOperator();
  const params = new URLSearchParams(window.location.search);
  if (params.has("status")) $("#filter").value = params.get("status");
  $("#filter").onchange = load;
  $("#refresh").onclick = load;
  window.setInterval(() => {
    if ($("#auto").checked && !document.hidden) load();
  }, 3000);
  load();
}

init();

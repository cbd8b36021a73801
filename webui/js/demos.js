// The "My demos" page: the operator's own demonstrations (VR and AV), pending ones first, with
// accept / discard / replay in viser. `demosPath`, `orderDemos` and `demoListRow` are pure views;
// `main()` (demos.html) fetches, wires the buttons and refreshes.
import {
  adoptTokenFromUrl,
  api,
  errorText,
  getOperator,
  guarded,
  loginViser,
  openViser,
  toast,
} from "./api.js";
import { patchRows } from "./patch.js";
import { $, badge, el, emptyRow, formatAge, orDash, route } from "./util.js";

const COLUMNS = 9;
const REFRESH_MS = 5000;
const LIMIT = 500;
const TAB_WAIT_MS = 60000; // how long a replay waits for its new viser tab to connect

/** `GET /api/demos` for one operator's demos (every status, or one). */
export function demosPath(operator, status = "") {
  const path = route`/api/demos?operator=${operator}&limit=`;
  return `${path}${LIMIT}${status ? route`&status=${status}` : ""}`;
}

/** Pending first (they wait for the operator), then newest first; rollouts are not demos. */
export function orderDemos(demos) {
  const rank = (d) => (d.status === "pending" ? 0 : 1);
  return demos
    .filter((d) => d.mode !== "rollout")
    .sort((a, b) => rank(a) - rank(b) || b.created_at - a.created_at);
}

/** Where a demo was recorded: its fault (AV) or its scene (VR). */
export function demoWhere(demo) {
  if (demo.fault_id) return `fault ${demo.fault_id}`;
  return demo.scene_id ? `scene ${demo.scene_id}` : "–";
}

/**
 * One demo: id, status, mode, scene or fault, input, steps, success, age, and Accept (not when
 * accepted), Discard (not when rejected) and Replay in viser. `nowS`: the time to age it at.
 */
export function demoListRow(demo, { nowS, onAccept, onDiscard, onReplay }) {
  const button = (text, act, onclick, className, disabled = false) =>
    el("button", { dataset: { act }, className, onclick, disabled }, text);
  return el(
    "tr",
    { dataset: { demo: demo.id, status: demo.status } },
    el("td", { className: "mono", title: demo.id, text: demo.id }),
    el("td", {}, badge(demo.status)),
    el("td", { text: (demo.mode || "").toUpperCase() }),
    el("td", { className: "mono", text: demoWhere(demo) }),
    el("td", { text: orDash(demo.input_device) }),
    el("td", { className: "num", text: orDash(demo.n_steps) }),
    el("td", { text: demo.success ? "yes" : "no" }),
    el("td", { className: "age", text: `${formatAge(nowS - demo.created_at)} ago` }),
    el(
      "td",
      {},
      el(
        "div",
        { className: "row" },
        button("Accept", "accept", onAccept, "primary", demo.status === "accepted"),
        button("Discard", "discard", onDiscard, "danger", demo.status === "rejected"),
        button("Replay in viser", "replay", onReplay),
      ),
    ),
  );
}

/** The table's rows: one per demo, or a sentence when there is none. */
export function demoRows(demos, actionsFor, nowS) {
  if (!demos.length) return [emptyRow(COLUMNS, "No demonstrations recorded under this operator yet.")];
  return demos.map((d) => demoListRow(d, { nowS, ...actionsFor(d) }));
}

/** Wait until a viser tab shows the session (`clients` counts them), or give up. */
async function tabAttached(sessionId) {
  const until = Date.now() + TAB_WAIT_MS;
  while (Date.now() < until) {
    const s = await api(route`/api/sessions/${sessionId}`);
    if (s.clients > 0) return true;
    await new Promise((resolve) => window.setTimeout(resolve, 500));
  }
  return false;
}

/** Replay in a viser tab of its own: a VR session closed with its tab, then the replay in it. */
async function replay(demo) {
  const session = await api("/api/sessions", {
    method: "POST",
    body: { mode: "vr", operator: getOperator(), input_device: "keyboard", close_with_tab: true },
  });
  await openViser(session, "the replay in viser");
  if (!(await tabAttached(session.id))) throw new Error("the viser tab did not open (pop-ups blocked?)");
  await api(route`/api/demos/${demo.id}/replay`, { method: "POST", body: { session_id: session.id } });
  toast(`Replaying ${demo.id} in viser`, "ok");
}

/** Wire the page: the filter, the refresh loop and every row's buttons. */
export function main() {
  const review = (demo, verb, done) =>
    guarded(`${verb === "accept" ? "Accepting" : "Discarding"} the demo`, async () => {
      await api(route`/api/demos/${demo.id}/${verb}`, { method: "POST", body: { reviewer: getOperator() } });
      toast(`Demo ${demo.id} ${done}`, "ok");
      await load();
    });
  const actionsFor = (demo) => ({
    onAccept: () => review(demo, "accept", "accepted"),
    onDiscard: () => review(demo, "reject", "discarded"),
    onReplay: () => guarded("Replaying the demo", () => replay(demo)),
  });

  async function load() {
    try {
      const demos = orderDemos(await api(demosPath(getOperator(), $("#filter").value)));
      patchRows($("#demos tbody"), demoRows(demos, actionsFor, Date.now() / 1000));
      $("#updated").textContent = `updated ${new Date().toLocaleTimeString()}`;
      document.body.dataset.loaded = String(Date.now());
    } catch (err) {
      toast(`Loading the demos failed: ${errorText(err)}`, "error");
    }
  }

  adoptTokenFromUrl();
  loginViser().catch(() => {}); // the viser cookie, before a replay opens a viser tab
  $("#operator-name").textContent = getOperator();
  $("#filter").onchange = load;
  $("#refresh").onclick = load;
  window.setInterval(() => {
    if (!document.hidden) load();
  }, REFRESH_MS);
  load();
}

// The fault queue's views: pure functions from the server's faults, demos and sessions to table
// rows, with the user's actions passed in as callbacks. queue.js fetches and wires them.
import { badge, el, emptyRow, formatAge, orDash, route } from "./util.js";

export const FAULT_COLUMNS = 9;
const DEMO_COLUMNS = 8;
const ACTIVE = ["open", "claimed"];

/** The `GET /api/faults` path for the filter ("active" and "" ask for all, filtered here). */
export function faultsPath(filter) {
  return filter === "active" || filter === "" ? "/api/faults" : route`/api/faults?status=${filter}`;
}

/** The faults the filter shows: "active" keeps the open and the claimed ones. */
export function visibleFaults(faults, filter) {
  return filter === "active" ? faults.filter((f) => ACTIVE.includes(f.status)) : faults;
}

/** What an empty queue says for the filter. */
export function emptyQueueRow(filter) {
  const which = filter === "active" ? "open or claimed" : filter;
  return emptyRow(FAULT_COLUMNS, `No ${which} faults.`);
}

function button(text, act, onclick, className) {
  return el("button", { dataset: { act }, className, onclick }, text);
}

function thumbnail(fault) {
  if (!fault.thumbnail_url) return el("span", { className: "muted", text: "–" });
  // loading before src: the browser decides on lazy loading when the source is set
  return el("img", {
    className: "thumb",
    alt: `top view of ${fault.scene_id}`,
    attrs: { loading: "lazy" },
    src: fault.thumbnail_url,
  });
}

/** Is the fault claimed by an operator other than `operator` (then it is theirs to work on)? */
export function heldByOther(fault, operator) {
  return fault.status === "claimed" && Boolean(fault.claimed_by) && fault.claimed_by !== operator;
}

/** The full fault id (never cut: inference faults share their first characters) and a copy. */
function faultId(fault, onCopy) {
  return el(
    "td",
    { className: "mono fault-id", title: fault.id },
    el("span", { className: "id", text: fault.id }),
    onCopy && el("button", { className: "copy", dataset: { act: "copy" }, title: "Copy the fault id", onclick: onCopy }, "Copy"),
  );
}

/**
 * One fault: thumbnail, id, status, age, policy, demo counts, claimant and the buttons its state
 * allows. `mine`: this browser holds its claim; `expanded`: its demos are shown; `operator`: who
 * uses this page. A fault another operator holds offers Take over, and its Discard is disabled
 * with the reason in its tooltip (the server would answer 409).
 */
export function faultRow(
  fault,
  { mine, expanded, operator, onClaim, onRelease, onToggleDemos, onDiscard, onTakeOver, onCopy },
) {
  const open = fault.status === "open";
  const others = heldByOther(fault, operator);
  const releasable = fault.status === "claimed" && Boolean(mine) && !others;
  const discard = ACTIVE.includes(fault.status) && button("Discard…", "discard", onDiscard, "danger");
  if (discard && others) {
    discard.disabled = true;
    discard.title = `${fault.claimed_by} holds this fault: only they may discard it (or take it over first)`;
  }
  return el(
    "tr",
    { dataset: { fault: fault.id } },
    el("td", {}, thumbnail(fault)),
    faultId(fault, onCopy),
    el("td", {}, badge(fault.status)),
    el("td", { className: "age", text: formatAge(fault.age_s) }),
    el("td", { text: fault.policy_version || "–" }),
    el("td", { className: "num accepted", text: `${fault.accepted_demos} / ${fault.required_demos}` }),
    el("td", { className: "num pending", text: String(fault.pending_demos) }),
    el("td", { text: fault.claimed_by || "–" }),
    el(
      "td",
      {},
      el(
        "div",
        { className: "row" },
        open && button("Claim", "claim", onClaim, "primary"),
        releasable && button("Release", "release", onRelease),
        others && button("Take over", "takeover", onTakeOver),
        button(expanded ? "Hide demos" : "Demos", "demos", onToggleDemos),
        discard,
      ),
    ),
  );
}

/** One demonstration of a fault: its review state, and accept / reject / replay. */
export function demoRow(demo, { onReview, onReplay }) {
  const review = (text, verb, done, className) => {
    const b = button(text, verb, () => onReview(verb), className);
    b.disabled = demo.status === done;
    return b;
  };
  return el(
    "tr",
    { dataset: { demo: demo.id } },
    el("td", { className: "mono", text: demo.id }),
    el("td", {}, badge(demo.status)),
    el("td", { text: demo.operator }),
    el("td", { text: demo.input_device }),
    el("td", { className: "num", text: orDash(demo.n_steps) }),
    el("td", { text: demo.success ? "yes" : "no" }),
    el("td", { className: "num", text: typeof demo.return === "number" ? demo.return.toFixed(3) : "–" }),
    el(
      "td",
      {},
      el(
        "div",
        { className: "row" },
        review("Accept", "accept", "accepted"),
        review("Reject", "reject", "rejected", "danger"),
        button("Replay in viser", "replay", onReplay),
      ),
    ),
  );
}

/** The line about this browser's AV session for the fault, with its open buttons. */
function sessionLine(session, { onViser, onXr, onXrEmulated }) {
  return el(
    "div",
    { className: "row session", dataset: { session: session.id } },
    "Your AV session ",
    el("span", { className: "mono", text: session.id }),
    ` · step ${orDash(session.state?.step)} · `,
    badge(session.state?.recording),
    session.fault_taken_over_by &&
      el("b", {
        className: "warn taken-over",
        text: ` taken over by ${session.fault_taken_over_by}: recordings here no longer count for this fault `,
      }),
    button("Open in viser", "viser", onViser),
    button("Open the WebXR client", "xr", onXr),
    button("WebXR (emulated headset)", "xr-emulate", onXrEmulated),
  );
}

/**
 * The row under an expanded fault: this browser's AV session (when it has one) and the fault's
 * demonstrations; `demoActions(demo)` gives each demo row its callbacks.
 */
export function detailRow(fault, { demos, session, sessionActions, demoActions }) {
  const rows = demos.length
    ? demos.map((d) => demoRow(d, demoActions(d)))
    : [emptyRow(DEMO_COLUMNS, "No demonstrations recorded for this fault yet.")];
  const head = ["Demo", "Status", "Operator", "Input", "Steps", "Success", "Return", ""].map((text) =>
    el("th", { className: ["Steps", "Return"].includes(text) ? "num" : undefined, text }),
  );
  const table = el(
    "table",
    { className: "demos" },
    el("thead", {}, el("tr", {}, head)),
    el("tbody", {}, rows),
  );
  return el(
    "tr",
    { className: "detail", dataset: { detailOf: fault.id } },
    el("td", { colSpan: FAULT_COLUMNS }, session && sessionLine(session, sessionActions), table),
  );
}

/**
 * A yes/no question under a fault (the discard's last step, a take-over): `question` is the
 * sentence, `yes` the confirming button's text; `kind` names the row (`data-confirm-of` + kind).
 */
export function confirmRow(fault, { kind, question, yes, onYes, onNo }) {
  return el(
    "tr",
    { className: "detail confirm", dataset: { confirmOf: fault.id, confirm: kind } },
    el(
      "td",
      { colSpan: FAULT_COLUMNS },
      el(
        "div",
        { className: "row" },
        el("span", { className: "question", text: question }),
        button(yes, "yes", onYes, "danger"),
        button("Cancel", "no", onNo),
      ),
    ),
  );
}

/** The question a discard asks before it is sent. */
export function discardQuestion(fault, reason) {
  return `Discard fault ${fault.id} (“${reason}”)? It leaves the queue for good and asks for no more demonstrations.`;
}

/** The question a take-over asks: the holder is told and their demos stop counting. */
export function takeOverQuestion(fault) {
  return (
    `Take fault ${fault.id} over from ${fault.claimed_by}? Their session is told, and what they ` +
    "record from now on no longer counts for this fault."
  );
}

/**
 * The discard form under a fault: a reason (kept across refreshes by `onInput`), submit, cancel.
 * `onSubmit(reason)` gets the trimmed reason; `onCancel(row)` gets this row to take away.
 */
export function discardRow(fault, reason, { onInput, onSubmit, onCancel }) {
  const input = el("input", {
    name: "reason",
    required: true,
    minLength: 3,
    size: 50,
    placeholder: "e.g. sensor glitch, part missing",
    value: reason,
  });
  input.oninput = () => onInput(input.value);
  const cancel = el("button", { type: "button", dataset: { act: "cancel" } }, "Cancel");
  const form = el(
    "form",
    { className: "row discard-form" },
    el("label", {}, "Why does this fault need no demonstrations? ", input),
    el("button", { type: "submit", className: "danger" }, "Discard fault"),
    cancel,
  );
  form.onsubmit = (ev) => {
    ev.preventDefault();
    onSubmit(input.value.trim());
  };
  const row = el(
    "tr",
    { className: "detail", dataset: { discardOf: fault.id } },
    el("td", { colSpan: FAULT_COLUMNS }, form),
  );
  cancel.onclick = () => onCancel(row);
  return row;
}

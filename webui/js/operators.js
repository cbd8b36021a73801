// The operator stats page (operators.html): human effort per operator and, per policy version,
// the success it gained per human hour (GET /api/operators; the figures are docs/server.md's
// "Effort accounting"). Pure views first, then `main()`, which fetches and wires the page.
import { adoptTokenFromUrl, api, errorText, getOperator, toast } from "./api.js";
import { $, el, emptyRow, route } from "./util.js";

const DASH = "–";
const TIMING_NAMES = { recording: "recorder's clock", wall_time: "first → last step", steps: "steps × control period", untimed: "untimed" };

/** Seconds as a person reads a duration: "4.2 s", "42 s", "3 min 05 s", "1 h 02 min"; "–" for none. */
export function formatDuration(seconds) {
  if (seconds === null || seconds === undefined) return DASH;
  const s = Math.round(seconds);
  if (s < 60) return seconds < 10 && seconds > 0 ? `${seconds.toFixed(1)} s` : `${s} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min ${String(s % 60).padStart(2, "0")} s`;
  return `${Math.floor(s / 3600)} h ${String(Math.floor((s % 3600) / 60)).padStart(2, "0")} min`;
}

/** A success-rate change (a fraction) in percentage points: "+30.0 pp", "−4.5 pp/h"; "–" for none. */
export function formatGain(fraction, suffix = "") {
  if (fraction === null || fraction === undefined) return DASH;
  const points = fraction * 100;
  const sign = points > 0 ? "+" : points < 0 ? "−" : "±";
  return `${sign}${Math.abs(points).toFixed(1)} pp${suffix}`;
}

/** A success rate with its episode count: "50 % of 40"; "not run" without inference episodes. */
export function formatSuccess(rate, episodes) {
  if (rate === null || rate === undefined || !episodes) return "not run";
  return `${Math.round(rate * 100)} % of ${episodes}`;
}

const cell = (text, num = false, title = undefined) =>
  el("td", { className: num ? "num" : undefined, text, attrs: { title } });

/** One operator's row; `onSelect(name)` opens their demos, `me` marks this browser's operator. */
export function operatorRow(o, { onSelect, me = false, selected = false } = {}) {
  const name = o.operator || "(no name)";
  const claims = o.fault_claims ? `${o.fault_claims} · ${formatDuration(o.claim_s)}` : DASH;
  const timing = Object.entries(o.timing || {})
    .map(([k, n]) => `${n} by ${TIMING_NAMES[k] || k}`)
    .join(", ");
  return el(
    "tr",
    { dataset: { operator: o.operator }, attrs: { "aria-current": selected && "true" } },
    el(
      "td",
      {},
      el("button", {
        text: name,
        disabled: !o.operator, // episodes stored without a name have no page of their own
        attrs: { title: "show this operator's demos" },
        on: { click: () => onSelect?.(o.operator) },
      }),
      me && el("span", { className: "badge ok", text: "you" }),
    ),
    cell(String(o.demos_recorded), true),
    cell(String(o.demos_accepted), true),
    cell(String(o.demos_rejected), true),
    cell(String(o.demos_pending), true),
    cell(formatDuration(o.teleop_s), true, timing ? `timed: ${timing}` : undefined),
    cell(claims, true),
    cell(o.faults_cleared ? formatDuration(o.claim_to_accept_s) : DASH, true),  // no resolved claim: no time
    cell(String(o.faults_cleared), true),
    cell(formatDuration(o.human_s), true),
    cell(o.accepted_per_hour === null || o.accepted_per_hour === undefined ? DASH : o.accepted_per_hour.toFixed(1), true),
  );
}

/** The operators table's body rows (an empty table says how it fills). */
export function operatorRows(operators, { onSelect, me, selected } = {}) {
  if (!operators.length) return [emptyRow(11, "No demos recorded and no faults claimed yet.")];
  return operators.map((o) =>
    operatorRow(o, { onSelect, me: o.operator === me, selected: o.operator === selected }),
  );
}

/** One policy version's row: its demos and their human time, its success and the gain per hour. */
export function versionRow(v) {
  const who = Object.entries(v.operators || {})
    .sort((a, b) => b[1] - a[1])
    .map(([name, s]) => `${name || "(no name)"} ${formatDuration(s)}`)
    .join(", ");
  const from = v.demos_from === "selection replayed" ? "its demo selection, replayed before it was made" : v.demos_from;
  return el(
    "tr",
    { dataset: { version: v.version } },
    cell(v.version),
    cell(String(v.demos), true, `demos from ${from}${v.missing_demos ? `; ${v.missing_demos} not in this store` : ""}`),
    cell(formatDuration(v.human_s), true, who ? `by ${who}` : undefined),
    cell(`${v.new_demos} · ${formatDuration(v.new_human_s)}`, true),
    cell(formatSuccess(v.success_rate, v.inference_episodes), true),
    cell(v.baseline_version || DASH),
    cell(formatGain(v.success_gain), true),
    cell(formatGain(v.gain_per_human_hour, "/h"), true),
    cell(formatGain(v.gain_per_new_human_hour, "/h"), true),
  );
}

export function versionRows(versions) {
  if (!versions.length) return [emptyRow(9, "No policy versions yet: train one from the start page.")];
  return versions.map(versionRow);
}

/** The one-line summary above the tables. */
export function totalsText(t) {
  return (
    `${t.operators} operator${t.operators === 1 ? "" : "s"} · ${t.demos_recorded} demos ` +
    `(${t.demos_accepted} accepted, ${t.demos_rejected} rejected, ${t.demos_pending} pending) · ` +
    `${formatDuration(t.human_s)} of human time · ${t.faults_cleared} fault${t.faults_cleared === 1 ? "" : "s"} cleared`
  );
}

/** One demo of the selected operator, with what it cost. */
export function episodeRow(e) {
  return el(
    "tr",
    { dataset: { episode: e.id } },
    cell(e.id),
    cell(e.mode),
    el("td", {}, el("span", { className: `badge ${e.status}`, text: e.status })),
    cell(e.fault_id || DASH),
    cell(String(e.n_steps), true),
    cell(formatDuration(e.teleop_s), true, TIMING_NAMES[e.timing] || e.timing),
    cell(formatDuration(e.human_s), true),
  );
}

export function episodeRows(episodes) {
  if (!episodes.length) return [emptyRow(7, "No demos: this operator only claimed faults.")];
  return episodes.map(episodeRow);
}

async function showOperator(name, state) {
  state.selected = name;
  const detail = await api(route`/api/operators/${name}`);
  $("#detail-name").textContent = name || "(no name)";
  $("#episodes tbody").replaceChildren(...episodeRows(detail.episodes));
  $("#detail").hidden = false;
}

async function refresh(state) {
  const report = await api("/api/operators");
  const onSelect = (name) =>
    showOperator(name, state)
      .then(() => refresh(state))
      .catch((err) => toast(`Operator ${name}: ${errorText(err)}`, "error"));
  $("#totals").textContent = totalsText(report.totals);
  $("#operators tbody").replaceChildren(
    ...operatorRows(report.operators, { onSelect, me: getOperator(), selected: state.selected }),
  );
  $("#versions tbody").replaceChildren(...versionRows(report.versions));
  $("#updated").textContent = `updated ${new Date().toLocaleTimeString()}`;
}

/** operators.html: load the report, refresh on demand. */
export function main() {
  adoptTokenFromUrl();
  const state = { selected: null };
  const load = () => refresh(state).catch((err) => toast(`Operator stats: ${errorText(err)}`, "error"));
  $("#refresh").addEventListener("click", load);
  load();
}

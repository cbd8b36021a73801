// The training panel's pure views: a job's row (and its whole error beneath it), a policy's row,
// the method choices (GET /api/train/methods), the start request, what the demos check says before submit (GET /api/train/requirements) and
// how long the success chart waits after a failure. `training.js` wires them into the page.
import { badge, el, emptyRow, formatEta, formatNumber, formatPercent, formatSteps } from "./util.js";

const CANCELLABLE = ["queued", "running"];
export const JOB_COLUMNS = 9;
const POLICY_COLUMNS = 6;
const STATS_MIN_MS = 10000;
const STATS_MAX_MS = 300000;

/** How far a job is: steps done, the total, and the progress bar's value (full once done). */
export function jobProgress(job) {
  const p = job.progress || {};
  const total = p.total || job.steps || 0;
  const step = p.step || 0;
  return { step, total, value: job.status === "done" ? total || 1 : step };
}

/** One training job; `onCancel(job, button)` is offered while it is queued or running. */
export function jobRow(job, { onCancel }) {
  const p = job.progress || {};
  const { step, total, value } = jobProgress(job);
  const status = badge(job.status);
  if (job.error) status.title = job.error;
  let cancel = null;
  if (CANCELLABLE.includes(job.status)) {
    cancel = el("button", { dataset: { act: "cancel" } }, "Cancel");
    cancel.onclick = () => onCancel(job, cancel);
  }
  return el(
    "tr",
    { dataset: { job: job.job_id, status: job.status } },
    el("td", { className: "mono", text: job.job_id }),
    el("td", { text: job.method }),
    el("td", {}, status),
    el(
      "td",
      {},
      el("progress", { max: total || 1, value }),
      " ",
      el("span", { className: "step", text: formatSteps(step, total) }),
    ),
    el("td", { className: "num", text: formatNumber(p.mean_reward) }),
    el("td", { className: "num", text: formatPercent(p.success) }),
    el("td", { className: "num", text: formatEta(p.eta_s, job.status) }),
    el("td", { className: "mono", text: job.policy_version || "" }),
    el("td", {}, cancel),
  );
}

/** The whole error of a failed job (or the service's note), in a row of its own that wraps. */
export function jobNoteRow(job) {
  const text = job.error || job.message;
  if (!text) return null;
  return el(
    "tr",
    { className: "job-note", dataset: { noteFor: job.job_id } },
    el("td", { colSpan: JOB_COLUMNS, className: job.error ? "note error" : "note", text }),
  );
}

/** One registered policy: the active one says so, the others offer `onActivate(policy)`. */
export function policyRow(policy, { onActivate }) {
  const m = policy.metrics || {};
  const state = policy.active
    ? badge("ok", "active")
    : el("button", { dataset: { act: "activate" }, onclick: () => onActivate(policy) }, "Activate");
  return el(
    "tr",
    { dataset: { version: policy.version } },
    el("td", { className: "mono", text: policy.version }),
    el("td", { text: policy.method }),
    el("td", { text: policy.created_at }),
    el("td", { className: "num", text: formatPercent(m.final_success) }),
    el("td", { className: "num", text: formatNumber(m.final_reward) }),
    el("td", {}, state),
  );
}

/** The jobs table, newest first; a job with an error or a note has it in full beneath. */
export function jobRows(jobs, actions) {
  if (!jobs.length) return [emptyRow(JOB_COLUMNS, "No training jobs yet.")];
  return jobs
    .slice()
    .reverse()
    .flatMap((job) => [jobRow(job, actions), jobNoteRow(job)].filter(Boolean));
}

/** The policies table, newest first. */
export function policyRows(policies, actions) {
  if (!policies.length) return [emptyRow(POLICY_COLUMNS, "No policies yet: train one above.")];
  return policies
    .slice()
    .reverse()
    .map((p) => policyRow(p, actions));
}

// The paper's three keep the names the start page always gave them; the others show their config.
const METHOD_LABELS = { ref: "REF (RL-IL + fault demos)", rl_il: "RL-IL", rl: "RL (PPO)" };
const METHOD_TEXT_MAX = 72;

/** One `<option>` per method of `GET /api/train/methods`, in its order: the label (the name and
 * the start of its description) and the whole description as the tooltip. */
export function methodOptions(methods) {
  return methods.map(({ name, description }) => {
    let text = METHOD_LABELS[name] ?? (description ? `${name}: ${description}` : name);
    if (text.length > METHOD_TEXT_MAX) text = `${text.slice(0, METHOD_TEXT_MAX - 1)}…`;
    return el("option", { value: name, text, title: description || name });
  });
}

/** The body of a `POST /api/train` from the form's values (no steps: the server's default). */
export function trainRequest(method, stepsText, selection = "config") {
  const steps = Number.parseInt(stepsText, 10);
  const body = { method, selection };
  return Number.isFinite(steps) ? { ...body, steps } : body;
}

/**
 * What the start form offers for a demos check (`GET /api/train/requirements`, or null while
 * none has answered): whether Start is enabled, the sentence to show and its kind, and whether
 * to offer "Train on what there is" (a strict selection that has some demos, but too few).
 */
export function submitState(needs) {
  if (!needs) return { disabled: false, kind: "muted", text: "", offerAvailable: false };
  if (needs.error) {
    const text = `Could not check the demos: ${needs.error}`;
    return { disabled: false, kind: "warn", text, offerAvailable: false };
  }
  if (needs.ready) return { disabled: false, kind: "ok", text: needs.message, offerAvailable: false };
  return {
    disabled: true,
    kind: "warn",
    text: needs.message,
    offerAvailable: needs.strict && needs.total > 0,
  };
}

/** The wait before the success chart's next fetch: 10 s, doubled per failure, at most 5 min. */
export function statsDelay(failures) {
  return Math.min(STATS_MIN_MS * 2 ** Math.max(failures, 0), STATS_MAX_MS);
}

/** The line under the chart after `failures` failed fetches (none after a success). */
export function statsNote(error, failures) {
  if (!error) return "";
  const seconds = Math.round(statsDelay(failures) / 1000);
  return `The success chart is unavailable: ${error} (next try in ${seconds} s).`;
}

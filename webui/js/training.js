// The landing page's "Training & policies" panel: start a job, its live progress (polls
// GET /api/train) with a Cancel button per queued or running job, the policy list with
// activate buttons, and the per-version success plot (GET /api/inference/stats.png, shown
// only when the server answers it). `jobRow` and `policyRow` are pure views; `main()`
// (index.html) wires the panel.
import { api, guarded, toast } from "./api.js";
import {
  $,
  badge,
  el,
  emptyRow,
  formatEta,
  formatNumber,
  formatPercent,
  formatSteps,
  route,
} from "./util.js";

const POLL_MS = 1000;
const STATS_POLL_MS = 10000;
const STATS_URL = "/api/inference/stats.png";
const CANCELLABLE = ["queued", "running"];
const JOB_COLUMNS = 9;
const POLICY_COLUMNS = 6;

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
    el("td", { className: "mono", text: job.policy_version || (job.error ? job.error.slice(0, 60) : "") }),
    el("td", {}, cancel),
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

/** The jobs table, newest first. */
export function jobRows(jobs, actions) {
  if (!jobs.length) return [emptyRow(JOB_COLUMNS, "No training jobs yet.")];
  return jobs
    .slice()
    .reverse()
    .map((job) => jobRow(job, actions));
}

/** The policies table, newest first. */
export function policyRows(policies, actions) {
  if (!policies.length) return [emptyRow(POLICY_COLUMNS, "No policies yet: train one above.")];
  return policies
    .slice()
    .reverse()
    .map((p) => policyRow(p, actions));
}

/** The body of a `POST /api/train` from the form's values (no steps: the server's default). */
export function trainRequest(method, stepsText) {
  const steps = Number.parseInt(stepsText, 10);
  return Number.isFinite(steps) ? { method, steps } : { method };
}

/** Poll `GET path` and redraw `tbody` with `rows(answer)` only when the answer changed. */
function tableRefresher(path, tbody, rows) {
  let shown = "";
  return async () => {
    let answer;
    try {
      answer = await api(path);
    } catch {
      return;
    }
    const text = JSON.stringify(answer);
    if (text === shown) return; // unchanged: leave the table alone
    shown = text;
    $(tbody).replaceChildren(...rows(answer));
  };
}

/** The success plot, shown exactly when the server answers it with an image. */
function statsRefresher() {
  let version = "";
  return async () => {
    let res;
    try {
      res = await fetch(STATS_URL, { method: "GET", cache: "no-store" });
    } catch {
      res = null;
    }
    const figure = $("#stats-figure");
    if (!res || !res.ok || !(res.headers.get("content-type") || "").startsWith("image/")) {
      figure.hidden = true;
      return;
    }
    const blob = await res.blob();
    const seen = `${blob.size}:${res.headers.get("etag") || res.headers.get("last-modified") || ""}`;
    if (seen !== version) {
      version = seen;
      const img = $("#stats-plot");
      if (img.src.startsWith("blob:")) URL.revokeObjectURL(img.src);
      img.src = URL.createObjectURL(blob);
    }
    figure.hidden = false;
  };
}

/** Wire the training panel: the start form, the job and policy tables, the plot. */
export function main() {
  const jobActions = {
    onCancel: (job, button) => {
      button.disabled = true;
      guarded("Cancelling the training job", async () => {
        const done = await api(route`/api/train/${job.job_id}/cancel`, { method: "POST" });
        toast(`Training job ${done.job_id} is ${done.status}`, "ok");
      }).finally(refreshJobs);
    },
  };
  const policyActions = {
    onActivate: (policy) =>
      guarded("Activating the policy", async () => {
        await api(route`/api/policies/${policy.version}/activate`, { method: "POST" });
        toast(`Policy ${policy.version} is active`, "ok");
        refreshPolicies();
      }),
  };
  const refreshJobs = tableRefresher("/api/train", "#jobs tbody", (jobs) => jobRows(jobs, jobActions));
  const refreshPolicies = tableRefresher("/api/policies", "#policies tbody", (policies) =>
    policyRows(policies, policyActions),
  );
  const refreshStats = statsRefresher();
  const refresh = () => {
    refreshJobs();
    refreshPolicies();
  };

  $("#train-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const button = $("#train-start");
    button.disabled = true;
    guarded("Starting training", async () => {
      const body = trainRequest($("#train-method").value, $("#train-steps").value);
      const job = await api("/api/train", { method: "POST", body });
      toast(`Training job ${job.job_id} is ${job.status}`, "ok");
    }).finally(() => {
      button.disabled = false;
      refresh();
    });
  });
  refresh();
  refreshStats();
  window.setInterval(refresh, POLL_MS);
  window.setInterval(refreshStats, STATS_POLL_MS);
}

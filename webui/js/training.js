// The landing page's "Training & policies" panel: start a job, its live progress (polls
// GET /api/train) with a Cancel button per queued or running job, the policy list with
// activate buttons, and the per-version success plot (GET /api/inference/stats.png, shown
// only when the server answers it).
import { api, escapeHtml, guarded, toast } from "./api.js";

const $ = (sel) => document.querySelector(sel);
const POLL_MS = 1000;
const STATS_URL = "/api/inference/stats.png";
const CANCELLABLE = ["queued", "running"];

function fmt(value, digits = 3, sign = true) {
  if (value === null || value === undefined) return "–";
  return `${sign && value >= 0 ? "+" : ""}${Number(value).toFixed(digits)}`;
}

function eta(seconds, status) {
  if (status !== "running" || seconds === null || seconds === undefined) return "–";
  const s = Math.max(0, Math.round(seconds));
  return s < 90 ? `${s} s` : `${Math.floor(s / 60)} min`;
}

function jobRow(job) {
  const p = job.progress || {};
  const total = p.total || job.steps || 0;
  const step = p.step || 0;
  const value = job.status === "done" ? total || 1 : step;
  const tr = document.createElement("tr");
  tr.dataset.job = job.job_id;
  tr.dataset.status = job.status;
  const why = job.error ? ` title="${escapeHtml(job.error)}"` : "";
  tr.innerHTML = `<td class="mono">${escapeHtml(job.job_id)}</td><td>${escapeHtml(job.method)}</td>
    <td><span class="badge ${escapeHtml(job.status)}"${why}>${escapeHtml(job.status)}</span></td>
    <td><progress max="${total || 1}" value="${value}"></progress>
      <span class="step">${step.toLocaleString()}${total ? ` / ${total.toLocaleString()}` : ""}</span></td>
    <td class="num">${fmt(p.mean_reward)}</td>
    <td class="num">${p.success === null || p.success === undefined ? "–" : `${Math.round(100 * p.success)} %`}</td>
    <td class="num">${eta(p.eta_s, job.status)}</td>
    <td class="mono">${escapeHtml(job.policy_version || (job.error ? job.error.slice(0, 60) : ""))}</td>
    <td>${CANCELLABLE.includes(job.status) ? '<button data-act="cancel">Cancel</button>' : ""}</td>`;
  const cancel = tr.querySelector('[data-act="cancel"]');
  if (cancel) {
    cancel.onclick = () => {
      cancel.disabled = true;
      guarded("Cancelling the training job", async () => {
        const done = await api(`/api/train/${encodeURIComponent(job.job_id)}/cancel`, { method: "POST" });
        toast(`Training job ${done.job_id} is ${done.status}`, "ok");
      }).finally(refreshJobs);
    };
  }
  return tr;
}

let jobsShown = "";
async function refreshJobs() {
  let jobs;
  try {
    jobs = await api("/api/train");
  } catch {
    return;
  }
  const text = JSON.stringify(jobs);
  if (text === jobsShown) return; // unchanged: leave the table alone
  jobsShown = text;
  const body = $("#jobs tbody");
  body.innerHTML = jobs.length ? "" : '<tr><td colspan="9" class="muted">No training jobs yet.</td></tr>';
  for (const job of jobs.slice().reverse()) body.append(jobRow(job));
}

let policiesShown = "";
async function refreshPolicies() {
  let policies;
  try {
    policies = await api("/api/policies");
  } catch {
    return;
  }
  const text = JSON.stringify(policies);
  if (text === policiesShown) return;
  policiesShown = text;
  const body = $("#policies tbody");
  body.innerHTML = policies.length ? "" : '<tr><td colspan="6" class="muted">No policies yet: train one above.</td></tr>';
  for (const p of policies.slice().reverse()) {
    const m = p.metrics || {};
    const tr = document.createElement("tr");
    tr.dataset.version = p.version;
    const success = m.final_success === null || m.final_success === undefined ? "–" : `${Math.round(100 * m.final_success)} %`;
    tr.innerHTML = `<td class="mono">${escapeHtml(p.version)}</td><td>${escapeHtml(p.method)}</td>
      <td>${escapeHtml(p.created_at)}</td><td class="num">${success}</td><td class="num">${fmt(m.final_reward)}</td>
      <td>${p.active ? '<span class="badge ok">active</span>' : '<button data-act="activate">Activate</button>'}</td>`;
    const button = tr.querySelector('[data-act="activate"]');
    if (button) {
      button.onclick = () =>
        guarded("Activating the policy", async () => {
          await api(`/api/policies/${encodeURIComponent(p.version)}/activate`, { method: "POST" });
          toast(`Policy ${p.version} is active`, "ok");
          refreshPolicies();
        });
    }
    body.append(tr);
  }
}

let statsVersion = "";
async function refreshStats() {
  // The plot exists once the inference runner has statistics; show it only when it answers 200.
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
  const version = `${blob.size}:${res.headers.get("etag") || res.headers.get("last-modified") || ""}`;
  if (version !== statsVersion) {
    statsVersion = version;
    const img = $("#stats-plot");
    if (img.src.startsWith("blob:")) URL.revokeObjectURL(img.src);
    img.src = URL.createObjectURL(blob);
  }
  figure.hidden = false;
}

function refresh() {
  refreshJobs();
  refreshPolicies();
}

function init() {
  $("#train-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const button = $("#train-start");
    button.disabled = true;
    guarded("Starting training", async () => {
      const steps = Number.parseInt($("#train-steps").value, 10);
      const body = { method: $("#train-method").value };
      if (Number.isFinite(steps)) body.steps = steps;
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
  window.setInterval(refreshStats, 10000);
}

init();

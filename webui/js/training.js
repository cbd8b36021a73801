// The landing page's "Training & policies" panel: the methods (every config the install
// ships, GET /api/train/methods; the page's own three stay if that fails), what the chosen
// method's demos need before submit (GET /api/train/requirements: Start stays disabled until the store has them, with an
// explicit "Train on what there is"), the demo selection, start a job, its live progress (polls
// GET /api/train) with a Cancel button per queued or running job and the whole error of a failed
// one, the policy list with activate buttons, and the per-version success plot (GET
// /api/inference/stats.png; after a failure it says so once and retries with a growing wait).
// The views are `training_views.js`; `main()` (index.html) wires the panel.
import { api, errorText, guarded, toast } from "./api.js";
import { $, route } from "./util.js";
import {
  jobRows,
  methodOptions,
  policyRows,
  statsDelay,
  statsNote,
  submitState,
  trainRequest,
} from "./training_views.js";

const POLL_MS = 1000;
const NEEDS_POLL_MS = 10000; // demos recorded meanwhile (another tab, another operator) count
const STATS_URL = "/api/inference/stats.png";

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

/** Why a chart fetch failed, in the server's words when it sent some. */
async function statsFailure(res) {
  if (!res) return "the studio did not answer";
  try {
    const body = await res.json();
    if (body?.detail) return typeof body.detail === "string" ? body.detail : JSON.stringify(body.detail);
  } catch {
    // not JSON: say the status
  }
  return `HTTP ${res.status}`;
}

/** The success plot: fetched every 10 s; after a failure the last image stays, one line says
 * why, and the next try waits longer (`statsDelay`). */
function startStats() {
  let version = "";
  let failures = 0;
  const tick = async () => {
    let res = null;
    try {
      res = await fetch(STATS_URL, { method: "GET", cache: "no-store" });
    } catch {
      res = null;
    }
    const note = $("#stats-note");
    if (!res || !res.ok || !(res.headers.get("content-type") || "").startsWith("image/")) {
      note.textContent = statsNote(await statsFailure(res), failures);
      note.hidden = false;
      $("#stats-plot").hidden = !$("#stats-plot").src; // the last image stays, if there was one
      $("#stats-figure").hidden = false;
      window.setTimeout(tick, statsDelay(failures));
      failures += 1;
      return;
    }
    failures = 0;
    note.hidden = true;
    note.textContent = "";
    const blob = await res.blob();
    const seen = `${blob.size}:${res.headers.get("etag") || res.headers.get("last-modified") || ""}`;
    if (seen !== version) {
      version = seen;
      const img = $("#stats-plot");
      if (img.src.startsWith("blob:")) URL.revokeObjectURL(img.src);
      img.src = URL.createObjectURL(blob);
    }
    $("#stats-plot").hidden = false;
    $("#stats-figure").hidden = false;
    window.setTimeout(tick, statsDelay(0));
  };
  tick();
}

/** The demos check under the start form: asked again whenever method or selection change. */
function needsChecker() {
  let asked = 0;
  const show = (needs) => {
    const state = submitState(needs);
    const line = $("#train-needs");
    line.textContent = state.text;
    line.className = `needs ${state.kind}`;
    line.dataset.ready = needs && !needs.error ? String(Boolean(needs.ready)) : "";
    $("#train-start").disabled = state.disabled;
    $("#train-available").hidden = !state.offerAvailable;
  };
  return async () => {
    const mine = ++asked;
    const method = $("#train-method").value;
    const selection = $("#train-selection").value;
    const query = new URLSearchParams({ method, selection });
    let needs;
    try {
      needs = await api(`/api/train/requirements?${query}`);
    } catch (err) {
      needs = { error: errorText(err) };
    }
    if (mine === asked) show(needs); // a slower, older answer never overwrites a newer one
  };
}

/** Fill the method list from the install's configs, keeping the chosen one; then `then()`. */
async function loadMethods(then) {
  try {
    const methods = await api("/api/train/methods");
    if (methods.length) {
      const select = $("#train-method");
      const chosen = select.value;
      select.replaceChildren(...methodOptions(methods));
      if (methods.some((m) => m.name === chosen)) select.value = chosen;
    }
  } catch {
    // the page's own three options stay
  }
  then();
}

/** Wire the training panel: the demos check, the start form, the job and policy tables, the plot. */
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
  const checkNeeds = needsChecker();
  const refresh = () => {
    refreshJobs();
    refreshPolicies();
  };

  $("#train-method").addEventListener("change", checkNeeds);
  $("#train-selection").addEventListener("change", checkNeeds);
  $("#train-available").addEventListener("click", () => {
    $("#train-selection").value = "available";
    checkNeeds();
  });
  $("#train-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const button = $("#train-start");
    button.disabled = true;
    guarded("Starting training", async () => {
      const body = trainRequest(
        $("#train-method").value,
        $("#train-steps").value,
        $("#train-selection").value,
      );
      const job = await api("/api/train", { method: "POST", body });
      toast(`Training job ${job.job_id} is ${job.status}`, "ok");
    }).finally(() => {
      checkNeeds(); // enables Start again exactly when the demos allow it
      refresh();
    });
  });
  loadMethods(checkNeeds);
  refresh();
  startStats();
  window.setInterval(refresh, POLL_MS);
  window.setInterval(checkNeeds, NEEDS_POLL_MS);
}

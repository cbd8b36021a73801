// The start page's "Inference" panel: run the active policy in the twin for N episodes or
// continuously (POST /api/inference), each run's progress and success (polls GET
// /api/inference), Stop for a queued or running run (POST /api/inference/{id}/stop: it ends
// after the episode under way). `runRow`, `runRows` and `inferenceRequest` are pure views;
// `main()` (index.html) wires the panel. The success chart beside it is `training.js`'s.
import { api, guarded, toast } from "./api.js";
import { $, badge, el, emptyRow, formatPercent, route } from "./util.js";

const POLL_MS = 1000;
const STOPPABLE = ["queued", "running"];
const RUN_COLUMNS = 7;

/** The body of a `POST /api/inference` from the form: `n` episodes, or a continuous run. */
export function inferenceRequest(episodesText, continuous) {
  if (continuous) return { continuous: true };
  const episodes = Number.parseInt(episodesText, 10);
  return { episodes: Number.isFinite(episodes) && episodes > 0 ? episodes : 1 };
}

/** "3 / 10" for a run of 10 episodes, "3 episodes" for a continuous one. */
export function runProgressText(run) {
  if (run.continuous) return `${run.done} episode${run.done === 1 ? "" : "s"}`;
  return `${run.done} / ${run.episodes}`;
}

/** One inference run; `onStop(run, button)` is offered while it is queued or running. */
export function runRow(run, { onStop }) {
  let stop = null;
  if (STOPPABLE.includes(run.status)) {
    stop = el("button", { dataset: { act: "stop" } }, "Stop");
    stop.onclick = () => onStop(run, stop);
  }
  const status = badge(run.status);
  if (run.error) status.title = run.error;
  const bar = run.continuous ? null : el("progress", { max: run.episodes || 1, value: run.done });
  const success =
    run.done > 0 ? `${formatPercent(run.success_rate)} (${run.successes}/${run.done})` : "–";
  return el(
    "tr",
    { dataset: { run: run.id, status: run.status } },
    el("td", { className: "mono", text: run.id }),
    el("td", { className: "mono", text: run.policy_version || "–" }),
    el("td", {}, status),
    el("td", {}, bar, bar && " ", el("span", { className: "step", text: runProgressText(run) })),
    el("td", { className: "num", text: success }),
    el("td", { className: "num", text: String((run.faults || []).length) }),
    el("td", {}, stop),
  );
}

/** A run's whole error beneath it (a failed or interrupted run says why). */
export function runNoteRow(run) {
  if (!run.error) return null;
  return el(
    "tr",
    { className: "job-note", dataset: { noteFor: run.id } },
    el("td", { colSpan: RUN_COLUMNS, className: "note error", text: run.error }),
  );
}

/** The runs table, newest first. */
export function runRows(runs, actions) {
  if (!runs.length) return [emptyRow(RUN_COLUMNS, "No inference runs yet.")];
  return runs
    .slice()
    .reverse()
    .flatMap((run) => [runRow(run, actions), runNoteRow(run)].filter(Boolean));
}

/** Wire the panel: the start form (episodes or continuous) and the live runs table. */
export function main() {
  let shown = "";
  const refresh = async () => {
    let runs;
    try {
      runs = await api("/api/inference");
    } catch {
      return;
    }
    const text = JSON.stringify(runs);
    if (text === shown) return; // unchanged: the Stop buttons stay under the pointer
    shown = text;
    $("#runs tbody").replaceChildren(...runRows(runs, actions));
  };
  const actions = {
    onStop: (run, button) => {
      button.disabled = true;
      guarded("Stopping the inference run", async () => {
        const stopped = await api(route`/api/inference/${run.id}/stop`, { method: "POST" });
        toast(`Inference run ${stopped.id} is ${stopped.status}`, "ok");
      }).finally(refresh);
    },
  };
  const continuous = $("#infer-continuous");
  continuous.addEventListener("change", () => {
    $("#infer-episodes").disabled = continuous.checked;
  });
  $("#infer-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const button = $("#infer-start");
    button.disabled = true;
    guarded("Starting the inference run", async () => {
      const body = inferenceRequest($("#infer-episodes").value, continuous.checked);
      const run = await api("/api/inference", { method: "POST", body });
      toast(`Inference run ${run.id} is ${run.status}`, "ok");
    }).finally(() => {
      button.disabled = false;
      refresh();
    });
  });
  refresh();
  window.setInterval(refresh, POLL_MS);
}

// The training panel's views: a job's progress and buttons, a policy's row, the start request.
import assert from "node:assert/strict";
import { test } from "node:test";

import {
  jobNoteRow,
  jobProgress,
  jobRow,
  jobRows,
  methodOptions,
  policyRow,
  policyRows,
  statsDelay,
  statsNote,
  submitState,
  trainRequest,
} from "../js/training_views.js";
import { withDocument } from "./fake_dom.mjs";

const running = {
  job_id: "j1",
  method: "rl",
  status: "running",
  steps: 4096,
  progress: { step: 1024, total: 4096, mean_reward: 0.25, success: 0.5, eta_s: 120 },
};

test("jobProgress: a done job's bar is full, an unknown total falls back to the asked steps", () => {
  assert.deepEqual(jobProgress(running), { step: 1024, total: 4096, value: 1024 });
  assert.deepEqual(jobProgress({ status: "done", steps: 100, progress: { step: 90 } }), {
    step: 90,
    total: 100,
    value: 100,
  });
  assert.deepEqual(jobProgress({ status: "queued" }), { step: 0, total: 0, value: 0 });
  assert.equal(jobProgress({ status: "done" }).value, 1);
});

test("jobRow: cells, progress bar and a Cancel button while the job can be cancelled", () =>
  withDocument(() => {
    const cancelled = [];
    const row = jobRow(running, { onCancel: (job, button) => cancelled.push([job.job_id, button]) });
    assert.deepEqual(row.dataset, { job: "j1", status: "running" });
    const cells = row.children.map((td) => td.textContent);
    const steps = ` ${(1024).toLocaleString()} / ${(4096).toLocaleString()}`;
    assert.deepEqual(cells, ["j1", "rl", "running", steps, "+0.250", "50 %", "2 min", "", "Cancel"]);
    const bar = row.querySelector("progress");
    assert.deepEqual([bar.max, bar.value], [4096, 1024]);
    const button = row.querySelector('button[data-act="cancel"]');
    button.click();
    assert.deepEqual(cancelled, [["j1", button]]);
  }));

test("jobRow: a failed job says why in the badge's title and, whole, in a row beneath", () =>
  withDocument(() => {
    const error = "no trainer service is reachable on the bus <script>alert(1)</script>".repeat(2);
    const failed = { job_id: "j2", method: "ref", status: "failed", error };
    const row = jobRow(failed, { onCancel: () => {} });
    assert.equal(row.querySelector(".badge").title, error);
    assert.equal(row.children[7].textContent, "");
    const note = jobNoteRow(failed);
    assert.equal(note.textContent, error, "the whole error, not cut");
    assert.equal(note.children[0].colSpan, 9);
    assert.equal(note.children[0].className, "note error");
    assert.equal(note.dataset.noteFor, "j2");
    assert.equal(note.querySelector("script"), null);
    assert.equal(jobNoteRow(running), null);
    const rows = jobRows([running, failed], { onCancel() {} });
    assert.deepEqual(
      rows.map((r) => r.dataset.job || `note:${r.dataset.noteFor}`),
      ["j2", "note:j2", "j1"],
    );
    assert.equal(row.querySelector("button"), null);
    assert.equal(row.querySelector("script"), null, "the error text is text, not markup");
    assert.equal(row.children[4].textContent, "–");
    assert.equal(row.children[6].textContent, "–");
  }));

test("policyRow: the active policy has a badge, others an Activate button", () =>
  withDocument(() => {
    const activated = [];
    const policy = {
      version: "v3",
      method: "ref",
      created_at: "2026-12-17T10:00:00Z",
      active: false,
      metrics: { final_success: 0.875, final_reward: -0.5 },
    };
    const row = policyRow(policy, { onActivate: (p) => activated.push(p.version) });
    assert.equal(row.dataset.version, "v3");
    assert.deepEqual(
      row.children.map((td) => td.textContent),
      ["v3", "ref", "2026-12-17T10:00:00Z", "88 %", "-0.500", "Activate"],
    );
    row.querySelector('button[data-act="activate"]').click();
    assert.deepEqual(activated, ["v3"]);
    const active = policyRow({ ...policy, active: true, metrics: undefined }, { onActivate: () => {} });
    assert.equal(active.querySelector(".badge").className, "badge ok");
    assert.equal(active.querySelector(".badge").textContent, "active");
    assert.equal(active.children[3].textContent, "–");
  }));

test("jobRows and policyRows list the newest first, or say the table is empty", () =>
  withDocument(() => {
    const rows = jobRows([{ ...running, job_id: "old" }, { ...running, job_id: "new" }], { onCancel() {} });
    assert.deepEqual(rows.map((r) => r.dataset.job), ["new", "old"]);
    assert.equal(jobRows([], {})[0].textContent, "No training jobs yet.");
    assert.equal(policyRows([], {})[0].textContent, "No policies yet: train one above.");
  }));

test("trainRequest sends the selection, and steps only when the field holds a number", () => {
  assert.deepEqual(trainRequest("rl", "4096"), { method: "rl", selection: "config", steps: 4096 });
  assert.deepEqual(trainRequest("ref", "", "available"), { method: "ref", selection: "available" });
  assert.deepEqual(trainRequest("ref", "many", "faults"), { method: "ref", selection: "faults" });
});

const dayOne = {
  method: "ref",
  selection: "config",
  uses_demos: true,
  strict: true,
  ready: false,
  total: 1,
  message: "REF needs 100 accepted random-scene VR demos (you have 1: record 99 more).",
};

test("submitState: Start waits for the demos; too few but some offers what there is", () => {
  assert.deepEqual(submitState(dayOne), {
    disabled: true,
    kind: "warn",
    text: dayOne.message,
    offerAvailable: true,
  });
  const none = submitState({ ...dayOne, total: 0 });
  assert.equal(none.disabled, true);
  assert.equal(none.offerAvailable, false, "nothing to take");
  const nothingAtAll = submitState({ ...dayOne, strict: false, total: 0, selection: "faults" });
  assert.deepEqual([nothingAtAll.disabled, nothingAtAll.offerAvailable], [true, false]);
  const ready = submitState({ ...dayOne, ready: true, message: "REF trains on what there is: 1" });
  assert.deepEqual(ready, {
    disabled: false,
    kind: "ok",
    text: "REF trains on what there is: 1",
    offerAvailable: false,
  });
  assert.equal(submitState(null).disabled, false, "no answer yet: the server decides");
  const failed = submitState({ error: "HTTP 500" });
  assert.deepEqual([failed.disabled, failed.text], [false, "Could not check the demos: HTTP 500"]);
});

test("statsDelay and statsNote: one line after a failure, the wait doubling up to 5 min", () => {
  assert.deepEqual([0, 1, 2, 3, 4, 5, 6, 50].map(statsDelay), [
    10000, 20000, 40000, 80000, 160000, 300000, 300000, 300000,
  ]);
  assert.equal(statsNote("", 3), "");
  assert.equal(
    statsNote("'yerr' must not contain negative values", 1),
    "The success chart is unavailable: 'yerr' must not contain negative values (next try in 20 s).",
  );
});

test("methodOptions: one option per served method, paper names kept, long text cut, tooltip whole", () =>
  withDocument(() => {
    const long = "PPO + Q-filtered BC (constant, no schedule end) + GAIL on 350 VR demos, log sigma floored";
    const options = methodOptions([
      { name: "ref", description: "PPO + BC + GAIL on REF demos", trainer_type: "ppo" },
      { name: "rlpd", description: "SAC in the RLPD recipe", trainer_type: "sac" },
      { name: "rl_il_qfilter", description: long, trainer_type: "ppo" },
      { name: "bare", description: "", trainer_type: "ppo" },
    ]);
    assert.deepEqual(
      options.map((o) => o.value),
      ["ref", "rlpd", "rl_il_qfilter", "bare"],
    );
    assert.equal(options[0].textContent, "REF (RL-IL + fault demos)");
    assert.equal(options[0].title, "PPO + BC + GAIL on REF demos");
    assert.equal(options[1].textContent, "rlpd: SAC in the RLPD recipe");
    assert.equal(options[2].textContent.length, 72);
    assert.ok(options[2].textContent.endsWith("…") && options[2].title === long);
    assert.equal(options[3].textContent, "bare");
    assert.deepEqual(methodOptions([]), []);
  }));

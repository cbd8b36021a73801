// The inference panel's views: a run's row, progress and Stop button, the start request.
import assert from "node:assert/strict";
import { test } from "node:test";

import { inferenceRequest, runNoteRow, runProgressText, runRow, runRows } from "../js/inference.js";
import { withDocument } from "./fake_dom.mjs";

const running = {
  id: "run-1",
  continuous: false,
  episodes: 4,
  policy_version: "v0001-rl-x",
  status: "running",
  done: 2,
  successes: 0,
  success_rate: 0,
  faults: ["fault-a", "fault-b"],
  error: null,
};

test("inferenceRequest: n episodes, or continuous (no episodes then)", () => {
  assert.deepEqual(inferenceRequest("3", false), { episodes: 3 });
  assert.deepEqual(inferenceRequest("", false), { episodes: 1 });
  assert.deepEqual(inferenceRequest("-2", false), { episodes: 1 });
  assert.deepEqual(inferenceRequest("3", true), { continuous: true });
});

test("runRow: progress of n episodes, 0 % success with its count, faults and Stop", () =>
  withDocument(() => {
    const stopped = [];
    const row = runRow(running, { onStop: (run, button) => stopped.push([run.id, button]) });
    assert.deepEqual(row.dataset, { run: "run-1", status: "running" });
    assert.deepEqual(
      row.children.map((td) => td.textContent),
      ["run-1", "v0001-rl-x", "running", " 2 / 4", "0 % (0/2)", "2", "Stop"],
    );
    const bar = row.querySelector("progress");
    assert.deepEqual([bar.max, bar.value], [4, 2]);
    const button = row.querySelector('button[data-act="stop"]');
    button.click();
    assert.deepEqual(stopped, [["run-1", button]]);
  }));

test("runRow: a continuous run counts episodes, no bar; an ended run has no Stop", () =>
  withDocument(() => {
    const endless = { ...running, continuous: true, episodes: null, done: 1, successes: 1, success_rate: 1 };
    const row = runRow(endless, { onStop() {} });
    assert.equal(row.querySelector("progress"), null);
    assert.equal(runProgressText(endless), "1 episode");
    assert.equal(row.children[4].textContent, "100 % (1/1)");
    const done = runRow({ ...running, status: "done", done: 0, faults: [] }, { onStop() {} });
    assert.equal(done.querySelector("button"), null);
    assert.equal(done.children[4].textContent, "–");
  }));

test("runRows: newest first, a failed run's whole error beneath it, or the empty sentence", () =>
  withDocument(() => {
    const failed = { ...running, id: "run-2", status: "failed", error: "no active policy: activate one" };
    const rows = runRows([running, failed], { onStop() {} });
    assert.deepEqual(
      rows.map((r) => r.dataset.run || `note:${r.dataset.noteFor}`),
      ["run-2", "note:run-2", "run-1"],
    );
    assert.equal(runNoteRow(failed).textContent, "no active policy: activate one");
    assert.equal(runNoteRow(running), null);
    assert.equal(runRows([], {})[0].textContent, "No inference runs yet.");
  }));

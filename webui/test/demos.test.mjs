// The "My demos" page's views: the path, pending first, a row's cells and buttons.
import assert from "node:assert/strict";
import { test } from "node:test";

import { demoListRow, demoRows, demosPath, demoWhere, main, orderDemos } from "../js/demos.js";
import { faultsCountText } from "../js/landing.js";
import { withDocument } from "./fake_dom.mjs";

const demo = {
  id: "ep-1",
  status: "pending",
  mode: "vr",
  scene_id: "vr-abc",
  fault_id: null,
  input_device: "webxr",
  n_steps: 12,
  success: false,
  created_at: 1000,
};

test("demosPath asks for one operator's demos, URL-encoded", () => {
  assert.equal(typeof main, "function");
  assert.equal(demosPath("ana"), "/api/demos?operator=ana&limit=500");
  assert.equal(demosPath("a b/c", "pending"), "/api/demos?operator=a%20b%2Fc&limit=500&status=pending");
});

test("orderDemos: pending first, then newest first; rollouts are left out", () => {
  const demos = [
    { id: "old-acc", status: "accepted", created_at: 1 },
    { id: "new-acc", status: "accepted", created_at: 5 },
    { id: "old-pen", status: "pending", created_at: 2 },
    { id: "roll", status: "pending", mode: "rollout", created_at: 9 },
    { id: "new-pen", status: "pending", created_at: 4 },
  ];
  assert.deepEqual(orderDemos(demos).map((d) => d.id), ["new-pen", "old-pen", "new-acc", "old-acc"]);
});

test("demoListRow: cells, and the buttons that apply to the demo's status", () =>
  withDocument(() => {
    const calls = [];
    const actions = {
      onAccept: () => calls.push("accept"),
      onDiscard: () => calls.push("discard"),
      onReplay: () => calls.push("replay"),
    };
    const row = demoListRow(demo, { nowS: 1042, ...actions });
    assert.deepEqual([row.dataset.demo, row.dataset.status], ["ep-1", "pending"]);
    assert.deepEqual(
      row.children.slice(0, 8).map((td) => td.textContent),
      ["ep-1", "pending", "VR", "scene vr-abc", "webxr", "12", "no", "42 s ago"],
    );
    for (const b of row.querySelectorAll("button")) b.click();
    assert.deepEqual(calls, ["accept", "discard", "replay"]);
    const accepted = demoListRow({ ...demo, status: "accepted" }, { nowS: 1042, ...actions });
    assert.equal(accepted.querySelector('[data-act="accept"]').disabled, true);
    assert.equal(accepted.querySelector('[data-act="discard"]').disabled, false);
    assert.equal(demoWhere({ fault_id: "fault-inference-1" }), "fault fault-inference-1");
    assert.equal(demoRows([], () => actions, 0)[0].textContent, "No demonstrations recorded under this operator yet.");
  }));

test("faultsCountText counts the claimed faults too", () => {
  assert.equal(faultsCountText({ faults_open: 3 }), "3");
  assert.equal(faultsCountText({ faults_open: 0, faults_claimed: 1 }), "1 (1 claimed)");
  assert.equal(faultsCountText({ faults_open: 2, faults_claimed: 1 }), "3 (1 claimed)");
  assert.equal(faultsCountText(undefined), "–");
});

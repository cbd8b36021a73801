// The fault queue's views: which buttons a fault offers, a demo's review row, the detail and
// discard rows, the filter, and the claims this browser keeps.
import assert from "node:assert/strict";
import { test } from "node:test";

import { parseClaims } from "../js/queue.js";
import {
  confirmRow,
  demoRow,
  detailRow,
  discardQuestion,
  discardRow,
  emptyQueueRow,
  faultRow,
  faultsPath,
  takeOverQuestion,
  visibleFaults,
} from "../js/queue_views.js";
import { withDocument } from "./fake_dom.mjs";

const fault = {
  id: "f1",
  scene_id: "sc1",
  status: "open",
  age_s: 600,
  policy_version: null,
  accepted_demos: 1,
  required_demos: 3,
  pending_demos: 0,
  claimed_by: null,
  thumbnail_url: "/api/faults/f1/thumbnail.png",
};

const ACTIONS = ["onClaim", "onRelease", "onToggleDemos", "onDiscard", "onViser", "onXr", "onXrEmulated",
  "onReview", "onReplay", "onTakeOver", "onCopy", "onYes", "onNo"];

/** Every action callback, recording its name when called. */
function spy() {
  const calls = [];
  const actions = Object.fromEntries(ACTIONS.map((name) => [name, () => calls.push(name)]));
  return { calls, actions };
}

const buttonsOf = (row) => row.querySelectorAll("button").map((b) => b.textContent);

test("faultsPath and visibleFaults: 'active' is open and claimed, filtered in the page", () => {
  assert.equal(faultsPath("active"), "/api/faults");
  assert.equal(faultsPath(""), "/api/faults");
  assert.equal(faultsPath("resolved"), "/api/faults?status=resolved");
  const faults = ["open", "claimed", "resolved", "discarded"].map((status) => ({ status }));
  assert.deepEqual(visibleFaults(faults, "active").map((f) => f.status), ["open", "claimed"]);
  assert.equal(visibleFaults(faults, "").length, 4);
});

test("faultRow: an open fault's cells and its Claim, Demos and Discard buttons", () =>
  withDocument(() => {
    const { calls, actions } = spy();
    const row = faultRow(fault, { ...actions, mine: undefined, expanded: false });
    assert.equal(row.dataset.fault, "f1");
    const img = row.querySelector("img.thumb");
    assert.deepEqual(
      [img.src, img.alt, img.getAttribute("loading")],
      [fault.thumbnail_url, "top view of sc1", "lazy"],
    );
    assert.equal(row.querySelector("td.accepted").textContent, "1 / 3");
    assert.equal(row.querySelector("td.pending").textContent, "0");
    assert.equal(row.querySelector("td.age").textContent, "10 min");
    assert.equal(row.querySelector(".badge").textContent, "open");
    assert.deepEqual(buttonsOf(row), ["Copy", "Claim", "Demos", "Discard…"]);
    assert.equal(row.querySelector("td.fault-id").title, "f1"); // the full id, never cut
    assert.equal(row.querySelector("td.fault-id .id").textContent, "f1");
    for (const b of row.querySelectorAll("button")) b.click();
    assert.deepEqual(calls, ["onCopy", "onClaim", "onToggleDemos", "onDiscard"]);
  }));

test("faultRow: Release only for this browser's claim; nothing to claim or discard once resolved", () =>
  withDocument(() => {
    const { actions } = spy();
    const claimed = { ...fault, status: "claimed", claimed_by: "ada", thumbnail_url: null };
    const noCopy = { ...actions, onCopy: undefined };
    const theirs = faultRow(claimed, { ...noCopy, mine: undefined, expanded: true, operator: "bob" });
    assert.deepEqual(buttonsOf(theirs), ["Take over", "Hide demos", "Discard…"]);
    const discard = theirs.querySelector('[data-act="discard"]');
    assert.equal(discard.disabled, true);
    assert.match(discard.title, /^ada holds this fault: only they may discard it/);
    assert.equal(theirs.querySelector("img"), null);
    const byName = faultRow(claimed, { ...noCopy, mine: undefined, expanded: false, operator: "ada" });
    assert.deepEqual(buttonsOf(byName), ["Demos", "Discard…"]);
    const mine = faultRow(claimed, { ...noCopy, mine: { token: "t" }, expanded: false, operator: "ada" });
    assert.deepEqual(buttonsOf(mine), ["Release", "Demos", "Discard…"]);
    const lost = faultRow(claimed, { ...noCopy, mine: { token: "t" }, expanded: false, operator: "bob" });
    assert.deepEqual(buttonsOf(lost), ["Take over", "Demos", "Discard…"]); // taken over: no Release
    const resolved = faultRow({ ...fault, status: "resolved" }, { ...noCopy, expanded: false });
    assert.deepEqual(buttonsOf(resolved), ["Demos"]);
  }));

test("demoRow: the review button matching the demo's state is disabled", () =>
  withDocument(() => {
    const reviews = [];
    const demo = {
      id: "d1",
      status: "accepted",
      operator: "ada",
      input_device: "webxr",
      n_steps: 9,
      success: true,
      return: 1.23456,
    };
    const row = demoRow(demo, {
      onReview: (verb) => reviews.push(verb),
      onReplay: () => reviews.push("replay"),
    });
    assert.deepEqual(
      row.children.slice(0, 7).map((td) => td.textContent),
      ["d1", "accepted", "ada", "webxr", "9", "yes", "1.235"],
    );
    const accept = row.querySelector('[data-act="accept"]');
    const reject = row.querySelector('[data-act="reject"]');
    assert.deepEqual([accept.disabled, reject.disabled], [true, false]);
    accept.click(); // disabled: nothing happens
    reject.click();
    row.querySelector('[data-act="replay"]').click();
    assert.deepEqual(reviews, ["reject", "replay"]);
    const bare = demoRow({ id: "d2", status: "pending" }, { onReview() {}, onReplay() {} });
    assert.deepEqual(
      bare.children.slice(4, 7).map((td) => td.textContent),
      ["–", "no", "–"],
    );
  }));

test("detailRow: this browser's session line and the fault's demos", () =>
  withDocument(() => {
    const { calls, actions } = spy();
    const session = { id: "s9", state: { step: 4, recording: "review" } };
    const demos = [{ id: "d1", status: "pending" }, { id: "d2", status: "rejected" }];
    const row = detailRow(fault, { demos, session, sessionActions: actions, demoActions: () => actions });
    assert.equal(row.dataset.detailOf, "f1");
    assert.equal(row.querySelector("td").colSpan, 9);
    const line = row.querySelector('[data-session="s9"]');
    assert.match(line.textContent, /^Your AV session s9 · step 4 · review/);
    assert.deepEqual(row.querySelectorAll("tbody tr").map((r) => r.dataset.demo), ["d1", "d2"]);
    assert.equal(row.querySelectorAll("th").length, 8);
    line.querySelector('[data-act="xr-emulate"]').click();
    assert.deepEqual(calls, ["onXrEmulated"]);

    const empty = detailRow(fault, { demos: [], session: null, demoActions: () => actions });
    assert.equal(empty.querySelector("[data-session]"), null);
    assert.equal(empty.querySelector("tbody").textContent, "No demonstrations recorded for this fault yet.");
  }));

test("discardRow: the typed reason is kept, submitted trimmed, and Cancel removes the row", () =>
  withDocument(() => {
    const events = [];
    const row = discardRow(fault, "half-typed", {
      onInput: (reason) => events.push(["input", reason]),
      onSubmit: (reason) => events.push(["submit", reason]),
      onCancel: (r) => events.push(["cancel", r]),
    });
    assert.equal(row.dataset.discardOf, "f1");
    const input = row.querySelector("input");
    assert.deepEqual([input.value, input.required, input.minLength], ["half-typed", true, 3]);
    input.value = "  sensor glitch ";
    input.dispatch("input");
    row.querySelector("form").dispatch("submit");
    row.querySelector('[data-act="cancel"]').click();
    assert.deepEqual(events, [["input", "  sensor glitch "], ["submit", "sensor glitch"], ["cancel", row]]);
  }));

test("confirmRow asks before a discard or a take-over goes out", () =>
  withDocument(() => {
    const { calls, actions } = spy();
    const question = discardQuestion(fault, "glare");
    assert.match(question, /^Discard fault f1 \(“glare”\)\?/);
    const row = confirmRow(fault, { kind: "discard", question, yes: "Yes, discard", ...actions });
    assert.deepEqual([row.dataset.confirmOf, row.dataset.confirm], ["f1", "discard"]);
    assert.equal(row.querySelector(".question").textContent, question);
    assert.deepEqual(buttonsOf(row), ["Yes, discard", "Cancel"]);
    for (const b of row.querySelectorAll("button")) b.click();
    assert.deepEqual(calls, ["onYes", "onNo"]);
    assert.match(takeOverQuestion({ ...fault, claimed_by: "ana" }), /^Take fault f1 over from ana\? Their session is told/);
  }));

test("the session line says when the fault was taken over", () =>
  withDocument(() => {
    const { actions } = spy();
    const session = { id: "s9", state: { step: 4, recording: "idle" }, fault_taken_over_by: "bob" };
    const row = detailRow(fault, { demos: [], session, sessionActions: actions, demoActions: () => actions });
    assert.match(row.querySelector(".taken-over").textContent, /taken over by bob/);
  }));

test("emptyQueueRow names the filter", () =>
  withDocument(() => {
    assert.equal(emptyQueueRow("active").textContent, "No open or claimed faults.");
    assert.equal(emptyQueueRow("resolved").textContent, "No resolved faults.");
  }));

test("parseClaims reads a broken or foreign entry as no claims", () => {
  assert.deepEqual(parseClaims(null), {});
  assert.deepEqual(parseClaims("{not json"), {});
  assert.deepEqual(parseClaims("[1, 2]"), {});
  assert.deepEqual(parseClaims('{"f1": {"token": "t"}}'), { f1: { token: "t" } });
});

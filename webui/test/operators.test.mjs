// The operator stats page's views: durations, gains, and the operator / version / demo rows.
import assert from "node:assert/strict";
import { test } from "node:test";

import {
  episodeRows,
  formatDuration,
  formatGain,
  formatSuccess,
  main,
  operatorRows,
  totalsText,
  versionRow,
  versionRows,
} from "../js/operators.js";
import { withDocument } from "./fake_dom.mjs";

const bob = {
  operator: "bob", demos_recorded: 2, demos_accepted: 2, demos_rejected: 0, demos_pending: 0,
  teleop_s: 30, fault_claims: 1, claim_s: 120, claim_to_accept_s: 120, faults_cleared: 1,
  human_s: 120, accepted_per_hour: 60, timing: { recording: 2 },
};
const ana = { ...bob, operator: "ana", fault_claims: 0, claim_s: 0, claim_to_accept_s: 0, faults_cleared: 0,
  human_s: 32.1, accepted_per_hour: null, timing: { recording: 1, wall_time: 1, steps: 1 } };
const ref = {
  version: "v0002-ref", demos_from: "selection replayed", demos: 3, human_s: 150, new_demos: 2,
  new_human_s: 120, operators: { ana: 30, bob: 120 }, success_rate: 0.5, inference_episodes: 40,
  baseline_version: "v0001-rl", success_gain: 0.3, gain_per_human_hour: 7.2, gain_per_new_human_hour: 9,
  missing_demos: 0,
};
const texts = (row) => row.querySelectorAll("td").map((td) => td.textContent);

test("formatDuration: seconds, minutes and hours as a person reads them", () => {
  assert.equal(formatDuration(4.2), "4.2 s");
  assert.equal(formatDuration(42), "42 s");
  assert.equal(formatDuration(185), "3 min 05 s");
  assert.equal(formatDuration(3720), "1 h 02 min");
  assert.equal(formatDuration(0), "0 s");
  assert.equal(formatDuration(null), "–");
});

test("formatGain and formatSuccess: percentage points with a sign, never a bare 0/0", () => {
  assert.equal(formatGain(0.3), "+30.0 pp");
  assert.equal(formatGain(-0.045, "/h"), "−4.5 pp/h");
  assert.equal(formatGain(0), "±0.0 pp");
  assert.equal(formatGain(null), "–");
  assert.equal(formatSuccess(0.5, 40), "50 % of 40");
  assert.equal(formatSuccess(null, 0), "not run");
  assert.equal(formatSuccess(0, 0), "not run");
});

test("operatorRows: one row each, the name opens the demos, 'you' marks this browser's operator", () =>
  withDocument(() => {
    const opened = [];
    const [b, a] = operatorRows([bob, ana], { onSelect: (n) => opened.push(n), me: "ana" });
    assert.deepEqual(texts(b).slice(1), ["2", "2", "0", "0", "30 s", "1 · 2 min 00 s", "2 min 00 s", "1", "2 min 00 s", "60.0"]);
    assert.equal(b.querySelector("span.badge"), null);
    assert.equal(a.querySelector("span.badge").textContent, "you");
    assert.deepEqual(texts(a).slice(6, 8), ["–", "–"]); // no claims
    assert.equal(texts(a)[10], "–"); // no human time measured per hour
    assert.match(a.querySelectorAll("td")[5].getAttribute("title"), /1 by first → last step/);
    a.querySelector("button").click();
    assert.deepEqual(opened, ["ana"]);
    const [nameless] = operatorRows([{ ...ana, operator: "" }]);
    assert.equal(nameless.querySelector("button").disabled, true);
    assert.equal(nameless.querySelector("button").textContent, "(no name)");
    const [empty] = operatorRows([]);
    assert.match(empty.textContent, /No demos recorded/);
  }));

test("versionRow: demos, human time by operator, success and the gain per hour", () =>
  withDocument(() => {
    const row = versionRow(ref);
    assert.equal(row.dataset.version, "v0002-ref");
    assert.deepEqual(texts(row), ["v0002-ref", "3", "2 min 30 s", "2 · 2 min 00 s", "50 % of 40", "v0001-rl",
      "+30.0 pp", "+720.0 pp/h", "+900.0 pp/h"]);
    assert.equal(row.querySelectorAll("td")[2].getAttribute("title"), "by bob 2 min 00 s, ana 30 s");
    const first = versionRow({ ...ref, baseline_version: null, success_gain: null, gain_per_human_hour: null,
      gain_per_new_human_hour: null, success_rate: null, inference_episodes: 0 });
    assert.deepEqual(texts(first).slice(4), ["not run", "–", "–", "–", "–"]);
    assert.match(versionRows([])[0].textContent, /No policy versions yet/);
  }));

test("totalsText and episodeRows", () =>
  withDocument(() => {
    const t = { operators: 1, demos_recorded: 3, demos_accepted: 1, demos_rejected: 1, demos_pending: 1,
      human_s: 185, faults_cleared: 0 };
    assert.equal(totalsText(t), "1 operator · 3 demos (1 accepted, 1 rejected, 1 pending) · 3 min 05 s of human time · 0 faults cleared");
    const [row] = episodeRows([{ id: "bob-1", mode: "av", status: "accepted", fault_id: "f1", n_steps: 8,
      teleop_s: 20, timing: "recording", human_s: 80 }]);
    assert.deepEqual(texts(row), ["bob-1", "av", "accepted", "f1", "8", "20 s", "1 min 20 s"]);
    assert.match(episodeRows([])[0].textContent, /only claimed faults/);
    assert.equal(typeof main, "function");
  }));

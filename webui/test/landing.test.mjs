// The landing page's views: the status panel's texts and a live session's row.
import assert from "node:assert/strict";
import { test } from "node:test";

import { healthView, sessionRow, sessionRows, unreachableView } from "../js/landing.js";
import { withDocument } from "./fake_dom.mjs";

test("healthView: counts, version, the active policy and viser on this page's origin", () => {
  const view = healthView(
    {
      status: "ok",
      version: "0.4.0",
      sessions: 0,
      counts: { demos: 12, faults_open: 3 },
      active_policy: null,
      viser_url: "http://localhost:8000/viser/",
    },
    "http://127.0.0.1:8000/",
  );
  assert.deepEqual(view, {
    status: "ok",
    badgeClass: "badge ok",
    version: "version 0.4.0",
    sessions: "0",
    demos: "12",
    faults: "3",
    policy: "none",
    viserUrl: "http://127.0.0.1:8000/viser/",
  });
  const degraded = healthView({ status: "degraded" }, "http://127.0.0.1:8000/");
  assert.equal(degraded.badgeClass, "badge bad");
  assert.equal(degraded.demos, "–");
  assert.equal(degraded.viserUrl, null);
  assert.deepEqual(unreachableView(new Error("fetch failed")), {
    status: "unreachable",
    badgeClass: "badge bad",
    version: "fetch failed",
  });
});

test("sessionRow shows the session as text and wires its three buttons", () =>
  withDocument(() => {
    const calls = [];
    const session = {
      id: "<b>s1</b>",
      mode: "vr",
      operator: "ada",
      input_device: "keyboard",
      state: { step: 0, recording: "idle" },
    };
    const row = sessionRow(session, {
      onViser: () => calls.push("viser"),
      onXr: () => calls.push("xr"),
      onClose: () => calls.push("close"),
    });
    assert.equal(row.dataset.session, "<b>s1</b>");
    const cells = row.children.map((td) => td.textContent);
    assert.deepEqual(cells.slice(0, 6), ["<b>s1</b>", "vr", "ada", "keyboard", "0", "idle"]);
    assert.equal(row.querySelector(".badge").className, "badge idle");
    for (const act of ["viser", "xr", "close"]) row.querySelector(`button[data-act="${act}"]`).click();
    assert.deepEqual(calls, ["viser", "xr", "close"]);
    assert.equal(row.querySelector('[data-act="close"]').className, "danger");
  }));

test("sessionRows says so when there is no session", () =>
  withDocument(() => {
    const [row] = sessionRows([], () => ({}));
    assert.equal(row.textContent, "No sessions. Open one above.");
    assert.equal(row.querySelector("td").colSpan, 7);
  }));

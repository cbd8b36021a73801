// The shared helpers: formatting, routes, and el() putting server text in text nodes only.
import assert from "node:assert/strict";
import { test } from "node:test";

import {
  badge,
  el,
  emptyRow,
  formatAge,
  formatEta,
  formatNumber,
  formatPercent,
  formatSteps,
  orDash,
  route,
} from "../js/util.js";
import { withDocument } from "./fake_dom.mjs";

test("formatAge reads as seconds, minutes, hours, days", () => {
  assert.equal(formatAge(undefined), "–");
  assert.equal(formatAge(null), "–");
  assert.equal(formatAge(-3), "0 s");
  assert.equal(formatAge(89.4), "89 s");
  assert.equal(formatAge(90), "2 min");
  assert.equal(formatAge(5399), "90 min");
  assert.equal(formatAge(5400), "1.5 h");
  assert.equal(formatAge(172800), "2 d");
});

test("formatEta is shown only while a job runs, in whole minutes past 90 s", () => {
  assert.equal(formatEta(30, "queued"), "–");
  assert.equal(formatEta(null, "running"), "–");
  assert.equal(formatEta(42.4, "running"), "42 s");
  assert.equal(formatEta(179, "running"), "2 min");
});

test("formatPercent, formatNumber, formatSteps and orDash", () => {
  assert.equal(formatPercent(0.873), "87 %");
  assert.equal(formatPercent(0), "0 %");
  assert.equal(formatPercent(undefined), "–");
  assert.equal(formatNumber(0.5), "+0.500");
  assert.equal(formatNumber(-1.23456, 2), "-1.23");
  assert.equal(formatNumber(2, 1, false), "2.0");
  assert.equal(formatNumber(null), "–");
  assert.equal(formatSteps(1024, 4096), `${(1024).toLocaleString()} / ${(4096).toLocaleString()}`);
  assert.equal(formatSteps(7, 0), "7");
  assert.equal(orDash(0), "0");
  assert.equal(orDash(""), "–");
  assert.equal(orDash(undefined), "–");
});

test("route encodes every interpolated id, not the literal parts", () => {
  assert.equal(route`/api/faults/${"f/1 x"}/claim`, "/api/faults/f%2F1%20x/claim");
  assert.equal(route`/api/demos?fault_id=${"a&b"}&limit=200`, "/api/demos?fault_id=a%26b&limit=200");
  assert.equal(route`/api/train`, "/api/train");
});

test("el sets text, classes, dataset, attributes, properties and listeners", () =>
  withDocument(() => {
    let clicks = 0;
    const node = el(
      "button",
      {
        className: "danger",
        dataset: { act: "close" },
        attrs: { title: "why", hidden: false, "aria-busy": true },
        disabled: false,
        on: { click: () => (clicks += 1) },
      },
      "Close",
      null,
      false,
      el("span", { text: "!" }),
    );
    assert.equal(node.tagName, "BUTTON");
    assert.equal(node.className, "danger");
    assert.equal(node.dataset.act, "close");
    assert.equal(node.getAttribute("title"), "why");
    assert.equal(node.hasAttribute("hidden"), false);
    assert.equal(node.getAttribute("aria-busy"), "");
    assert.equal(node.textContent, "Close!");
    node.click();
    assert.equal(clicks, 1);
  }));

test("server text given to el stays text: markup is not parsed", () =>
  withDocument(() => {
    const hostile = '<img src=x onerror="alert(1)">';
    const cell = el("td", { text: hostile, attrs: { title: hostile } }, hostile);
    assert.equal(cell.children.length, 0, "no element was created from the text");
    assert.equal(cell.textContent, hostile + hostile);
    assert.equal(cell.getAttribute("title"), hostile);
  }));

test("badge and emptyRow", () =>
  withDocument(() => {
    const b = badge("claimed");
    assert.equal(b.className, "badge claimed");
    assert.equal(b.textContent, "claimed");
    assert.equal(badge(undefined).className, "badge");
    const row = emptyRow(7, "No sessions.");
    const cell = row.querySelector("td.muted");
    assert.equal(cell.colSpan, 7);
    assert.equal(cell.textContent, "No sessions.");
  }));

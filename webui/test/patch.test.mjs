// patch.js: a refresh swaps only the nodes that changed, so the buttons under the pointer stay.
import assert from "node:assert/strict";
import { test } from "node:test";

import { patchNode, patchRows, signature } from "../js/patch.js";
import { el } from "../js/util.js";
import { withDocument } from "./fake_dom.mjs";

const row = (id, age, label = "Claim") =>
  el("tr", { dataset: { fault: id } }, el("td", { className: "age", text: age }), el("td", {}, el("button", {}, label)));

test("an unchanged table keeps every element; a ticking age swaps only its cell", () =>
  withDocument(() => {
    const body = el("tbody", {}, row("f1", "3 s"), row("f2", "9 s"));
    const [first, second] = body.children;
    const button = first.querySelector("button");
    assert.equal(patchRows(body, [row("f1", "3 s"), row("f2", "9 s")]), 0);
    assert.equal(body.children[0], first);
    assert.equal(patchRows(body, [row("f1", "6 s"), row("f2", "9 s")]), 1);
    assert.equal(body.children[0], first, "the row stays");
    assert.equal(first.querySelector("button"), button, "the button under the pointer stays");
    assert.equal(first.querySelector("td.age").textContent, "6 s");
    assert.equal(body.children[1], second);
  }));

test("a changed button is replaced; a row added or removed rebuilds the list", () =>
  withDocument(() => {
    const body = el("tbody", {}, row("f1", "3 s"));
    const old = body.querySelector("button");
    patchRows(body, [row("f1", "3 s", "Release")]);
    assert.notEqual(body.querySelector("button"), old);
    assert.equal(body.querySelector("button").textContent, "Release");
    patchRows(body, [row("f1", "3 s", "Release"), row("f2", "1 s")]);
    assert.deepEqual(body.children.map((r) => r.dataset.fault), ["f1", "f2"]);
    patchRows(body, [row("f2", "1 s")]);
    assert.deepEqual(body.children.map((r) => r.dataset.fault), ["f2"]);
  }));

test("signature sees disabled, title and data-*", () =>
  withDocument(() => {
    const a = el("button", { title: "x" }, "Discard");
    const b = el("button", { title: "x", disabled: true }, "Discard");
    assert.notEqual(signature(a), signature(b));
    assert.notEqual(signature(el("tr", { dataset: { fault: "a" } })), signature(el("tr", { dataset: { fault: "b" } })));
    const c = el("div", {}, el("span", {}, "1"));
    assert.equal(patchNode(c, el("div", {}, el("span", {}, "1"))), 0);
  }));

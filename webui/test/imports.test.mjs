// Importing a page module does nothing: no DOM, no window, no globals touched until main().
import assert from "node:assert/strict";
import { readdirSync, readFileSync } from "node:fs";
import { test } from "node:test";

const JS = new URL("../js/", import.meta.url);
const MODULES = readdirSync(JS).filter((name) => name.endsWith(".js"));
const PAGES = ["landing.js", "training.js", "inference.js", "queue.js", "xr.js", "viser_signin.js"];

test("every module imports without a document or window and defines no globals", async () => {
  assert.equal(typeof globalThis.document, "undefined");
  assert.equal(typeof globalThis.window, "undefined");
  const before = new Set(Object.getOwnPropertyNames(globalThis));
  for (const name of MODULES) await import(new URL(name, JS));
  const added = Object.getOwnPropertyNames(globalThis).filter((k) => !before.has(k));
  assert.deepEqual(added, []);
});

test("every page module exports its main()", async () => {
  for (const name of PAGES) {
    assert.ok(MODULES.includes(name), `${name} is in webui/js`);
    const module = await import(new URL(name, JS));
    assert.equal(typeof module.main, "function", `${name} exports main()`);
  }
});

test("no page module builds HTML from strings", () => {
  // The pages build nodes with util.js el(): server text is never parsed as markup.
  for (const name of MODULES) {
    const source = readFileSync(new URL(name, JS), "utf8");
    assert.doesNotMatch(source, /\.(innerHTML|outerHTML)\s*=|insertAdjacentHTML|document\.write/, name);
  }
});

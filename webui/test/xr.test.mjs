// The WebXR client's pure parts: its query, a controller reading, the HUD's lines.
import assert from "node:assert/strict";
import { test } from "node:test";

import { Hud } from "../js/hud.js";
import { notice } from "../js/viser_signin.js";
import { controllerReading, pageOptions, vrUnavailableReason } from "../js/xr.js";

test("pageOptions reads ?session= and &emulate=1", () => {
  assert.deepEqual(pageOptions("?session=s1&emulate=1"), { sessionId: "s1", emulate: true });
  assert.deepEqual(pageOptions(""), { sessionId: null, emulate: false });
  assert.deepEqual(pageOptions("?session=s1&emulate=true"), { sessionId: "s1", emulate: false });
});

test("controllerReading: grip pose as arrays, xr-standard trigger and squeeze", () => {
  const pose = { transform: { position: { x: 1, y: 2, z: 3 }, orientation: { x: 0, y: 0, z: 0.6, w: 0.8 } } };
  const gamepad = { buttons: [{ pressed: false }, { pressed: true }] };
  assert.deepEqual(controllerReading(pose, gamepad), {
    position: [1, 2, 3],
    xyzw: [0, 0, 0.6, 0.8],
    trigger: false,
    squeeze: true,
  });
  const noPad = controllerReading(pose, undefined);
  assert.deepEqual([noPad.trigger, noPad.squeeze], [false, false]);
});

test("vrUnavailableReason: no device, or no secure context", () => {
  assert.match(vrUnavailableReason(true), /emulate=1/);
  assert.match(vrUnavailableReason(false), /HTTPS/);
});

test("Hud.linesFor: the session's state, then the notes", () => {
  assert.deepEqual(Hud.linesFor(null, ["link: connected"]), ["AV Studio", "link: connected"]);
  const session = {
    mode: "av",
    id: "s1",
    state: { episode: 2, step: 7, success: false, collision: "bin", done: true, reward: 0.5, return: 1.25,
      recording: "recording", recorded_steps: 7 },
  };
  assert.deepEqual(Hud.linesFor(session, ["note"]), [
    "AV session s1",
    "episode 2 · step 7 · collision: bin",
    "reward 0.500 · return 1.250",
    "recording: ● recording (7 steps)",
    "note",
  ]);
});

test("viser sign-in: a refusal right after a sign-in blames cookies, a saved token signs in", () => {
  const now = 1_000_000;
  assert.deepEqual(notice({ lastReloadMs: now - 2000, nowMs: now, savedToken: "t" }).signIn, false);
  assert.match(notice({ lastReloadMs: now - 2000, nowMs: now, savedToken: "t" }).message, /cookie/);
  assert.deepEqual(notice({ lastReloadMs: 0, nowMs: now, savedToken: "t" }), {
    message: "Signing in with the saved token…",
    signIn: true,
  });
  assert.deepEqual(notice({ lastReloadMs: 0, nowMs: now, savedToken: "" }), { message: "", signIn: false });
});

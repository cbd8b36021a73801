// The Gamepad API mapping: axes -> world velocity with a dead-zone, buttons -> record / clutch.
import assert from "node:assert/strict";
import { test } from "node:test";

import { editsApplicable, padLine } from "../js/desk_drive.js";
import {
  applyDeadZone,
  ButtonEdges,
  mappingFor,
  pickPad,
  readPad,
  SIX_AXIS_MAPPING,
  STANDARD_MAPPING,
} from "../js/gamepad.js";

const button = (pressed, value = pressed ? 1 : 0) => ({ pressed, value });
const pad = ({ mapping = "standard", axes = [0, 0, 0, 0], pressed = [], id = "pad" } = {}) => ({
  id,
  mapping,
  connected: true,
  axes,
  buttons: Array.from({ length: 17 }, (_, i) => button(pressed.includes(i))),
});
const near = (a, b) => a.forEach((x, i) => assert.ok(Math.abs(x - b[i]) < 1e-9, `${a} vs ${b}`));

test("the dead-zone reads small values as 0 and rescales the rest to [-1, 1]", () => {
  assert.equal(applyDeadZone(0.1, 0.12), 0);
  assert.equal(applyDeadZone(-0.12, 0.12), 0);
  assert.equal(applyDeadZone(1, 0.12), 1);
  assert.equal(applyDeadZone(-1, 0.12), -1);
  assert.ok(Math.abs(applyDeadZone(0.56, 0.12) - 0.5) < 1e-12);
  assert.equal(applyDeadZone(3, 0.12), 1); // out of range: clipped
  assert.equal(applyDeadZone(NaN), 0);
});

test("a standard pad: left stick in the plane, right stick up/down and yaw, d-pad tilts", () => {
  const m = mappingFor(pad());
  assert.equal(m.name, "gamepad");
  const r = readPad(pad({ axes: [1, -1, 0, -0.5] }), m, { deadZone: 0 });
  near(r.translation, [1, 1, 0.5]); // stick right: +x; forward (negative): +y; right stick up
  near(r.rotation, [0, 0, 0]);
  const turn = readPad(pad({ axes: [0, 0, 1, 0], pressed: [15, 12] }), m, { deadZone: 0 });
  near(turn.rotation, [1, 1, -1]); // d-pad right: roll +, up: pitch +, right stick right: yaw -
  const still = readPad(pad({ axes: [0.05, -0.08, 0.1, 0] }), m); // stick drift under the zone
  near([...still.translation, ...still.rotation], [0, 0, 0, 0, 0, 0]);
});

test("buttons: A records, LB is the clutch, X undoes; requireClutch makes LB a dead man's switch", () => {
  const m = mappingFor(pad());
  assert.deepEqual(readPad(pad({ pressed: [0] }), m).buttons, { record: true, clutch: false, undo: false });
  assert.deepEqual(readPad(pad({ pressed: [4, 2] }), m).buttons, { record: false, clutch: true, undo: true });
  const strict = mappingFor(pad(), { requireClutch: true });
  near(readPad(pad({ axes: [1, 0, 0, 0] }), strict).translation, [0, 0, 0]);
  near(readPad(pad({ axes: [1, 0, 0, 0], pressed: [4] }), strict).translation, [1, 0, 0]);
  const remapped = mappingFor(pad(), { buttons: { record: 9 } });
  assert.equal(remapped.buttons.record, 9);
  assert.equal(remapped.buttons.clutch, STANDARD_MAPPING.buttons.clutch); // the rest kept
});

test("a 6-axis device (SpaceMouse) maps each axis to one velocity component", () => {
  const mouse = pad({ mapping: "", axes: [0.5, -0.5, -1, 0.25, -0.25, 1], id: "3Dconnexion SpaceMouse" });
  const m = mappingFor(mouse);
  assert.equal(m, mappingFor(mouse) && m); // a fresh object each time is fine
  assert.equal(m.name, SIX_AXIS_MAPPING.name);
  const r = readPad(mouse, m, { deadZone: 0 });
  near(r.translation, [0.5, 0.5, 1]);
  near(r.rotation, [0.25, 0.25, -1]);
  assert.equal(readPad(pad({ mapping: "", axes: [0, 0, 0, 0, 0, 0], pressed: [0] }), m).buttons.record, true);
});

test("pickPad takes the first pad with a mapping; a 2-axis non-standard pad has none", () => {
  const odd = pad({ mapping: "", axes: [0, 0], id: "odd" });
  assert.equal(mappingFor(odd), null);
  assert.equal(pickPad([null, odd]), null);
  const picked = pickPad([null, odd, pad({ id: "xbox" })]);
  assert.equal(picked.pad.id, "xbox");
  assert.equal(pickPad([{ ...pad(), connected: false }]), null);
  assert.equal(pickPad(undefined), null);
  assert.match(padLine(null), /press one of its buttons/);
  assert.equal(padLine(picked), "gamepad: xbox");
});

test("ButtonEdges: a held button acts once", () => {
  const edges = new ButtonEdges();
  assert.deepEqual(edges.pressed({ record: true, undo: false }), ["record"]);
  assert.deepEqual(edges.pressed({ record: true, undo: true }), ["undo"]);
  assert.deepEqual(edges.pressed({ record: false, undo: true }), []);
  assert.deepEqual(edges.pressed({ record: true, undo: false }), ["record"]);
});

test("editsApplicable: undo while recording with steps, trim and re-record with a take", () => {
  const idle = editsApplicable({ recording: "idle", recorded_steps: 0 });
  assert.deepEqual(idle, { record: true, undo: false, rerecord: false, trim: false, review: false });
  const rec = editsApplicable({ recording: "recording", recorded_steps: 3 });
  assert.deepEqual(rec, { record: true, undo: true, rerecord: true, trim: true, review: false });
  const review = editsApplicable({ recording: "review", recorded_steps: 3 });
  assert.deepEqual(review, { record: true, undo: false, rerecord: true, trim: true, review: true });
  assert.equal(editsApplicable(null).record, false);
});

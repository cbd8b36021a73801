// Hold-to-move keys and the virtual controller that turns a velocity into XR pose messages.
import assert from "node:assert/strict";
import { test } from "node:test";

import {
  combine,
  HeldKeys,
  MAX_LEAD,
  MAX_LINEAR,
  MAX_LEAD_ANGLE,
  quatAngle,
  quatMul,
  rotvecQuat,
  VirtualController,
  worldToXr,
} from "../js/drive.js";

const near = (a, b, eps = 1e-9) => a.forEach((x, i) => assert.ok(Math.abs(x - b[i]) < eps, `${a} vs ${b}`));
// The server's mapping (server/core/teleop.py XR_TO_WORLD): world = M @ xr.
const xrToWorld = ([x, y, z]) => [x, -z, y];
const still = { translation: [0, 0, 0], rotation: [0, 0, 0] };

test("held keys move while held: key-down starts, key-up stops, blur forgets them", () => {
  const keys = new HeldKeys();
  assert.equal(keys.down("I"), true);
  assert.equal(keys.down("w"), false); // not a drive key: the page leaves it alone
  keys.down("u");
  assert.deepEqual(keys.velocity(), { translation: [1, 0, 1], rotation: [0, 0, 0] });
  keys.down("k"); // opposite keys cancel
  assert.deepEqual(keys.velocity().translation, [0, 0, 1]);
  keys.up("U");
  keys.down("n");
  assert.deepEqual(keys.velocity(), { translation: [0, 0, 0], rotation: [0, 0, 1] });
  keys.clear();
  assert.deepEqual(keys.velocity(), still);
});

test("combine adds the keys and a pad, each component clipped to [-1, 1]", () => {
  const v = combine({ translation: [1, 0, 0], rotation: [0, 0, 0.5] }, null, {
    translation: [0.5, -0.2, 0],
    rotation: [0, 0, 0.75],
  });
  near(v.translation, [1, -0.2, 0]);
  near(v.rotation, [0, 0, 1]);
});

test("worldToXr is the inverse of the server's XR-to-world axes, for positions and rotations", () => {
  const d = [0.1, 0.2, 0.3];
  near(xrToWorld(worldToXr(d, [1, 0, 0, 0]).position), d);
  const q = rotvecQuat([0, 0, 0.5]); // yaw about world z
  const [x, y, z] = worldToXr(d, q).xyzw;
  near(xrToWorld([x, y, z]), q.slice(1)); // the rotation axis maps back to world z
});

test("a held velocity moves the controller at speed x MAX_LINEAR, the first message anchors", () => {
  const c = new VirtualController({ maxLead: 10 });
  assert.equal(c.step(0.016, still, 1), null); // idle: nothing to say
  const first = c.step(0.016, { translation: [0, 1, 0], rotation: [0, 0, 0] }, 0.5);
  assert.equal(first.squeeze, true);
  near(first.position, [0, 0, 0]); // the anchor carries no motion
  let msg;
  for (let i = 0; i < 10; i++) msg = c.step(0.1, { translation: [0, 1, 0], rotation: [0, 0, 0] }, 0.5);
  near(xrToWorld(msg.position), [0, 10 * 0.1 * MAX_LINEAR * 0.5, 0]); // world +y
  const release = c.step(0.1, still, 0.5);
  assert.equal(release.squeeze, false); // let go: the server drops the target, the TCP stops
  assert.equal(c.step(0.1, still, 0.5), null);
});

test("the controller stays within MAX_LEAD of a TCP that cannot follow", () => {
  const c = new VirtualController();
  const tcp = { position: [0, 0, 0.2], wxyz: [1, 0, 0, 0] };
  c.step(0, { translation: [1, 0, 0], rotation: [0, 0, 0] }, 1, tcp);
  let msg;
  for (let i = 0; i < 50; i++) msg = c.step(0.1, { translation: [1, 0, 0], rotation: [0, 0, 0] }, 1, tcp);
  near(xrToWorld(msg.position), [MAX_LEAD, 0, 0], 1e-12); // the TCP is stuck: the lead is capped
  const moved = { position: [0.05, 0, 0.2], wxyz: [1, 0, 0, 0] }; // 5 cm on: 3 cm past that
  for (let i = 0; i < 10; i++) msg = c.step(0.1, { translation: [1, 0, 0], rotation: [0, 0, 0] }, 1, moved);
  near(xrToWorld(msg.position), [0.05 + MAX_LEAD, 0, 0], 1e-12);
});

test("rotation integrates in the world frame; the trigger pulses down then up once", () => {
  const c = new VirtualController();
  c.step(0, { translation: [0, 0, 0], rotation: [0, 0, 1] }, 1);
  c.step(0.1, { translation: [0, 0, 0], rotation: [0, 0, 1] }, 1);
  near(c.q, quatMul(rotvecQuat([0, 0, 0.15]), [1, 0, 0, 0]));
  c.step(0.1, still, 1);
  c.pulseTrigger();
  const down = c.step(0.016, still, 1);
  assert.equal(down.trigger, true);
  assert.equal(down.squeeze, false);
  assert.equal(c.step(0.016, still, 1).trigger, false); // the release, so the next press is an edge
  assert.equal(c.step(0.016, still, 1), null);
});

test("the controller turns at most MAX_LEAD_ANGLE ahead of a TCP that cannot turn", () => {
  const c = new VirtualController();
  const yawed = rotvecQuat([0, 0, 0.3]); // the TCP starts yawed: leads are relative to it
  const tcp = { position: [0, 0, 0.2], wxyz: yawed };
  const spin = { translation: [0, 0, 0], rotation: [1, 0, 0] };
  c.step(0, spin, 1, tcp);
  for (let i = 0; i < 40; i++) c.step(0.1, spin, 1, tcp);
  assert.ok(Math.abs(quatAngle(c.q) - MAX_LEAD_ANGLE) < 1e-9); // stuck TCP: capped lead
  near(c.q, rotvecQuat([MAX_LEAD_ANGLE, 0, 0]), 1e-9); // about the axis it was turned
  const turned = { position: tcp.position, wxyz: quatMul(rotvecQuat([0.5, 0, 0]), yawed) };
  for (let i = 0; i < 40; i++) c.step(0.1, spin, 1, turned); // it turned 0.5 rad meanwhile
  near(c.q, rotvecQuat([0.5 + MAX_LEAD_ANGLE, 0, 0]), 1e-9);
});

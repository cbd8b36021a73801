// Gamepads and 3D mice through the browser Gamepad API: axes -> TCP velocity, buttons -> actions.
//
// Pure: a reading is computed from a Gamepad-like object ({id, mapping, axes, buttons}), so the
// mapping is tested in Node and a test page can hand in a synthetic pad. Chromium reports a
// standard gamepad (Xbox / PlayStation layout) with `mapping: "standard"`, and a 3Dconnexion
// SpaceMouse as a non-standard pad with 6 axes (x, y, z, rx, ry, rz). Velocities are in the
// bin's world frame (x along the bin, y across, z up), as fractions of full speed in [-1, 1];
// `drive.js` scales them by the speed setting and turns them into a virtual controller's motion.

/** One axis of motion: which Gamepad axis (or button pair) feeds it and with which sign. */
// { axis: i, sign: ±1 } reads axes[i]; { plus: i, minus: j } reads buttons[i] - buttons[j].

/** A standard gamepad: left stick moves in the plane, right stick up/down and yaw, d-pad tilts. */
export const STANDARD_MAPPING = Object.freeze({
  name: "gamepad",
  translation: [
    { axis: 0, sign: 1 }, // left stick right: +x
    { axis: 1, sign: -1 }, // left stick forward (negative): +y, away from the operator
    { axis: 3, sign: -1 }, // right stick forward: up
  ],
  rotation: [
    { plus: 15, minus: 14 }, // d-pad right/left: roll about x
    { plus: 12, minus: 13 }, // d-pad up/down: pitch about y
    { axis: 2, sign: -1 }, // right stick right: yaw clockwise seen from above
  ],
  buttons: { record: 0, clutch: 4, undo: 2 }, // A: record on/off, LB: clutch, X: undo one step
  requireClutch: false, // true: nothing moves unless the clutch is held (a dead man's switch)
});

/** A 6-axis device (SpaceMouse): push/pull/lift the cap to move, twist and tilt it to rotate. */
export const SIX_AXIS_MAPPING = Object.freeze({
  name: "spacemouse",
  translation: [
    { axis: 0, sign: 1 },
    { axis: 1, sign: -1 }, // cap pushed away (negative y): +y
    { axis: 2, sign: -1 }, // cap lifted (negative z): up
  ],
  rotation: [
    { axis: 3, sign: 1 },
    { axis: 4, sign: -1 },
    { axis: 5, sign: -1 },
  ],
  buttons: { record: 0, clutch: 1, undo: null }, // the left button records, the right clutches
  requireClutch: false,
});

export const DEFAULT_DEAD_ZONE = 0.12;

/** The mapping for a pad (standard layout, else six axes or more), or null when it has neither. */
export function mappingFor(pad, overrides = {}) {
  if (!pad) return null;
  let base = null;
  if (pad.mapping === "standard") base = STANDARD_MAPPING;
  else if ((pad.axes?.length ?? 0) >= 6) base = SIX_AXIS_MAPPING;
  if (!base) return null;
  return { ...base, ...overrides, buttons: { ...base.buttons, ...(overrides.buttons || {}) } };
}

/** Dead-zone: |v| below `zone` reads 0, the rest is rescaled so the output still spans [-1, 1]. */
export function applyDeadZone(value, zone = DEFAULT_DEAD_ZONE) {
  const v = Number(value);
  if (!Number.isFinite(v)) return 0;
  const mag = Math.min(1, Math.abs(v));
  if (mag <= zone) return 0;
  return (Math.sign(v) * (mag - zone)) / (1 - zone);
}

function buttonValue(pad, index) {
  if (index === null || index === undefined) return 0;
  const b = pad.buttons?.[index];
  if (b === undefined) return 0;
  if (typeof b === "number") return b;
  if (!b.pressed) return 0;
  return b.value > 0 ? b.value : 1; // an analog trigger reports how far; a plain button 1
}

function source(pad, spec, zone) {
  if (!spec) return 0;
  if (spec.axis !== undefined) return spec.sign * applyDeadZone(pad.axes?.[spec.axis] ?? 0, zone);
  return Math.max(-1, Math.min(1, buttonValue(pad, spec.plus) - buttonValue(pad, spec.minus)));
}

/** Is a mapped button held? (`name`: record, clutch, undo) */
export function held(pad, mapping, name) {
  return buttonValue(pad, mapping.buttons[name]) > 0.5;
}

/**
 * One reading of a pad: {translation: [3], rotation: [3]} in [-1, 1] (world frame, dead-zoned),
 * and {record, clutch, undo}: whether each mapped button is held now.
 */
export function readPad(pad, mapping, { deadZone = DEFAULT_DEAD_ZONE } = {}) {
  const buttons = {
    record: held(pad, mapping, "record"),
    clutch: held(pad, mapping, "clutch"),
    undo: held(pad, mapping, "undo"),
  };
  let translation = mapping.translation.map((s) => source(pad, s, deadZone));
  let rotation = mapping.rotation.map((s) => source(pad, s, deadZone));
  if (mapping.requireClutch && !buttons.clutch) {
    translation = [0, 0, 0];
    rotation = [0, 0, 0];
  }
  return { translation, rotation, buttons };
}

/** The first connected pad that has a mapping, with its mapping; null when there is none. */
export function pickPad(pads, overrides = {}) {
  for (const pad of Array.from(pads || [])) {
    if (!pad || pad.connected === false) continue;
    const mapping = mappingFor(pad, overrides);
    if (mapping) return { pad, mapping };
  }
  return null;
}

/** Rising edges of named buttons between polls: a held button acts once, not every frame. */
export class ButtonEdges {
  constructor() {
    this.was = {};
  }

  /** The names among `buttons` (name -> held) that went down since the last call. */
  pressed(buttons) {
    const down = [];
    for (const [name, now] of Object.entries(buttons)) {
      if (now && !this.was[name]) down.push(name);
      this.was[name] = Boolean(now);
    }
    return down;
  }
}

// Desktop driving without a headset: held keys and gamepad readings move a virtual controller.
//
// Pure (no DOM): `HeldKeys` turns key-down / key-up into a velocity that lasts while the key is
// held (hold-to-move, unlike viser's one-step-per-press hotkeys); `VirtualController` integrates
// a world-frame velocity into the pose messages of the teleop socket (docs/api.md), exactly as a
// WebXR controller would send them: squeeze held while moving, the pose relative to where the
// motion began, in XR axes (the server maps XR x -> world x, XR y -> world z, XR z -> world -y).
// The server's clutch servos the TCP toward it within the env's action limits, so a stick held
// at full speed cannot outrun the twin: the controller stays at most `maxLead` (and
// `maxLeadAngle`) ahead of the TCP, so reversing at a wall or at the tilt limit acts at once.

export const MAX_LINEAR = 0.25; // m/s at speed 1: the env's 1 cm per step at 25 steps a second
export const MAX_ANGULAR = 1.5; // rad/s at speed 1 (the env allows 0.1 rad per step)
export const MAX_LEAD = 0.03; // m the virtual controller may run ahead of the TCP
export const MAX_LEAD_ANGLE = 0.2; // rad it may turn ahead (the env refuses tilts past 75°)
export const MAX_FRAME_S = 0.1; // a longer frame (a hidden tab) integrates as this long
export const SPEED_RANGE = Object.freeze({ min: 0.05, max: 1, step: 0.05, initial: 0.4 });

/** The keymap of docs/api.md (the same letters as viser's hotkeys): [component, sign]. */
export const DRIVE_KEYS = Object.freeze({
  i: [0, 1], k: [0, -1], j: [1, 1], l: [1, -1], u: [2, 1], o: [2, -1],
  y: [3, 1], h: [3, -1], t: [4, 1], g: [4, -1], n: [5, 1], m: [5, -1],
}); // prettier-ignore
export const RECORD_KEY = "r";

/** Which keys are held now; `velocity()` is the sum of their directions, each component ±1. */
export class HeldKeys {
  constructor() {
    this.keys = new Set();
  }

  /** A key went down: true when it is a drive key (the page then prevents its default). */
  down(key) {
    const k = String(key).toLowerCase();
    if (!(k in DRIVE_KEYS)) return false;
    this.keys.add(k);
    return true;
  }

  up(key) {
    return this.keys.delete(String(key).toLowerCase());
  }

  /** The page lost focus: a key released meanwhile never sends key-up, so forget them all. */
  clear() {
    this.keys.clear();
  }

  velocity() {
    const v = [0, 0, 0, 0, 0, 0];
    for (const k of this.keys) {
      const [i, sign] = DRIVE_KEYS[k];
      v[i] += sign;
    }
    return { translation: v.slice(0, 3), rotation: v.slice(3) };
  }
}

const clip = (x) => Math.max(-1, Math.min(1, x));

/** Sum velocity readings (keys, pads), each component clipped to [-1, 1]. */
export function combine(...readings) {
  const out = { translation: [0, 0, 0], rotation: [0, 0, 0] };
  for (const r of readings) {
    if (!r) continue;
    for (const part of ["translation", "rotation"]) {
      for (let i = 0; i < 3; i++) out[part][i] = clip(out[part][i] + (r[part]?.[i] || 0));
    }
  }
  return out;
}

const isZero = (v) => v.every((x) => x === 0);

/** wxyz quaternion of a rotation vector. */
export function rotvecQuat([x, y, z]) {
  const angle = Math.hypot(x, y, z);
  if (angle < 1e-12) return [1, 0, 0, 0];
  const s = Math.sin(angle / 2) / angle;
  return [Math.cos(angle / 2), x * s, y * s, z * s];
}

/** Hamilton product a * b (wxyz). */
export function quatMul([aw, ax, ay, az], [bw, bx, by, bz]) {
  return [
    aw * bw - ax * bx - ay * by - az * bz,
    aw * bx + ax * bw + ay * bz - az * by,
    aw * by - ax * bz + ay * bw + az * bx,
    aw * bz + ax * by - ay * bx + az * bw,
  ];
}

const conj = ([w, x, y, z]) => [w, -x, -y, -z];

/** The rotation angle of a unit quaternion (wxyz), in [0, π]. */
export function quatAngle(q) {
  return 2 * Math.atan2(Math.hypot(q[1], q[2], q[3]), Math.abs(q[0]));
}

/** A world-frame displacement and rotation (wxyz) as an XR-frame pose message part. */
export function worldToXr(d, q) {
  return { position: [d[0], d[2], -d[1]], xyzw: [q[1], q[3], -q[2], q[0]] };
}

/** Velocity in, pose messages out (see the module comment). */
export class VirtualController {
  constructor({ maxLead = MAX_LEAD, maxLeadAngle = MAX_LEAD_ANGLE } = {}) {
    this.maxLead = maxLead;
    this.maxLeadAngle = maxLeadAngle;
    this.engaged = false;
    this.d = [0, 0, 0]; // world displacement since the motion began
    this.q = [1, 0, 0, 0]; // world rotation since the motion began (wxyz)
    this.tcp0 = null; // the TCP pose {position, wxyz} when the motion began
    this.trigger = 0; // 1: send a trigger press next, 2: then its release
  }

  /** Toggle recording with the next message (the server acts on the trigger's rising edge). */
  pulseTrigger() {
    this.trigger = 1;
  }

  /**
   * One frame: `dt` seconds, a velocity `{translation, rotation}` in [-1, 1] (world frame),
   * `speed` in (0, 1], the TCP pose now ({position, wxyz}, world; null when unknown). Returns the
   * message body to send ({position, xyzw, squeeze, trigger}), or null when there is nothing to say.
   */
  step(dt, velocity, speed, tcp = null) {
    const moving = !isZero(velocity.translation) || !isZero(velocity.rotation);
    const wasEngaged = this.engaged;
    if (moving && !this.engaged) {
      // the first squeezed message is the anchor: it carries no motion yet
      this.engaged = true;
      this.d = [0, 0, 0];
      this.q = [1, 0, 0, 0];
      this.tcp0 = tcp ? { position: [...tcp.position], wxyz: [...tcp.wxyz] } : null;
    } else if (!moving) {
      this.engaged = false;
    }
    if (this.engaged && wasEngaged) {
      const s = Math.min(Math.max(dt, 0), MAX_FRAME_S) * speed;
      for (let i = 0; i < 3; i++) this.d[i] += velocity.translation[i] * MAX_LINEAR * s;
      const w = velocity.rotation.map((x) => x * MAX_ANGULAR * s);
      this.q = quatMul(rotvecQuat(w), this.q);
      this._holdLead(tcp);
    }
    const trigger = this.trigger === 1;
    if (!this.engaged && !wasEngaged && this.trigger === 0) return null;
    if (this.trigger > 0) this.trigger = (this.trigger + 1) % 3;
    return { ...worldToXr(this.d, this.q), squeeze: this.engaged, trigger };
  }

  /** Keep the controller within the leads of where the TCP has got to since the motion began. */
  _holdLead(tcp) {
    if (!tcp || !this.tcp0) return;
    const moved = [0, 1, 2].map((i) => tcp.position[i] - this.tcp0.position[i]);
    const lead = [0, 1, 2].map((i) => this.d[i] - moved[i]);
    const n = Math.hypot(...lead);
    if (n > this.maxLead) this.d = [0, 1, 2].map((i) => moved[i] + (lead[i] * this.maxLead) / n);
    const turned = quatMul(tcp.wxyz, conj(this.tcp0.wxyz)); // world rotation since the start
    let ahead = quatMul(this.q, conj(turned));
    if (ahead[0] < 0) ahead = ahead.map((v) => -v); // the short way round
    const angle = quatAngle(ahead);
    if (angle > this.maxLeadAngle) {
      const k = this.maxLeadAngle / Math.hypot(ahead[1], ahead[2], ahead[3]);
      this.q = quatMul(rotvecQuat([ahead[1] * k, ahead[2] * k, ahead[3] * k]), turned);
    }
  }
}

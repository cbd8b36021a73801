// The desktop client's drive panel (xr.html without a headset): gamepad / 3D mouse / held keys
// drive the session over the teleop socket; buttons record, undo N steps, re-record, trim, review.
//
// `editsApplicable` and `padLine` are pure; `DeskDriver` owns the panel and, once a frame, polls
// the Gamepad API (`getGamepads`, injectable: a test page hands in a synthetic pad), adds the held
// keys, and hands the velocity to a `VirtualController` whose pose messages go out on the socket
// with the device that moved (`gamepad`, `spacemouse`, `keyboard`), which labels the recording.
import { api, guarded, toast } from "./api.js";
import { combine, HeldKeys, RECORD_KEY, SPEED_RANGE, VirtualController } from "./drive.js";
import { ButtonEdges, pickPad, readPad } from "./gamepad.js";
import { el, route } from "./util.js";

/** Which controls apply in a session state (buttons are enabled only when they do). */
export function editsApplicable(state) {
  const recording = state?.recording ?? "idle";
  const steps = state?.recorded_steps ?? 0;
  return {
    record: state !== null && state !== undefined, // start from the scene's start, or stop
    undo: recording === "recording" && steps > 0,
    rerecord: recording === "recording" || recording === "review",
    trim: (recording === "recording" || recording === "review") && steps > 0,
    review: recording === "review",
  };
}

/** The panel's line about the pad in use (or how to wake one: Chromium lists a pad after a press). */
export function padLine(picked) {
  if (!picked) return "no gamepad or 3D mouse: press one of its buttons to connect it (keys work too)";
  return `${picked.mapping.name}: ${picked.pad.id || "unnamed"}`;
}

const KEYS_HELP = "hold I/K J/L U/O to move, Y/H T/G N/M to turn; R records";

function numberInput(id, value, min, label) {
  return el("input", { type: "number", id, value: String(value), min: String(min), step: "1",
    attrs: { "aria-label": label }, className: "num" });
}

export class DeskDriver {
  /**
   * `root`: the element the panel goes into; `socket`: the TeleopSocket; `getGamepads`: the
   * Gamepad API (navigator.getGamepads, bound); `onState(state)`: a state the REST edits answered.
   */
  constructor({ root, sessionId, socket, getGamepads, onState }) {
    this.sessionId = sessionId;
    this.socket = socket;
    this.getGamepads = getGamepads || (() => []);
    this.onStateCallback = onState || ((state) => this.onState(state));
    this.active = true; // false while presenting in VR: the XR controller drives then
    this.keys = new HeldKeys();
    this.controller = new VirtualController();
    this.edges = new ButtonEdges();
    this.state = null;
    this.last = null; // time of the last frame, ms
    this.device = "keyboard";
    this.stats = { frames: 0, sent: 0, pad: null, device: null, moving: false };
    this._build(root);
  }

  _build(root) {
    this.padText = el("div", { className: "muted", id: "drive-pad" }, padLine(null));
    this.speed = el("input", { type: "range", id: "drive-speed", min: String(SPEED_RANGE.min),
      max: String(SPEED_RANGE.max), step: String(SPEED_RANGE.step),
      value: String(SPEED_RANGE.initial), attrs: { "aria-label": "speed" } });
    this.speedText = el("span", { id: "drive-speed-value" });
    this.speed.addEventListener("input", () => this._showSpeed());
    const button = (id, text, fn) => el("button", { id, text, disabled: true, on: { click: fn } });
    this.buttons = {
      record: button("drive-record", "Record", () => this.toggleRecording()),
      undo: button("drive-undo", "Undo", () => this.undo()),
      rerecord: button("drive-rerecord", "Re-record", () => this.edit("rerecord")),
      trim: button("drive-trim", "Trim", () => this.trim()),
      accept: button("drive-accept", "Accept", () => this.review("accept")),
      discard: button("drive-discard", "Discard", () => this.review("discard")),
    };
    this.undoSteps = numberInput("drive-undo-steps", 5, 1, "steps to undo");
    this.trimStart = numberInput("drive-trim-start", 0, 0, "keep from step");
    this.trimEnd = numberInput("drive-trim-end", 1, 1, "keep up to step");
    const b = this.buttons;
    root.append(
      el("div", { className: "title" }, "Drive"),
      this.padText,
      el("label", {}, "speed ", this.speed, " ", this.speedText),
      el("div", { className: "muted" }, KEYS_HELP),
      el("div", { className: "row" }, b.record, b.rerecord),
      el("div", { className: "row" }, b.undo, this.undoSteps, "steps"),
      el("div", { className: "row" }, b.trim, "keep", this.trimStart, "to", this.trimEnd),
      el("div", { className: "row" }, b.accept, b.discard),
    );
    root.hidden = false;
    this._showSpeed();
  }

  _showSpeed() {
    this.speedText.textContent = `${Math.round(Number(this.speed.value) * 100)} %`;
  }

  /** Keyboard: hold-to-move (key-down starts, key-up stops); R toggles recording. */
  attachKeys(target) {
    const typing = (ev) => ev.target instanceof HTMLInputElement && ev.target.type !== "range";
    target.addEventListener("keydown", (ev) => {
      if (!this.active || typing(ev) || ev.ctrlKey || ev.metaKey || ev.altKey) return;
      if (ev.key.toLowerCase() === RECORD_KEY) {
        if (!ev.repeat) this.toggleRecording("keyboard");
        ev.preventDefault();
      } else if (this.keys.down(ev.key)) ev.preventDefault();
    });
    target.addEventListener("keyup", (ev) => this.keys.up(ev.key));
    target.addEventListener("blur", () => this.keys.clear());
  }

  /** A state from the socket or a REST answer: remember the TCP, enable what applies. */
  onState(state) {
    const enteringReview = state.recording === "review" && this.state?.recording !== "review";
    this.state = state;
    const can = editsApplicable(state);
    for (const [name, btn] of Object.entries(this.buttons)) {
      btn.disabled = !(name === "accept" || name === "discard" ? can.review : can[name]);
    }
    this.buttons.record.textContent = state.recording === "recording" ? "Stop" : "Record";
    if (enteringReview) {
      this.trimStart.value = "0";
      this.trimEnd.value = String(Math.max(1, state.recorded_steps));
    }
  }

  /** Once per animation frame (time in ms): poll the pad and the keys, send the pose. */
  frame(time) {
    if (!this.active) return;
    const dt = this.last === null ? 0 : (time - this.last) / 1000;
    this.last = time;
    this.stats.frames += 1;
    const picked = pickPad(this.getGamepads());
    const padName = picked ? `${picked.mapping.name}:${picked.pad.id}` : null;
    if (padName !== this.stats.pad) {
      this.stats.pad = padName;
      this.padText.textContent = padLine(picked);
    }
    let padReading = null;
    if (picked) {
      padReading = readPad(picked.pad, picked.mapping);
      for (const name of this.edges.pressed(padReading.buttons)) {
        if (name === "record") this.toggleRecording(picked.mapping.name);
        if (name === "undo" && editsApplicable(this.state).undo) this.undo(1);
      }
    }
    const keyReading = this.keys.velocity();
    const velocity = combine(padReading, keyReading);
    const padMoves = padReading && [...padReading.translation, ...padReading.rotation].some((x) => x);
    const keysMove = [...keyReading.translation, ...keyReading.rotation].some((x) => x);
    if (!this.controller.engaged && (padMoves || keysMove)) {
      this.device = padMoves ? picked.mapping.name : "keyboard"; // one device per motion
    }
    this.stats.moving = padMoves || keysMove;
    const msg = this.controller.step(dt, velocity, Number(this.speed.value), this.state?.tcp);
    if (!msg) return;
    if (this.socket?.sendPose(time, msg.position, msg.xyzw, msg.squeeze, msg.trigger, this.device)) {
      this.stats.sent += 1;
      this.stats.device = this.device;
    }
  }

  /** Start / stop recording through the socket's trigger (labelled with the device). */
  toggleRecording(device) {
    if (!this.socket?.open) {
      toast("Teleop link is down: cannot toggle recording", "error");
      return;
    }
    if (device) this.device = device;
    this.controller.pulseTrigger();
  }

  async _post(what, path, body) {
    const session = await guarded(what, () => api(path, { method: "POST", body }));
    if (session?.state) this.onStateCallback(session.state);
    return session;
  }

  undo(steps = Number(this.undoSteps.value)) {
    return this._post("Undo", route`/api/sessions/${this.sessionId}/recording/undo`, { steps });
  }

  trim() {
    const body = { start: Number(this.trimStart.value), end: Number(this.trimEnd.value) };
    return this._post("Trim", route`/api/sessions/${this.sessionId}/recording/trim`, body);
  }

  edit(kind) {
    return this._post("Re-record", route`/api/sessions/${this.sessionId}/recording/${kind}`);
  }

  review(action) {
    const path = route`/api/sessions/${this.sessionId}/recording`;
    return this._post(action === "accept" ? "Accept" : "Discard", path, { action });
  }
}

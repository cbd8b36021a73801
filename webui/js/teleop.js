// The teleop WebSocket of docs/api.md: pose messages out, session state in, reconnects on drops.
import { getToken } from "./api.js";

const CLOSE_REASONS = {
  4403: "the studio token is wrong or missing (set it on the start page)",
  4404: "the session does not exist any more (open a new one)",
};

export class TeleopSocket {
  /** `onState(state)` for each `state` message, `onStatus(text, final)` for connection news. */
  constructor(sessionId, { onState, onError, onStatus }) {
    this.sessionId = sessionId;
    this.onState = onState;
    this.onError = onError;
    this.onStatus = onStatus;
    this.ws = null;
    this.closedForGood = false;
    this.retryMs = 500;
    this.sent = 0;
    this.received = 0;
  }

  url() {
    const proto = window.location.protocol === "https:" ? "wss:" : "ws:";
    const token = encodeURIComponent(getToken());
    return `${proto}//${window.location.host}/api/sessions/${encodeURIComponent(this.sessionId)}/xr?token=${token}`;
  }

  connect() {
    if (this.closedForGood) return;
    const ws = new WebSocket(this.url());
    this.ws = ws;
    ws.onopen = () => {
      this.retryMs = 500;
      this.onStatus("connected", false);
    };
    ws.onmessage = (ev) => {
      let msg;
      try {
        msg = JSON.parse(ev.data);
      } catch {
        return;
      }
      this.received += 1;
      if (msg.type === "state") this.onState(msg.state);
      else if (msg.type === "error") this.onError(msg.detail);
    };
    ws.onclose = (ev) => {
      if (this.ws !== ws) return;
      this.ws = null;
      const reason = CLOSE_REASONS[ev.code];
      if (reason) {
        this.closedForGood = true;
        this.onStatus(`disconnected: ${reason}`, true);
        return;
      }
      this.onStatus(`disconnected (code ${ev.code}); retrying`, false);
      window.setTimeout(() => this.connect(), this.retryMs);
      this.retryMs = Math.min(this.retryMs * 2, 5000);
    };
  }

  get open() {
    return this.ws?.readyState === WebSocket.OPEN;
  }

  /**
   * One pose message; dropped (not queued) when the socket is down or backed up. `device`
   * (gamepad, spacemouse, keyboard; default webxr) labels the steps and the recording.
   */
  sendPose(t, position, xyzw, squeeze, trigger, device = undefined) {
    if (!this.open || this.ws.bufferedAmount > 64 * 1024) return false;
    const msg = { type: "pose", t, position, xyzw, squeeze, trigger };
    if (device) msg.device = device;
    this.ws.send(JSON.stringify(msg));
    this.sent += 1;
    return true;
  }

  close() {
    this.closedForGood = true;
    this.ws?.close();
  }
}

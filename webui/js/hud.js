// The head-up display: the same lines in a DOM box (desktop) and on a panel in the 3D scene (VR).
import * as THREE from "three";
import { el } from "./util.js";

export class Hud {
  constructor(element) {
    this.element = element;
    this.canvas = document.createElement("canvas");
    this.canvas.width = 512;
    this.canvas.height = 256;
    this.texture = new THREE.CanvasTexture(this.canvas);
    this.texture.colorSpace = THREE.SRGBColorSpace;
    this.panel = new THREE.Mesh(
      new THREE.PlaneGeometry(0.4, 0.2),
      new THREE.MeshBasicMaterial({ map: this.texture, transparent: true }),
    );
    this.panel.name = "hud";
    this.lines = [];
  }

  /** Lines for a Session (docs/api.md) plus connection notes. */
  static linesFor(session, notes = []) {
    const s = session?.state;
    if (!s) return ["AV Studio", ...notes];
    const rec = s.recording === "recording" ? `● recording (${s.recorded_steps} steps)` : s.recording;
    const outcome = s.success ? "success" : s.collision ? `collision: ${s.collision}` : s.done ? "done" : "running";
    return [
      `${session.mode.toUpperCase()} session ${session.id}`,
      `episode ${s.episode} · step ${s.step} · ${outcome}`,
      `reward ${Number(s.reward).toFixed(3)} · return ${Number(s.return).toFixed(3)}`,
      `recording: ${rec}`,
      ...notes,
    ];
  }

  show(lines) {
    if (lines.join("\n") === this.lines.join("\n")) return;
    this.lines = lines;
    const rows = lines.map((text, i) => el("div", { className: i === 0 ? "title" : undefined, text }));
    this.element.replaceChildren(...rows);
    const ctx = this.canvas.getContext("2d");
    ctx.clearRect(0, 0, this.canvas.width, this.canvas.height);
    ctx.fillStyle = "rgba(20, 24, 32, 0.82)";
    ctx.fillRect(0, 0, this.canvas.width, this.canvas.height);
    ctx.fillStyle = "#ffffff";
    lines.slice(0, 7).forEach((text, i) => {
      ctx.font = i === 0 ? "bold 28px sans-serif" : "24px sans-serif";
      ctx.fillText(text, 16, 40 + i * 34, this.canvas.width - 32);
    });
    this.texture.needsUpdate = true;
  }
}

// `&emulate=1`: iwer's emulated Meta Quest 3, so the WebXR client runs on a desktop without a
// headset. Chromium has a native navigator.xr, hence forceInstall. Keys drive the right
// controller while in VR: W/S forward/back, A/D left/right, R/F up/down (1 cm a press),
// hold Space = squeeze (the clutch), T = pull the trigger (start/stop recording).
import { XRDevice, metaQuest3 } from "iwer";

export const EMULATION_HELP = "emulated Quest 3: W/S A/D R/F move · hold Space = squeeze · T = trigger";

export function installEmulatedHeadset() {
  const device = new XRDevice(metaQuest3);
  device.installRuntime({ forceInstall: true });
  const right = device.controllers.right;
  const step = 0.01;
  const moves = {
    KeyW: [0, 0, -step],
    KeyS: [0, 0, step],
    KeyA: [-step, 0, 0],
    KeyD: [step, 0, 0],
    KeyR: [0, step, 0],
    KeyF: [0, -step, 0],
  };
  window.addEventListener("keydown", (ev) => {
    if (ev.target instanceof HTMLInputElement) return;
    const move = moves[ev.code];
    if (move) {
      const p = right.position;
      right.position.set(p.x + move[0], p.y + move[1], p.z + move[2]);
    } else if (ev.code === "Space") {
      right.updateButtonValue("squeeze", 1);
      ev.preventDefault();
    } else if (ev.code === "KeyT" && !ev.repeat) {
      right.updateButtonValue("trigger", 1);
    }
  });
  window.addEventListener("keyup", (ev) => {
    if (ev.code === "Space") right.updateButtonValue("squeeze", 0);
    else if (ev.code === "KeyT") right.updateButtonValue("trigger", 0);
  });
  return device;
}

// The WebXR operator client (/xr.html?session=ID[&emulate=1]).
//
// Renders a session's scene in three.js (a 3D viewer on a desktop), and in an immersive-vr
// session streams the right controller's grip pose, squeeze (clutch) and trigger (recording) to
// the server once per XR frame over the teleop WebSocket; the gripper follows the server's
// `state` answers, never the controller directly, so what the operator sees is what the env did.
// Without a headset a gamepad, a 3D mouse or held keys drive it from the page (desk_drive.js).
// `pageOptions` and `controllerReading` are pure; `main()` (xr.html) builds and runs the client.
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { adoptTokenFromUrl, api, errorText, getOperator, guarded, toast } from "./api.js";
import { DeskDriver } from "./desk_drive.js";
import { Hud } from "./hud.js";
import { StudioScene } from "./scene3d.js";
import { TeleopSocket } from "./teleop.js";
import { $, route } from "./util.js";

// In VR the bin stands at a table's height in front of the operator; motion is relative (a
// clutch), so where the scene is placed does not change what the controller does.
const XR_PLACEMENT = new THREE.Vector3(0, 1.0, -0.55);
const HUD_PANEL_POSITION = new THREE.Vector3(0, 1.45, -0.85);
const POLL_MS = 500;
const MARKER_IDLE = 0xdddddd;
const MARKER_SQUEEZED = 0x2fbf71;

/** The page's query: `?session=ID` (null: none) and `&emulate=1` (iwer's emulated headset). */
export function pageOptions(search) {
  const params = new URLSearchParams(search);
  return { sessionId: params.get("session"), emulate: params.get("emulate") === "1" };
}

/**
 * What the server is told about a controller: grip position, orientation (x, y, z, w), squeeze
 * and trigger, from an XR pose and the xr-standard gamepad (buttons[0] trigger, [1] squeeze).
 */
export function controllerReading(pose, gamepad) {
  const p = pose.transform.position;
  const q = pose.transform.orientation;
  const buttons = gamepad?.buttons || [];
  return {
    position: [p.x, p.y, p.z],
    xyzw: [q.x, q.y, q.z, q.w],
    trigger: Boolean(buttons[0]?.pressed),
    squeeze: Boolean(buttons[1]?.pressed),
  };
}

/** Why the Enter VR button is off: no XR device here, or no secure context for WebXR. */
export function vrUnavailableReason(isSecureContext) {
  return isSecureContext
    ? "This browser has no immersive-vr device; add &emulate=1 to the URL to emulate one."
    : "WebXR needs HTTPS (or localhost).";
}

/** The three.js side: renderer, scene, desktop camera and orbit, studio scene, HUD, marker. */
function createView() {
  const renderer = new THREE.WebGLRenderer({ antialias: true });
  renderer.setPixelRatio(window.devicePixelRatio);
  renderer.setSize(window.innerWidth, window.innerHeight);
  renderer.xr.enabled = true;
  renderer.xr.setReferenceSpaceType("local-floor");
  document.body.prepend(renderer.domElement);

  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x20242c);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x404050, 2.0));
  const sun = new THREE.DirectionalLight(0xffffff, 1.5);
  sun.position.set(0.5, 2, 1);
  scene.add(sun);

  // The desktop viewer's camera looks at the bin from the front, above.
  const camera = new THREE.PerspectiveCamera(50, window.innerWidth / window.innerHeight, 0.01, 50);
  camera.position.set(0, 0.55, 0.6);
  const orbit = new OrbitControls(camera, renderer.domElement);
  orbit.target.set(0, 0.05, 0);
  orbit.update();

  const studio = new StudioScene();
  scene.add(studio.root);
  const hud = new Hud($("#hud"));
  scene.add(hud.panel);
  const marker = new THREE.Mesh(
    new THREE.BoxGeometry(0.03, 0.03, 0.1),
    new THREE.MeshStandardMaterial({ color: MARKER_IDLE }),
  );
  marker.visible = false;
  scene.add(marker);

  window.addEventListener("resize", () => {
    camera.aspect = window.innerWidth / window.innerHeight;
    camera.updateProjectionMatrix();
    renderer.setSize(window.innerWidth, window.innerHeight);
  });

  /** On a desktop the DOM HUD shows the lines; in VR this panel floats behind the bin. */
  function placeScene(presenting) {
    studio.root.position.copy(presenting ? XR_PLACEMENT : new THREE.Vector3());
    hud.panel.visible = presenting;
    hud.panel.position.copy(HUD_PANEL_POSITION);
  }
  placeScene(false);
  return { renderer, scene, camera, orbit, studio, hud, marker, placeScene };
}

async function createSession() {
  const s = await api("/api/sessions", {
    method: "POST",
    body: { mode: "vr", operator: getOperator(), input_device: "webxr" },
  });
  const url = new URL(window.location.href);
  url.searchParams.set("session", s.id);
  window.location.assign(url.toString());
}

/** Build the client for this page's session and run it. */
export async function main() {
  const options = pageOptions(window.location.search);
  // What tests and curious developers can read: window.avstudioXR.
  const status = {
    ready: false,
    sessionId: options.sessionId,
    session: null,
    presenting: false,
    socket: "idle",
    posesSent: 0,
    statesReceived: 0,
    lastError: null,
    scene: null,
    device: null,
  };
  window.avstudioXR = status;

  const view = createView();
  const { renderer, studio, hud, marker } = view;
  let socket = null;
  let driver = null; // the desktop drive panel (gamepad, 3D mouse, keys), once the socket is up
  let episode = null;
  const notes = new Map(); // HUD lines below the state: connection, emulation help

  function redrawHud() {
    hud.show(Hud.linesFor(status.session, [...notes.values()]));
  }

  function applyState(state) {
    if (!status.session) return;
    const newEpisode = episode !== null && state.episode !== episode;
    status.session = { ...status.session, state };
    episode = state.episode;
    studio.setTcp(state.tcp);
    driver?.onState(state);
    redrawHud();
    // A reset (VR: a new random scene) changes the geometry: fetch it again.
    if (newEpisode) loadScene();
  }

  async function loadScene() {
    const geometry = await api(route`/api/sessions/${status.sessionId}/scene`);
    studio.update(geometry);
    if (geometry.cloud_url) {
      const res = await api(geometry.cloud_url, { raw: true });
      studio.setCloud(await res.arrayBuffer());
    }
    status.scene = { ...studio.stats };
  }

  function connectSocket() {
    socket = new TeleopSocket(status.sessionId, {
      onState: (state) => {
        status.statesReceived += 1;
        applyState(state);
      },
      onError: (detail) => {
        status.lastError = detail;
        toast(`Teleop: ${detail}`, "error");
      },
      onStatus: (text, final) => {
        status.socket = text;
        notes.set("socket", `link: ${text}`);
        redrawHud();
        if (final) toast(`Teleop link ${text}`, "error");
      },
    });
    socket.connect();
  }

  // Without an XR session nothing streams state, so poll: observers see viser's keyboard motion.
  async function poll() {
    if (!status.session || (status.presenting && socket?.open)) return;
    try {
      applyState((await api(route`/api/sessions/${status.sessionId}`)).state);
    } catch (err) {
      if (err.status === 404) notes.set("session", "this session was closed");
      redrawHud();
    }
  }

  // ---- XR -----------------------------------------------------------------------------------

  /** Per XR frame: the right controller's grip pose and buttons, to the server. */
  function streamController(time, frame) {
    const session = renderer.xr.getSession();
    const space = renderer.xr.getReferenceSpace();
    if (!session || !space) return;
    for (const source of session.inputSources) {
      if (source.handedness !== "right" || !source.gripSpace) continue;
      const pose = frame.getPose(source.gripSpace, space);
      if (!pose) continue;
      const c = controllerReading(pose, source.gamepad);
      marker.visible = true;
      marker.position.set(...c.position);
      marker.quaternion.set(...c.xyzw);
      marker.material.color.set(c.squeeze ? MARKER_SQUEEZED : MARKER_IDLE);
      if (socket?.sendPose(time, c.position, c.xyzw, c.squeeze, c.trigger)) status.posesSent += 1;
      return;
    }
  }

  renderer.setAnimationLoop((time, frame) => {
    if (frame) streamController(time, frame);
    else {
      view.orbit.update();
      driver?.frame(time);
    }
    renderer.render(view.scene, view.camera);
  });
  renderer.xr.addEventListener("sessionstart", () => {
    status.presenting = true;
    if (driver) driver.active = false;
    view.placeScene(true);
    $("#enter-vr").textContent = "Exit VR";
  });
  renderer.xr.addEventListener("sessionend", () => {
    status.presenting = false;
    if (driver) driver.active = true;
    marker.visible = false;
    view.placeScene(false);
    $("#enter-vr").textContent = "Enter VR";
  });

  async function toggleVr() {
    const current = renderer.xr.getSession();
    if (current) {
      await current.end();
      return;
    }
    const xrSession = await navigator.xr.requestSession("immersive-vr", {
      requiredFeatures: ["local-floor"],
    });
    await renderer.xr.setSession(xrSession);
  }

  async function setUpVrButton() {
    const button = $("#enter-vr");
    let supported = false;
    try {
      supported = Boolean(navigator.xr) && (await navigator.xr.isSessionSupported("immersive-vr"));
    } catch {
      supported = false;
    }
    if (!supported) {
      button.textContent = "VR not available";
      button.title = vrUnavailableReason(window.isSecureContext);
      return;
    }
    button.disabled = false;
    button.onclick = () => guarded("Entering VR", toggleVr);
  }

  // ---- start --------------------------------------------------------------------------------

  adoptTokenFromUrl();
  if (options.emulate) {
    const { installEmulatedHeadset, EMULATION_HELP } = await import("./emulate.js");
    status.device = installEmulatedHeadset();
    notes.set("emulate", EMULATION_HELP);
  }
  await setUpVrButton();
  if (!status.sessionId) {
    notes.set("session", "no session: open one (or add ?session=ID to the URL)");
    redrawHud();
    const button = $("#new-session");
    button.hidden = false;
    button.onclick = () => guarded("Opening a VR session", createSession);
    return;
  }
  try {
    status.session = await api(route`/api/sessions/${status.sessionId}`);
    episode = status.session.state.episode;
    await loadScene();
    studio.setTcp(status.session.state.tcp);
  } catch (err) {
    status.lastError = errorText(err);
    notes.set("session", `cannot load session ${status.sessionId}: ${status.lastError}`);
    redrawHud();
    toast(notes.get("session"), "error");
    return;
  }
  redrawHud();
  connectSocket();
  driver = new DeskDriver({
    root: $("#drive"),
    sessionId: status.sessionId,
    socket,
    getGamepads: () => (navigator.getGamepads ? navigator.getGamepads() : []),
    onState: applyState,
  });
  driver.attachKeys(window);
  driver.onState(status.session.state);
  status.drive = driver.stats;
  window.setInterval(poll, POLL_MS);
  status.ready = true;
}

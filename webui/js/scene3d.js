// three.js objects for a session's SceneGeometry (docs/api.md): bin, parts, grasp area, cloud,
// pose estimates and the gripper at the TCP. Everything lives under the world root (frames.js).
import * as THREE from "three";
import { setWorldPose, worldRoot } from "./frames.js";

const COLORS = {
  bin: 0x3b6fb6,
  part: 0xa8adb5,
  target: 0xf0a030,
  grasp: 0x2fbf71,
  gripper: 0x30343c,
  cloud: 0x7fd6ff,
  floor: 0x3a3f48,
};

function meshGeometry(mesh) {
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute("position", new THREE.Float32BufferAttribute(mesh.vertices, 3));
  geometry.setIndex(mesh.faces);
  geometry.computeVertexNormals();
  return geometry;
}

function fallbackGripper() {
  // Two fingers and a palm, about a Robotiq 2F-85's size, TCP at the fingertips' centre (+z approach).
  const group = new THREE.Group();
  const mat = new THREE.MeshStandardMaterial({ color: COLORS.gripper, metalness: 0.3, roughness: 0.6 });
  const palm = new THREE.Mesh(new THREE.BoxGeometry(0.09, 0.03, 0.03), mat);
  palm.position.z = -0.06;
  for (const side of [-1, 1]) {
    const finger = new THREE.Mesh(new THREE.BoxGeometry(0.01, 0.02, 0.05), mat);
    finger.position.set(side * 0.035, 0, -0.025);
    group.add(finger);
  }
  group.add(palm);
  return group;
}

/** Everything a scene shows; `update(geometry)` rebuilds it, `setTcp(pose)` moves the gripper. */
export class StudioScene {
  constructor() {
    this.root = worldRoot();
    this.content = new THREE.Group();
    this.root.add(this.content);
    this.tcp = new THREE.Group();
    this.tcp.name = "tcp";
    this.tcp.add(new THREE.AxesHelper(0.05));
    this.gripper = fallbackGripper();
    this.tcp.add(this.gripper);
    this.root.add(this.tcp);
    this.cloud = null;
    this.stats = { boxes: 0, parts: 0, targets: 0, cloudPoints: 0, estimates: 0 };
  }

  clear() {
    for (const child of [...this.content.children]) {
      this.content.remove(child);
      child.traverse((o) => {
        o.geometry?.dispose();
        o.material?.dispose?.();
      });
    }
    this.cloud = null;
  }

  update(geometry) {
    this.clear();
    const floor = new THREE.Mesh(
      new THREE.PlaneGeometry(1.2, 1.0),
      new THREE.MeshStandardMaterial({ color: COLORS.floor, roughness: 0.9 }),
    );
    // The bin's floor is at z = 0; the bin stands on the cell floor under it.
    const boxes = geometry.bin?.boxes || [];
    const minZ = boxes.reduce((m, b) => Math.min(m, b.position[2] - b.size[2] / 2), 0);
    floor.position.z = minZ - 0.001;
    this.content.add(floor);

    const binMat = new THREE.MeshStandardMaterial({
      color: COLORS.bin,
      roughness: 0.7,
      transparent: true,
      opacity: 0.85,
    });
    for (const box of boxes) {
      const m = new THREE.Mesh(new THREE.BoxGeometry(...box.size), binMat);
      setWorldPose(m, box);
      m.name = "bin";
      this.content.add(m);
    }

    let targets = 0;
    for (const part of geometry.parts || []) {
      const mat = new THREE.MeshStandardMaterial({
        color: part.target ? COLORS.target : COLORS.part,
        metalness: 0.5,
        roughness: 0.45,
        emissive: part.target ? 0x402000 : 0x000000,
      });
      const m = new THREE.Mesh(meshGeometry(part.mesh), mat);
      m.name = `part ${part.slot} ${part.class}${part.target ? " (target)" : ""}`;
      setWorldPose(m, part);
      this.content.add(m);
      if (part.target) targets += 1;
    }

    if (geometry.grasp_area) this.content.add(this.graspArea(geometry.grasp_area));

    for (const est of geometry.estimates || []) {
      const axes = new THREE.AxesHelper(0.03 + 0.04 * (est.confidence ?? 0));
      setWorldPose(axes, est);
      axes.name = `estimate ${est.class} ${Number(est.confidence ?? 0).toFixed(2)}`;
      this.content.add(axes);
    }

    if (geometry.gripper?.mesh?.vertices?.length) {
      this.tcp.remove(this.gripper);
      this.gripper = new THREE.Mesh(
        meshGeometry(geometry.gripper.mesh),
        new THREE.MeshStandardMaterial({ color: COLORS.gripper, metalness: 0.3, roughness: 0.6 }),
      );
      this.tcp.add(this.gripper);
    }
    this.setTcp(geometry.tcp);
    this.stats = {
      boxes: boxes.length,
      parts: (geometry.parts || []).length,
      targets,
      cloudPoints: 0,
      estimates: (geometry.estimates || []).length,
    };
  }

  /** The target's grasp band: the TCP may slide ±half_length along the area's y axis. */
  graspArea(area) {
    const group = new THREE.Group();
    group.name = "grasp area";
    const mat = new THREE.MeshBasicMaterial({ color: COLORS.grasp, transparent: true, opacity: 0.55 });
    const length = Math.max(2 * (area.half_length || 0), 0.004);
    const band = new THREE.Mesh(new THREE.CylinderGeometry(0.012, 0.012, length, 16), mat);
    group.add(band); // three's cylinder runs along its y axis, the band's slide axis
    const approach = new THREE.ArrowHelper(
      new THREE.Vector3(0, 0, 1),
      new THREE.Vector3(0, 0, -0.08),
      0.07,
      COLORS.grasp,
    );
    group.add(approach); // the approach direction: the area's +z, palm to fingertips
    setWorldPose(group, area);
    return group;
  }

  /** A float32 little-endian N×3 world-frame cloud (GET /api/sessions/{id}/cloud). */
  setCloud(buffer) {
    if (this.cloud) {
      this.content.remove(this.cloud);
      this.cloud.geometry.dispose();
    }
    const points = new Float32Array(buffer);
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.BufferAttribute(points, 3));
    this.cloud = new THREE.Points(
      geometry,
      new THREE.PointsMaterial({ color: COLORS.cloud, size: 0.003, sizeAttenuation: true }),
    );
    this.cloud.name = "point cloud";
    this.content.add(this.cloud);
    this.stats.cloudPoints = points.length / 3;
  }

  setTcp(pose) {
    setWorldPose(this.tcp, pose);
  }
}

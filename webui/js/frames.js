// The one place where the twin's frame meets three.js's.
//
// The twin (MuJoCo) is z-up: metres, origin at the bin's inner floor centre, quaternions wxyz.
// three.js and WebXR are y-up. Everything the server describes is put under `worldRoot()`, a
// group turned -90° about x, so inside it positions and quaternions are the server's own numbers:
// world (x, y, z) appears at three.js (x, z, -y), the same axis map the server applies to XR
// controller motion (XR x → world x, XR y → world z, XR z → world −y).
import * as THREE from "three";

/** The group that holds everything given in world (MuJoCo) coordinates. */
export function worldRoot() {
  const root = new THREE.Group();
  root.name = "world (MuJoCo z-up)";
  root.rotation.x = -Math.PI / 2;
  return root;
}

/** Place an object inside `worldRoot()` at a world pose `{position:[3], wxyz:[4]}`. */
export function setWorldPose(object, pose) {
  if (!pose) return;
  const [x, y, z] = pose.position;
  object.position.set(x, y, z);
  if (pose.wxyz) {
    const [w, qx, qy, qz] = pose.wxyz;
    object.quaternion.set(qx, qy, qz, w).normalize();
  }
}

/** A world point as a three.js (y-up) vector; for code outside `worldRoot()`. */
export function worldToThree([x, y, z]) {
  return new THREE.Vector3(x, z, -y);
}

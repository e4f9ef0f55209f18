// Renders ONE frame of a .glb at a given animation time, with a camera given by the caller, then sets
// window.__frameReady = true (or window.__frameError = "message") and window.__info (what the loader kept).
//
// URL query parameters (all required except flat):
//   glb=URL                 the .glb to load
//   w=INT, h=INT            canvas size in pixels (pixel ratio 1)
//   t=SECONDS               animation time; every clip plays once and holds its last pose past its end
//   bg=R,G,B                background, sRGB floats 0..1 (the value the output pixels get)
//   fov=RADIANS             vertical field of view
//   aspect=, near=, far=    the rest of the OpenGL perspective projection
//   pose=M00,M01,...,M33    camera-to-world 4x4, 16 numbers row-major (numpy's order); the camera looks down -Z
//   flat=R,G,B              optional: draw every mesh unlit in this sRGB colour (a pure silhouette)

import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
// meshopt-compressed assets (EXT_meshopt_compression, fapstream's gltf_encoding=meshopt) need the decoder
import { MeshoptDecoder } from "three/addons/libs/meshopt_decoder.module.js";

const query = new URLSearchParams(window.location.search);

function numbers(name, count) {
  const raw = query.get(name);
  if (raw === null) throw new Error(`missing query parameter "${name}"`);
  const values = raw.split(",").map(Number);
  if (values.length !== count || !values.every(Number.isFinite)) {
    throw new Error(`query parameter "${name}" needs ${count} finite number(s), got "${raw}"`);
  }
  return values;
}

const number = (name) => numbers(name, 1)[0];

// Colours from Python are what the output pixels should be (sRGB); three.js works in linear sRGB and
// converts back on output, so say which space the numbers are in.
const srgb = ([r, g, b]) => new THREE.Color().setRGB(r, g, b, THREE.SRGBColorSpace);

function countInfo(gltf) {
  const info = { meshes: 0, morphTargets: 0, morphTargetNames: [], skinnedMeshes: 0, bones: 0,
                 clips: gltf.animations.length, tracks: 0, duration: 0 };
  gltf.scene.traverse((obj) => {
    if (!obj.isMesh) return;
    info.meshes += 1;
    // a glTF mesh with several primitives becomes several three.js meshes sharing the targets,
    // so report the largest per-mesh count, not a sum
    const n = obj.morphTargetInfluences ? obj.morphTargetInfluences.length : 0;
    if (n > info.morphTargets) {
      info.morphTargets = n;
      const names = Object.entries(obj.morphTargetDictionary || {}).sort((a, b) => a[1] - b[1]);
      info.morphTargetNames = names.map(([name]) => name);
    }
    if (obj.isSkinnedMesh) {
      info.skinnedMeshes += 1;
      info.bones = Math.max(info.bones, obj.skeleton.bones.length);
    }
  });
  for (const clip of gltf.animations) {
    info.tracks += clip.tracks.length;
    info.duration = Math.max(info.duration, clip.duration);
  }
  return info;
}

async function main() {
  const width = Math.round(number("w"));
  const height = Math.round(number("h"));
  const time = number("t");
  const pose = numbers("pose", 16);
  const url = query.get("glb");
  if (!url) throw new Error('missing query parameter "glb"');
  const flat = query.has("flat") ? srgb(numbers("flat", 3)) : null;

  const renderer = new THREE.WebGLRenderer({
    canvas: document.getElementById("frame"), antialias: false, preserveDrawingBuffer: true,
  });
  renderer.setPixelRatio(1);
  renderer.setSize(width, height);
  renderer.outputColorSpace = THREE.SRGBColorSpace;
  // three.js only logs shader compile/link failures; make them fail the frame
  let shaderError = null;
  renderer.debug.onShaderError = (gl, program) => {
    shaderError = gl.getProgramInfoLog(program) || "shader compile/link failed";
  };

  let gltf;
  try {
    gltf = await new GLTFLoader().setMeshoptDecoder(MeshoptDecoder).loadAsync(url);
  } catch (err) {
    throw new Error(`GLTFLoader could not load ${url}: ${(err && err.message) || err}`);
  }
  window.__info = countInfo(gltf);

  const scene = new THREE.Scene();
  scene.background = srgb(numbers("bg", 3));
  scene.add(gltf.scene);
  gltf.scene.traverse((obj) => {
    if (!obj.isMesh) return;
    // bounds are computed from the rest pose; a morphed or skinned frame may leave them, so never cull
    obj.frustumCulled = false;
    if (flat) obj.material = new THREE.MeshBasicMaterial({ color: flat, side: THREE.DoubleSide });
  });

  // The camera is exactly the caller's: pose as given (no lookAt, no auto update), OpenGL projection.
  const camera = new THREE.PerspectiveCamera(THREE.MathUtils.radToDeg(number("fov")),
                                             number("aspect"), number("near"), number("far"));
  camera.matrixAutoUpdate = false;
  camera.matrix.set(...pose);  // Matrix4.set takes row-major arguments
  camera.matrixWorld.copy(camera.matrix);  // the camera is a child of the scene root (identity)
  camera.matrixWorldInverse.copy(camera.matrixWorld).invert();
  camera.updateProjectionMatrix();
  // lights ride with the camera, so whatever it looks at is lit from the front
  scene.add(camera);
  scene.add(new THREE.AmbientLight(0xffffff, 1.0));
  const key = new THREE.DirectionalLight(0xffffff, 2.0);
  key.position.set(0.3, 0.4, 0);
  key.target.position.set(0, 0, -1);
  camera.add(key, key.target);

  // play every clip once, holding the last pose at and past its end (the default loop would wrap
  // t == duration back to the first pose)
  const mixer = new THREE.AnimationMixer(gltf.scene);
  for (const clip of gltf.animations) {
    const action = mixer.clipAction(clip);
    action.setLoop(THREE.LoopOnce, 1);
    action.clampWhenFinished = true;
    action.play();
  }
  mixer.setTime(time);

  renderer.render(scene, camera);
  if (shaderError) throw new Error(`WebGL shader error: ${shaderError}`);
  const gl = renderer.getContext();
  const glError = gl.getError();
  if (glError !== gl.NO_ERROR) throw new Error(`WebGL error 0x${glError.toString(16)} after rendering`);
  window.__frameReady = true;
}

main().catch((err) => {
  window.__frameError = String((err && err.message) || err);
});

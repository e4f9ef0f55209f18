// Loads a .glb with three.js's GLTFLoader, plays its animation "fapstream" (or that of the file `clip`, e.g. a
// weights-only clip, on the first file's scene: tracks bind by node name) with an AnimationMixer at time `t`,
// and sets window.__pose: every object's glTF node (parser.associations), its morphTargetInfluences (per
// primitive) and its local quaternion and position; then window.__poseReady = true (or __poseError).
//
// URL query: glb=URL, t=SECONDS, clip=URL (optional).

import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

const query = new URLSearchParams(window.location.search);

async function main() {
  const loader = new GLTFLoader();
  const avatar = await loader.loadAsync(query.get("glb"));
  const source = query.has("clip") ? await loader.loadAsync(query.get("clip")) : avatar;
  const clip = source.animations.find((c) => c.name === "fapstream");
  if (!clip) throw new Error("no animation named fapstream");
  const unbound = [];
  const warn = console.warn;
  console.warn = (...args) => { unbound.push(args.join(" ")); warn(...args); };  // "No target node found ..."
  const mixer = new THREE.AnimationMixer(avatar.scene);
  const action = mixer.clipAction(clip);
  action.setLoop(THREE.LoopOnce, 1);
  action.clampWhenFinished = true;
  action.play();
  mixer.setTime(Number(query.get("t")));
  console.warn = warn;
  const assoc = avatar.parser.associations;
  const objects = [];
  avatar.scene.traverse((obj) => {
    const own = assoc.get(obj) || {};
    const up = assoc.get(obj.parent) || {};
    const node = own.nodes !== undefined ? own.nodes : (obj.isMesh && up.nodes !== undefined ? up.nodes : null);
    if (node === null) return;
    objects.push({
      node, mesh: own.meshes !== undefined ? own.meshes : null, primitive: own.primitives !== undefined ? own.primitives : 0,
      influences: obj.morphTargetInfluences ? Array.from(obj.morphTargetInfluences) : null,
      own: own.nodes !== undefined, q: obj.quaternion.toArray(), p: obj.position.toArray(),
    });
  });
  window.__pose = { objects, tracks: clip.tracks.length, duration: clip.duration, unbound };
  window.__poseReady = true;
}

main().catch((err) => { window.__poseError = String((err && err.message) || err); });

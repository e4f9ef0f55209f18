// The fapstream live viewer: the bank's face from /bank.glb, animated by the frames /ws sends.
//
// Each `frame` message replaces the one before it; the drawing loop applies only the newest, so a viewer
// that falls behind (a busy tab, a slow GPU) jumps to the present instead of playing a backlog.
//
// An avatar bank (the hello has `avatar`): /bank.glb is the user's own file, shown whole; the frames drive its
// own morph targets (each a mix of the bank's entry weights, as the hello says) and turn its head and eye
// nodes. The file's world is turned into the rig's axes (the face looks +z), so the camera frames it as any face.
//
// URL parameters: token=SECRET (passed on to /bank.glb and /ws), bg=RRGGBB (background, default 292b30),
// w=&h= (a fixed canvas size in pixels, pixel ratio 1; default: fill the window), overlay=0 (no panel),
// aa=0 (no antialiasing: hard edges like fapstream's renderer at msaa 0, and cheaper on software GL),
// weights=arkit (passed on to /ws: frames carry ARKit-52 weights too, the newest in window.fapstream.arkit).
//
// For tests and scripts: window.fapstream = { frame, ready, setCamera(pose, yfov, aspect, near, far), ... }
// (see `api` below).

import * as THREE from "three";
import * as audio from "./audio.js";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const query = new URLSearchParams(window.location.search);
const token = query.get("token");

const api = {
  frame: -1, // the frame number last drawn (frame.frame), -1 before the first
  sourceFrame: -1, // that frame's source_frame (the sender's number)
  arkit: null, // the newest frame's ARKit weights and angles (with ?weights=arkit), else null
  morphs, // () => { glTF mesh index: { names, influences } } of an avatar's driven meshes, by target ({} for a bank)
  ready: false, // the .glb is in the scene and the server's hello has arrived
  error: null, // why the page cannot show the face, if it cannot
  received: 0, // frame messages received
  setCamera, // (pose16RowMajor, yfov, aspect, near, far): an exact OpenGL camera; turns orbiting off
  audio: audio.state, // { clips: decoded sound clips, playing, blocked: waiting for a click to make sound }
};
window.fapstream = api;

// -- URLs ---------------------------------------------------------------------------------------------
// Relative to the page, so the viewer also works under a proxy's path prefix.
function serverUrl(path, protocol) {
  const url = new URL(path, window.location.href);
  if (token !== null) url.searchParams.set("token", token);
  if (protocol) url.protocol = protocol;
  return url.href;
}

// -- renderer, scene, camera, lights ------------------------------------------------------------------
const canvas = document.getElementById("view");
const fixedSize = query.has("w") && query.has("h")
  ? [Math.max(1, parseInt(query.get("w"), 10) || 1), Math.max(1, parseInt(query.get("h"), 10) || 1)] : null;

// preserveDrawingBuffer: the canvas keeps its last picture, so toDataURL() (tests, screenshots) reads what
// was drawn, at any time, not a cleared buffer after compositing.
const renderer = new THREE.WebGLRenderer({ canvas, antialias: query.get("aa") !== "0", preserveDrawingBuffer: true });
renderer.outputColorSpace = THREE.SRGBColorSpace; // the file's colours are linear; the screen is sRGB
// A fixed size is exact pixels (a test compares them with fapstream's own renderer); filling the window
// uses the display's pixel ratio, for sharp edges.
renderer.setPixelRatio(fixedSize ? 1 : window.devicePixelRatio);

const scene = new THREE.Scene();
const bg = /^[0-9a-fA-F]{6}$/.test(query.get("bg") || "") ? query.get("bg") : "292b30";
scene.background = new THREE.Color(`#${bg}`); // a CSS hex colour is sRGB: the pixels get exactly it

const camera = new THREE.PerspectiveCamera(25, 4 / 3, 0.1, 1000); // 25 degrees, as fapstream's renderer
scene.add(camera); // the lights are the camera's children: the face stays lit from wherever it is seen

// Three-point lighting like fapstream's renderer (render/lights.py, camera axes: x right, y up, z toward
// the viewer): a warm key high on the left, a cool fill low on the right, a rim from behind, and a soft
// hemisphere light so no side of the face goes black when orbiting.
function cameraLight(color, intensity, x, y, z) {
  const light = new THREE.DirectionalLight(color, intensity);
  light.position.set(x, y, z); // a directional light shines from its position toward its target
  light.target.position.set(0, 0, 0);
  camera.add(light, light.target);
  return light;
}
cameraLight(0xfff5e6, 3.2, -0.80, 0.60, 0.62); // key
cameraLight(0xe0edff, 0.9, 0.75, -0.05, 0.66); // fill
cameraLight(0xffffff, 1.6, 0.45, 0.70, -0.75); // rim
scene.add(new THREE.HemisphereLight(0xf2f0ff, 0x3a3028, 0.6)); // ambient: sky above, warm floor below

const controls = new OrbitControls(camera, canvas);
controls.enableDamping = true;
let needsRender = true;
controls.addEventListener("change", () => { needsRender = true; });
let framing = null; // [head points, box of everything] once the face is loaded (framedPoints)
let userMoved = false; // the user has orbited or zoomed: a resize keeps their view
controls.addEventListener("start", () => { userMoved = true; });
let cameraFixed = false; // setCamera() was called: the camera is the caller's, resizing leaves it alone

function resize() {
  const [w, h] = fixedSize || [window.innerWidth, window.innerHeight];
  renderer.setSize(w, h); // also sets the canvas's CSS size
  if (!cameraFixed) {
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
    if (framing && !userMoved) frameCamera(); // a new aspect: fit the face again
  }
  needsRender = true;
}
if (!fixedSize) window.addEventListener("resize", resize);
resize();

// Frame the vertices that follow the head fully (skin weight 1 on the head and eye joints), as fapstream's
// renderer frames the head and not the neck and shoulders, over every part: the file has one primitive,
// with its own vertices, per face part, and the skull's top may be another part's (the built-in head's
// hair). Rest positions, straight from the attributes: Box3.setFromObject would morph and skin every vertex
// through every target. Returns [head points (flat x, y, z), box of everything].
function framedPoints(meshes) {
  const head = [];
  const all = new THREE.Box3();
  const p = new THREE.Vector3();
  for (const mesh of meshes) {
    const { position, skinIndex, skinWeight } = mesh.geometry.attributes;
    const headJoints = new Set();
    if (mesh.isSkinnedMesh && skinIndex && skinWeight) {
      mesh.skeleton.bones.forEach((bone, j) => {
        const name = boneNames.get(bone) || "";
        if (name === "head" || name.startsWith("eye_")) headJoints.add(j);
      });
    }
    for (let v = 0; v < position.count; v++) {
      p.fromBufferAttribute(position, v).applyMatrix4(mesh.matrixWorld);
      all.expandByPoint(p);
      let w = 0;
      for (let c = 0; c < 4 && headJoints.size; c++) {
        if (headJoints.has(skinIndex.getComponent(v, c))) w += skinWeight.getComponent(v, c);
      }
      if (w > 0.999) head.push(p.x, p.y, p.z);
    }
  }
  if (head.length < 30) { // no head joints: frame everything
    head.length = 0;
    for (const mesh of meshes) {
      const { position } = mesh.geometry.attributes;
      for (let v = 0; v < position.count; v++) {
        p.fromBufferAttribute(position, v).applyMatrix4(mesh.matrixWorld);
        head.push(p.x, p.y, p.z);
      }
    }
  }
  return [head, all];
}

// GLTFLoader makes one three.js mesh per glTF primitive (one per face part: skin, lips, eyes ...), and
// three.js builds a morph-target texture per geometry: the parts share one vertex set and all its targets,
// so that would be a dozen copies of one big texture (GPU memory, upload time). One geometry with a group
// (and a material) per part draws the same with one texture.
const sameArrays = (a, b) => a === b || (!!a && !!b && a.length === b.length && a.every((x, i) => x === b[i]));

function mergeParts(parts) {
  const first = parts[0];
  const shared = parts.every((m) => m.isSkinnedMesh && m.geometry.index && m.parent === first.parent
    && m.skeleton === first.skeleton && m.geometry.attributes.position === first.geometry.attributes.position
    && sameArrays(m.geometry.morphAttributes.position, first.geometry.morphAttributes.position));
  if (parts.length < 2 || !shared) return parts;
  const geometry = new THREE.BufferGeometry();
  for (const [name, attribute] of Object.entries(first.geometry.attributes)) geometry.setAttribute(name, attribute);
  geometry.morphAttributes = first.geometry.morphAttributes;
  geometry.morphTargetsRelative = first.geometry.morphTargetsRelative;
  const count = parts.reduce((n, m) => n + m.geometry.index.count, 0);
  const index = new (geometry.attributes.position.count > 65535 ? Uint32Array : Uint16Array)(count);
  let start = 0;
  parts.forEach((m, i) => {
    index.set(m.geometry.index.array.subarray(0, m.geometry.index.count), start);
    geometry.addGroup(start, m.geometry.index.count, i);
    start += m.geometry.index.count;
  });
  geometry.setIndex(new THREE.BufferAttribute(index, 1));
  const mesh = new THREE.SkinnedMesh(geometry, parts.map((m) => m.material));
  mesh.name = first.parent.name;
  mesh.morphTargetDictionary = first.morphTargetDictionary;
  mesh.morphTargetInfluences = first.morphTargetInfluences.slice();
  mesh.bind(first.skeleton, first.bindMatrix);
  const parent = first.parent;
  for (const m of parts) parent.remove(m); // never drawn, so nothing on the GPU to dispose of
  parent.add(mesh);
  return [mesh];
}

// Put the camera in front of the face (+z) at the centre of the framed points' box, at the nearest distance
// where every point fits the view with MARGIN room: fapstream's own framing (render/camera.py fit_distance,
// render/settings.py CameraSettings.margin), so the page frames the face as the player does at this aspect.
const MARGIN = 1.12;

function frameCamera() {
  const [points, everything] = framing;
  const box = new THREE.Box3();
  const p = new THREE.Vector3();
  for (let i = 0; i < points.length; i += 3) box.expandByPoint(p.set(points[i], points[i + 1], points[i + 2]));
  const centre = box.getCenter(new THREE.Vector3());
  const tanY = Math.tan(THREE.MathUtils.degToRad(camera.fov) / 2) / MARGIN;
  const tanX = tanY * camera.aspect;
  let distance = 1e-6;
  for (let i = 0; i < points.length; i += 3) {
    const need = Math.max(Math.abs(points[i] - centre.x) / tanX, Math.abs(points[i + 1] - centre.y) / tanY)
      + (points[i + 2] - centre.z);
    if (need > distance) distance = need;
  }
  const radius = everything.getBoundingSphere(new THREE.Sphere()).radius;
  camera.position.set(centre.x, centre.y, centre.z + distance);
  camera.near = Math.max(distance * 0.01, distance - 3 * radius);
  camera.far = distance + 3 * radius;
  camera.updateProjectionMatrix();
  controls.target.copy(centre);
  controls.minDistance = distance * 0.2;
  controls.maxDistance = distance * 5;
  controls.update();
  needsRender = true;
}

// An exact camera from Python: camera-to-world pose (16 numbers, row-major like numpy; the camera looks
// down its -z), vertical fov in radians, aspect, clip planes. No orbiting after this, so nothing moves it.
function setCamera(pose, yfov, aspect, near, far) {
  cameraFixed = true;
  controls.enabled = false;
  camera.fov = THREE.MathUtils.radToDeg(yfov);
  camera.aspect = aspect;
  camera.near = near;
  camera.far = far;
  camera.updateProjectionMatrix();
  camera.matrixAutoUpdate = false; // keep the matrix as given, not rebuilt from position/quaternion
  camera.matrix.set(...pose); // Matrix4.set takes row-major arguments
  camera.matrix.decompose(camera.position, camera.quaternion, camera.scale); // for anything that reads them
  camera.matrixWorldNeedsUpdate = true; // the camera is the scene's child: its world matrix is this matrix
  camera.updateMatrixWorld(true);
  needsRender = true;
}

// -- the face -----------------------------------------------------------------------------------------
const morphMeshes = []; // every mesh with morph targets (one once mergeParts has merged the parts)
const bones = new Map(); // joint name (as the file spells it) -> { bone, rest quaternion, rest position }
const boneNames = new Map(); // Bone -> the file's node name
const avatarMeshes = []; // an avatar's: { mesh, index: its glTF mesh, mix: per target [[entry, weight], ...] }
const avatarNodes = new Map(); // an avatar's: glTF node index (text) -> { node, rest quaternion, rest position }
let loaded = null; // the parsed .glb, put in the scene once the hello says what it is
let shown = false; // it is in the scene

async function loadFace() {
  // fetched here, not by GLTFLoader, so a refusal's one line (a vanished avatar file) reaches the page
  const response = await fetch(serverUrl("bank.glb"));
  if (!response.ok) {
    const text = (await response.text()).trim().replace(/^fapstream: /, "");
    throw new Error(`${text || response.statusText} (HTTP ${response.status})`);
  }
  loaded = await new GLTFLoader().parseAsync(await response.arrayBuffer(), "");
  checkReady();
}

// The bank's own .glb (write_gltf): one skinned face, its parts merged, its joints by name.
function setupBank(gltf) {
  const nodes = gltf.parser.json.nodes || [];
  let parts = [];
  gltf.scene.traverse((obj) => {
    if (obj.isMesh && obj.morphTargetInfluences) parts.push(obj);
    if (obj.isBone) {
      // GLTFLoader renames nodes (PropertyBinding.sanitizeNodeName drops [ ] . : / and turns spaces into _,
      // and a repeated name gets _1, _2 ...), so find each bone's glTF node and use the file's own name,
      // the one hello.joints and frame.joints use.
      const assoc = gltf.parser.associations.get(obj);
      const node = assoc && assoc.nodes !== undefined ? nodes[assoc.nodes] : null;
      const name = node && node.name ? node.name : obj.name;
      boneNames.set(obj, name);
      bones.set(name, { bone: obj, quaternion: obj.quaternion.clone(), position: obj.position.clone() });
    }
  });
  parts = mergeParts(parts);
  for (const mesh of parts) {
    mesh.frustumCulled = false; // bounds are the rest pose's; a turned or morphed face may leave them
    morphMeshes.push(mesh);
  }
  scene.add(gltf.scene);
  gltf.scene.updateMatrixWorld(true);
  framing = framedPoints(parts);
}

// A user's avatar file: every mesh of it shown; the meshes hello.avatar.meshes names (by glTF mesh index) get
// their targets' weights, the nodes hello.avatar.nodes names (by glTF node index) their rotations. Framed on the
// hello's points (the server's: what follows the head, as fapstream's renderer frames it; a skinned file's
// vertices are not where its attributes say until skinned).
function setupAvatar(gltf, avatar) {
  const root = new THREE.Group(); // the file's world in the rig's axes
  root.matrixAutoUpdate = false;
  root.matrix.set(...avatar.to_rig); // row-major, as Matrix4.set takes it
  root.add(gltf.scene);
  const wanted = new Set(avatar.nodes.map(String));
  gltf.scene.traverse((obj) => {
    const assoc = gltf.parser.associations.get(obj) || {};
    const mix = assoc.meshes !== undefined ? avatar.meshes[String(assoc.meshes)] : undefined;
    if (obj.isMesh && obj.morphTargetInfluences && mix) {
      obj.frustumCulled = false;
      avatarMeshes.push({ mesh: obj, index: String(assoc.meshes), mix });
    }
    const k = assoc.nodes !== undefined ? String(assoc.nodes) : null;
    if (k !== null && wanted.has(k) && !avatarNodes.has(k)) {
      avatarNodes.set(k, { node: obj, quaternion: obj.quaternion.clone(), position: obj.position.clone() });
    }
  });
  scene.add(root);
  root.updateMatrixWorld(true);
  const everything = new THREE.Box3().setFromObject(root);
  const points = avatar.frame.flat();
  const p = new THREE.Vector3();
  for (let i = 0; i < points.length; i += 3) everything.expandByPoint(p.set(points[i], points[i + 1], points[i + 2]));
  framing = [points, everything];
  const missing = Object.keys(avatar.meshes).filter((m) => !avatarMeshes.some((e) => e.index === m));
  const lost = [...wanted].filter((k) => !avatarNodes.has(k));
  if (missing.length || lost.length) {
    showMessage(`bank.glb lacks mesh(es) [${missing.join(", ")}] or node(s) [${lost.join(", ")}] the server drives: `
      + "reload the page");
  }
}

function morphs() {
  const out = {};
  for (const { mesh, index } of avatarMeshes) {
    if (out[index]) continue; // a mesh's primitives share its targets and weights
    const names = [];
    for (const [name, t] of Object.entries(mesh.morphTargetDictionary || {})) names[t] = name;
    out[index] = { names, influences: mesh.morphTargetInfluences.slice() };
  }
  return out;
}

// -- the stream ---------------------------------------------------------------------------------------
let hello = null;
let latest = null; // the newest frame message; the loop applies it once
let applied = null;
let playing = true;
const arrivals = []; // performance.now() of the frames of the last second, for the fps figure
let firstArrival = null; // of this connection

function checkReady() {
  if (!loaded || !hello) return;
  if (!shown) { // the first hello says how to show the file (a reconnect's hello finds it shown)
    if (hello.avatar) setupAvatar(loaded, hello.avatar);
    else setupBank(loaded);
    shown = true;
    if (!cameraFixed) frameCamera(); // setCamera() may come first
  }
  if (!hello.avatar) {
    const n = morphMeshes.length ? morphMeshes[0].morphTargetInfluences.length : 0;
    if (n !== hello.targets.length) {
      showMessage(`the server animates ${hello.targets.length} morph targets, bank.glb has ${n}: reload the page`);
    }
    const missing = hello.joints.filter((name) => !bones.has(name));
    if (missing.length) showMessage(`bank.glb has no joint ${missing.join(", ")}`);
  }
  api.ready = true;
  needsRender = true;
}

function applyAvatar(msg) {
  const row = msg.weights[0] || []; // an avatar's solve is whole-face: one row
  for (const { mesh, mix } of avatarMeshes) {
    const influences = mesh.morphTargetInfluences;
    for (let t = 0; t < mix.length && t < influences.length; t++) {
      let w = 0;
      for (const [k, c] of mix[t]) w += c * (row[k] || 0);
      influences[t] = w;
    }
  }
  const rotations = msg.nodes || {};
  const translations = msg.node_translations || {};
  for (const [k, n] of avatarNodes) { // a node the message leaves out is at rest
    const q = rotations[k];
    if (q) n.node.quaternion.set(q[0], q[1], q[2], q[3]);
    else n.node.quaternion.copy(n.quaternion);
    const t = translations[k];
    if (t) n.node.position.set(t[0], t[1], t[2]);
    else n.node.position.copy(n.position);
  }
}

function applyFrame(msg) {
  api.arkit = msg.arkit || null;
  if (hello.avatar) { applyAvatar(msg); return; }
  const { targets } = hello;
  for (let i = 0; i < targets.length; i++) {
    const [k, r] = targets[i];
    const row = msg.weights[r >= 0 ? r : 0]; // r = -1: a whole-entry target, driven by the first row
    const w = row && row[k] !== undefined ? row[k] : 0;
    for (const mesh of morphMeshes) {
      if (i < mesh.morphTargetInfluences.length) mesh.morphTargetInfluences[i] = w;
    }
  }
  const joints = msg.joints || {};
  const translations = msg.translations || {};
  for (const [name, b] of bones) {
    // a joint the message leaves out is at rest (the root always; the eyes' offsets when they do not thrust)
    const q = joints[name];
    if (q) b.bone.quaternion.set(q[0], q[1], q[2], q[3]);
    else b.bone.quaternion.copy(b.quaternion);
    const t = translations[name];
    if (t) b.bone.position.set(t[0], t[1], t[2]);
    else b.bone.position.copy(b.position);
  }
}

let retryDelay = 500; // ms; doubles on each failed attempt, back to this once a server says hello
function connect() {
  setState("connecting", "connecting");
  const url = new URL(serverUrl("ws", window.location.protocol === "https:" ? "wss:" : "ws:"));
  if (query.get("weights")) url.searchParams.set("weights", query.get("weights"));
  const ws = new WebSocket(url.href);
  ws.binaryType = "arraybuffer";
  ws.onmessage = (event) => {
    if (typeof event.data !== "string") { // the bytes of an announced audio clip
      audio.receive(event.data).catch((err) => showMessage(`could not play the sound: ${err}`));
      return;
    }
    const msg = JSON.parse(event.data);
    if (msg.type === "audio") { audio.announce(msg); return; }
    if (msg.type === "error") { showMessage(msg.message); return; }
    if (msg.type === "hello") {
      hello = msg;
      retryDelay = 500;
      firstArrival = null;
      setState("open", `live · ${msg.bank}`);
      checkReady();
    } else if (msg.type === "frame") {
      latest = msg;
      api.received += 1;
      arrivals.push(performance.now());
      if (firstArrival === null) firstArrival = arrivals[arrivals.length - 1];
    }
  };
  ws.onclose = (event) => {
    const wait = retryDelay;
    retryDelay = Math.min(retryDelay * 2, 10000);
    // a refused upgrade (wrong token, too many viewers) and a vanished server both close with 1006 here
    const code = event.code === 1006 ? "" : ` (${event.code})`;
    setState("closed", `disconnected${code} · retry in ${(wait / 1000).toFixed(1)} s`);
    setTimeout(connect, wait);
  };
}

// -- overlay ------------------------------------------------------------------------------------------
const overlay = document.getElementById("overlay");
if (query.get("overlay") === "0") overlay.classList.add("hidden");
const $ = (id) => document.getElementById(id);
const playButton = $("play");

function setState(kind, text) {
  const el = $("state");
  el.className = `state ${kind}`;
  el.textContent = text;
}

function showMessage(text) {
  $("message").textContent = text;
  console.warn(`fapstream: ${text}`);
}

function togglePlay() {
  playing = !playing;
  playButton.textContent = playing ? "pause" : "play";
  playButton.title = playing ? "pause: stop applying new frames (space)" : "play: show the live frames again (space)";
}
playButton.addEventListener("click", togglePlay);
window.addEventListener("pointerdown", audio.unlock); // browsers allow sound only after a gesture
window.addEventListener("keydown", (e) => {
  if (e.code === "Space" && e.target === document.body) { e.preventDefault(); togglePlay(); }
});

// The panel is text: a few updates a second are enough and cost nothing next to the drawing.
function updateOverlay() {
  const now = performance.now();
  while (arrivals.length && arrivals[0] < now - 1000) arrivals.shift();
  // frames per second over the last second (or since the first frame): a count over a fixed window, as
  // messages that queue up while the page draws are handed over in bursts, not at their real spacing
  const span = firstArrival === null ? 0 : Math.min(1000, now - firstArrival);
  $("fps").textContent = span >= 250 ? (arrivals.length / (span / 1000)).toFixed(1) : "–";
  $("frame").textContent = api.frame >= 0 ? String(api.frame) : "–";
  $("latency").textContent = latest && latest.latency_ms !== undefined ? `${latest.latency_ms.toFixed(1)} ms` : "–";
  $("sound").textContent = audio.state.blocked ? "click to hear" : audio.state.playing ? "playing" : "–";
}
setInterval(updateOverlay, 250);

// -- the loop -----------------------------------------------------------------------------------------
// Draw only when something changed (a new frame, the camera, the size): an idle viewer costs nothing.
function tick() {
  requestAnimationFrame(tick);
  let drawn = api.frame;
  let drawnSource = api.sourceFrame;
  if (api.ready && playing && latest !== null && latest !== applied) {
    applyFrame(latest);
    audio.atFrame(latest, playing);
    applied = latest;
    drawn = latest.frame;
    drawnSource = latest.source_frame;
    needsRender = true;
  }
  if (controls.enabled) controls.update(); // damping keeps the camera gliding for a moment after a drag
  if (needsRender) {
    renderer.render(scene, camera);
    needsRender = false;
    api.frame = drawn; // only now is the frame on the canvas
    api.sourceFrame = drawnSource;
  }
}

loadFace().catch((err) => {
  api.error = `could not load bank.glb: ${(err && err.message) || err}`;
  showMessage(api.error);
});
connect();
requestAnimationFrame(tick);

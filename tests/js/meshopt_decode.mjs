// Decode a meshopt-compressed .glb (EXT_meshopt_compression) into a plain .glb with three.js's MeshoptDecoder:
// every buffer view decoded (filters applied) into one buffer, the extension dropped from the lists, the rest as
// it was (KHR_mesh_quantization stays). The tests validate and rebuild the result: what a decoder hands a viewer.
//   node tests/js/meshopt_decode.mjs IN.glb OUT.glb
import fs from "fs";
import { MeshoptDecoder } from "../../node_modules/three/examples/jsm/libs/meshopt_decoder.module.js";

const EXT = "EXT_meshopt_compression";
const [src, dst] = process.argv.slice(2);
const data = fs.readFileSync(src);
const jsonLength = data.readUInt32LE(12);
const doc = JSON.parse(data.subarray(20, 20 + jsonLength).toString("utf8"));
const bin = data.subarray(28 + jsonLength, 28 + jsonLength + data.readUInt32LE(20 + jsonLength));
await MeshoptDecoder.ready;

const pieces = [];
let size = 0;
for (const view of doc.bufferViews) {
  const ext = view.extensions && view.extensions[EXT];
  let bytes;
  if (ext) {
    const start = ext.byteOffset || 0;
    bytes = new Uint8Array(ext.count * ext.byteStride);
    MeshoptDecoder.decodeGltfBuffer(bytes, ext.count, ext.byteStride, bin.subarray(start, start + ext.byteLength),
      ext.mode, ext.filter);
    delete view.extensions[EXT];
    if (Object.keys(view.extensions).length === 0) delete view.extensions;
  } else {
    if (doc.buffers[view.buffer].extensions && doc.buffers[view.buffer].extensions[EXT]) {
      throw new Error(`buffer view reads the fallback buffer ${view.buffer}, which holds no data`);
    }
    bytes = bin.subarray(view.byteOffset || 0, (view.byteOffset || 0) + view.byteLength);
  }
  const pad = (4 - (size % 4)) % 4;
  pieces.push(Buffer.alloc(pad), Buffer.from(bytes));
  size += pad;
  Object.assign(view, { buffer: 0, byteOffset: size, byteLength: bytes.length });
  size += bytes.length;
}
doc.buffers = [{ byteLength: size }];
for (const list of ["extensionsUsed", "extensionsRequired"]) {
  if (doc[list]) doc[list] = doc[list].filter((e) => e !== EXT);
}

let json = Buffer.from(JSON.stringify(doc), "utf8");
json = Buffer.concat([json, Buffer.alloc((4 - (json.length % 4)) % 4, 0x20)]);
let body = Buffer.concat(pieces);
body = Buffer.concat([body, Buffer.alloc((4 - (body.length % 4)) % 4)]);
const header = Buffer.alloc(12);
header.write("glTF", 0);
header.writeUInt32LE(2, 4);
header.writeUInt32LE(12 + 8 + json.length + 8 + body.length, 8);
const chunk = (length, kind) => {
  const b = Buffer.alloc(8);
  b.writeUInt32LE(length, 0);
  b.write(kind, 4, "latin1");
  return b;
};
fs.writeFileSync(dst, Buffer.concat([header, chunk(json.length, "JSON"), json, chunk(body.length, "BIN\0"), body]));

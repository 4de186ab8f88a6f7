// A small binary-glTF (GLB 2.0) reader for the browser tests: header, JSON chunk, BIN chunk,
// buffer views and accessors. No dependencies. Only what printmesh writes needs to be read
// (float VEC3 positions, unsigned integer SCALAR indices, triangles), but the reader checks the
// container properly and refuses anything it does not understand rather than guessing.

const MAGIC = 0x46546c67; // "glTF"
const CHUNK_JSON = 0x4e4f534a; // "JSON"
const CHUNK_BIN = 0x004e4942; // "BIN\0"

const COMPONENTS = {
  5120: { size: 1, array: Int8Array },
  5121: { size: 1, array: Uint8Array },
  5122: { size: 2, array: Int16Array },
  5123: { size: 2, array: Uint16Array },
  5125: { size: 4, array: Uint32Array },
  5126: { size: 4, array: Float32Array },
};
const TYPE_WIDTH = { SCALAR: 1, VEC2: 2, VEC3: 3, VEC4: 4, MAT2: 4, MAT3: 9, MAT4: 16 };

export class GlbError extends Error {
  constructor(message) {
    super(message);
    this.name = 'GlbError';
  }
}

/** Splits a GLB into { json (parsed), bin (Uint8Array | null) }. */
export function parseGlbContainer(bytes) {
  const u8 = bytes instanceof Uint8Array ? bytes : new Uint8Array(bytes);
  if (u8.byteLength < 20) throw new GlbError(`GLB too short: ${u8.byteLength} bytes`);
  const dv = new DataView(u8.buffer, u8.byteOffset, u8.byteLength);
  const magic = dv.getUint32(0, true);
  if (magic !== MAGIC) throw new GlbError(`not a GLB: magic 0x${magic.toString(16)}`);
  const version = dv.getUint32(4, true);
  if (version !== 2) throw new GlbError(`GLB version ${version}, expected 2`);
  const length = dv.getUint32(8, true);
  if (length !== u8.byteLength) {
    throw new GlbError(`GLB header says ${length} bytes, the file has ${u8.byteLength}`);
  }
  let offset = 12;
  let json = null;
  let bin = null;
  let chunkIndex = 0;
  while (offset < length) {
    if (offset + 8 > length) throw new GlbError(`truncated chunk header at ${offset}`);
    const chunkLength = dv.getUint32(offset, true);
    const chunkType = dv.getUint32(offset + 4, true);
    const start = offset + 8;
    const end = start + chunkLength;
    if (end > length) throw new GlbError(`chunk ${chunkIndex} runs past the end of the file`);
    if (chunkLength % 4 !== 0) throw new GlbError(`chunk ${chunkIndex} length ${chunkLength} not a multiple of 4`);
    if (chunkIndex === 0) {
      if (chunkType !== CHUNK_JSON) throw new GlbError('the first chunk is not JSON');
      const text = new TextDecoder('utf-8', { fatal: true }).decode(u8.subarray(start, end));
      json = JSON.parse(text); // trailing spaces (padding) are valid JSON whitespace
    } else if (chunkIndex === 1 && chunkType === CHUNK_BIN) {
      bin = u8.subarray(start, end);
    } // other chunks: ignored, as the spec says
    offset = end;
    chunkIndex += 1;
  }
  if (json === null) throw new GlbError('no JSON chunk');
  return { json, bin };
}

/** Reads accessor `index` as a typed array (a copy; de-interleaved when strided). */
export function readAccessor(json, bin, index) {
  const acc = json.accessors?.[index];
  if (!acc) throw new GlbError(`no accessor ${index}`);
  if (acc.sparse) throw new GlbError(`accessor ${index}: sparse accessors are not supported`);
  const comp = COMPONENTS[acc.componentType];
  if (!comp) throw new GlbError(`accessor ${index}: component type ${acc.componentType}`);
  const width = TYPE_WIDTH[acc.type];
  if (!width) throw new GlbError(`accessor ${index}: type ${acc.type}`);
  const out = new comp.array(acc.count * width);
  if (acc.bufferView === undefined) return out; // all zeros, per the spec
  const view = json.bufferViews?.[acc.bufferView];
  if (!view) throw new GlbError(`accessor ${index}: no buffer view ${acc.bufferView}`);
  if (view.buffer !== 0 || !bin) throw new GlbError(`accessor ${index}: data not in the BIN chunk`);
  const elementSize = comp.size * width;
  const stride = view.byteStride ?? elementSize;
  const base = (view.byteOffset ?? 0) + (acc.byteOffset ?? 0);
  const viewEnd = (view.byteOffset ?? 0) + view.byteLength;
  if (acc.count > 0 && base + stride * (acc.count - 1) + elementSize > viewEnd) {
    throw new GlbError(`accessor ${index} runs past its buffer view`);
  }
  if (viewEnd > bin.byteLength) throw new GlbError(`buffer view ${acc.bufferView} runs past the BIN chunk`);
  const dv = new DataView(bin.buffer, bin.byteOffset, bin.byteLength);
  const get = {
    5120: (o) => dv.getInt8(o),
    5121: (o) => dv.getUint8(o),
    5122: (o) => dv.getInt16(o, true),
    5123: (o) => dv.getUint16(o, true),
    5125: (o) => dv.getUint32(o, true),
    5126: (o) => dv.getFloat32(o, true),
  }[acc.componentType];
  for (let i = 0; i < acc.count; i++) {
    const o = base + i * stride;
    for (let c = 0; c < width; c++) out[i * width + c] = get(o + c * comp.size);
  }
  return out;
}

/**
 * The whole file as the tests need it:
 * { json, bin, nodes: [{ name, extras, mesh, primitives: [{ mode, positionsAccessor,
 *   positions (Float32Array xyz...), indicesAccessor, indices (Uint32Array) }] }],
 *   sceneExtras }
 * `nodes` follows the default scene's node order.
 */
export function parseGlb(bytes) {
  const { json, bin } = parseGlbContainer(bytes);
  const cache = new Map();
  const accessor = (i) => {
    if (!cache.has(i)) cache.set(i, readAccessor(json, bin, i));
    return cache.get(i);
  };
  const sceneIndex = json.scene ?? 0;
  const scene = json.scenes?.[sceneIndex];
  const nodeIndices = scene?.nodes ?? [];
  const nodes = nodeIndices.map((ni) => {
    const node = json.nodes[ni];
    const mesh = node.mesh !== undefined ? json.meshes[node.mesh] : null;
    const primitives = (mesh?.primitives ?? []).map((p) => {
      const pa = p.attributes?.POSITION;
      const positions = pa !== undefined ? accessor(pa) : null;
      if (positions && !(positions instanceof Float32Array)) {
        throw new GlbError(`node ${node.name}: POSITION is not float`);
      }
      let indices = null;
      if (p.indices !== undefined) indices = Uint32Array.from(accessor(p.indices));
      return {
        mode: p.mode ?? 4,
        positionsAccessor: pa,
        positions,
        indicesAccessor: p.indices,
        indices,
      };
    });
    return { name: node.name, extras: node.extras, mesh: mesh?.name, primitives };
  });
  return { json, bin, nodes, sceneExtras: scene?.extras };
}

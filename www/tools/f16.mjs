// Converts printmesh weights files (safetensors, F32 tensors) to F16: the page's shipped
// models (www/build.sh runs it: models/NAME.safetensors → www/models/NAME.safetensors, half
// the bytes). Metadata, names and shapes are kept; each value is rounded to the nearest
// binary16, ties to even, as numpy's astype(float16) does (tests/browser/e2e.mjs checks that).
// The loader widens F16 to f32 exactly (src/weights/container.rs).
//
//   node www/tools/f16.mjs OUT_DIR IN.safetensors...
import { readFileSync, writeFileSync, mkdirSync, renameSync } from 'node:fs';
import { basename, join } from 'node:path';

const f32 = new Float32Array(1);
const u32 = new Uint32Array(f32.buffer);

/** IEEE binary32 (as a JS number already rounded to f32) → binary16 bits, nearest-even. */
export function f32ToF16(x) {
  f32[0] = x;
  const b = u32[0];
  const sign = (b >>> 16) & 0x8000;
  const exp = (b >>> 23) & 0xff;
  const man = b & 0x7fffff;
  if (exp === 0xff) return sign | 0x7c00 | (man ? 0x200 | (man >>> 13) : 0);
  const e = exp - 127 + 15;
  if (e >= 31) return sign | 0x7c00;
  if (e <= 0) {
    if (e < -10) return sign;
    const m = man | 0x800000;
    const shift = 14 - e;
    const half = 1 << (shift - 1);
    const rem = m & ((1 << shift) - 1);
    let r = m >>> shift;
    if (rem > half || (rem === half && (r & 1) === 1)) r += 1;
    return sign | r;
  }
  let r = (e << 10) | (man >>> 13);
  const rem = man & 0x1fff;
  if (rem > 0x1000 || (rem === 0x1000 && (r & 1) === 1)) r += 1; // may carry into inf: right
  return sign | r;
}

/** A safetensors file's bytes with every F32 tensor stored as F16 (others kept). */
export function toF16(bytes) {
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const n = Number(view.getBigUint64(0, true));
  const header = JSON.parse(new TextDecoder().decode(bytes.subarray(8, 8 + n)));
  const data = bytes.subarray(8 + n);
  const names = Object.keys(header).filter((k) => k !== '__metadata__');
  // Keep the file's data order.
  names.sort((a, b) => header[a].data_offsets[0] - header[b].data_offsets[0]);
  const out = {};
  if (header.__metadata__) out.__metadata__ = header.__metadata__;
  const chunks = [];
  let offset = 0;
  for (const name of names) {
    const t = header[name];
    const [begin, end] = t.data_offsets;
    let chunk;
    if (t.dtype === 'F32') {
      const count = (end - begin) / 4;
      const src = new DataView(data.buffer, data.byteOffset + begin, end - begin);
      chunk = new Uint8Array(count * 2);
      const dst = new DataView(chunk.buffer);
      for (let i = 0; i < count; i++) dst.setUint16(2 * i, f32ToF16(src.getFloat32(4 * i, true)), true);
    } else {
      chunk = data.subarray(begin, end);
    }
    out[name] = { dtype: t.dtype === 'F32' ? 'F16' : t.dtype, shape: t.shape, data_offsets: [offset, offset + chunk.length] };
    offset += chunk.length;
    chunks.push(chunk);
  }
  let json = JSON.stringify(out);
  while (Buffer.byteLength(json) % 8 !== 0) json += ' ';
  const head = Buffer.from(json);
  const len = Buffer.alloc(8);
  len.writeBigUInt64LE(BigInt(head.length));
  return Buffer.concat([len, head, ...chunks]);
}

if (import.meta.url === `file://${process.argv[1]}`) {
  const [outDir, ...inputs] = process.argv.slice(2);
  if (!outDir || inputs.length === 0) {
    console.error('usage: node www/tools/f16.mjs OUT_DIR IN.safetensors...');
    process.exit(2);
  }
  mkdirSync(outDir, { recursive: true });
  for (const input of inputs) {
    const bytes = readFileSync(input);
    const f16 = toF16(new Uint8Array(bytes.buffer, bytes.byteOffset, bytes.byteLength));
    const target = join(outDir, basename(input));
    writeFileSync(`${target}.tmp`, f16);
    renameSync(`${target}.tmp`, target);
    console.log(`${target}: ${f16.length} bytes (F16; ${bytes.length} bytes F32)`);
  }
}

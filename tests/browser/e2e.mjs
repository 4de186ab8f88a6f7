// End-to-end browser tests of the printmesh page (index.html + www/app.js + the wasm in www/pkg).
//
//   node tests/browser/e2e.mjs            (from the repository root)
//
// Needs www/build.sh's output: www/pkg (the dist build: its size is checked) and www/models
// (the shipped models in f16, which the page fetches and the native references use too).
//
// Environment:
//   PRINTMESH_BIN  the native CLI (default ${CARGO_TARGET_DIR:-target}/debug/printmesh)
//   E2E_OUT        folder for screenshots and downloads (default: a fresh temp dir, printed)
//   E2E_MODES      comma list of "webgpu" and/or "cpu" (default "webgpu,cpu"): the page with
//                  ?backend=webgpu, which must really run on a WebGPU adapter (no adapter is a
//                  failure, not a silent CPU run; the webgpu mode also loads the page once with
//                  no ?backend and checks the automatic choice), and with ?backend=cpu
//   E2E_FULL=1     run the recovery and real-file reconstructions in every mode, not only
//                  in the cpu mode (they also run in the webgpu mode when it proves fast)
//   E2E_TIMEOUT_S  global timeout in seconds (default 1500 = 25 min)
//   E2E_WEBGPU_COMPOSITING=0  the webgpu mode without the compositing flags (see below)
//
// Uses Debian's Chromium (/usr/bin/chromium) through playwright-core; never downloads a
// browser. Exit code 0 only if every check passes. One line per check, then a summary.
//
// The page reconstructs in a Web Worker (www/worker.js). Init scripts do not run in workers,
// so the WebGPU hook (GPU_HOOK) is evaluated in each worker as it appears (page.on('worker'))
// and before every reconstruction the test waits until every live worker has it; compute
// pipelines are counted on the page and in its live workers.

import { chromium } from 'playwright-core';
import validator from 'gltf-validator';
import { execFile } from 'node:child_process';
import { mkdtemp, mkdir, readFile, rm, writeFile, readdir } from 'node:fs/promises';
import { existsSync } from 'node:fs';
import { homedir, tmpdir } from 'node:os';
import { join, resolve, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';
import { randomBytes } from 'node:crypto';
import { gzipSync } from 'node:zlib';
import { startServer } from '../../www/serve.mjs';
import { parseGlb } from './glb.mjs';
import { analyseScreenshot } from './pixels.mjs';

const REPO = resolve(dirname(fileURLToPath(import.meta.url)), '..', '..');
const BIN =
  process.env.PRINTMESH_BIN ||
  join(process.env.CARGO_TARGET_DIR || join(REPO, 'target'), 'debug', 'printmesh');
const MODES = (process.env.E2E_MODES || 'webgpu,cpu')
  .split(',')
  .map((s) => s.trim())
  .filter(Boolean);
const FULL = process.env.E2E_FULL === '1';
// Headless Chromium (156, Debian) runs WebGPU on SwiftShader-Vulkan but composites with
// ANGLE-GL by default, and a WebGPU canvas cannot cross that boundary: the first present tears
// down the page's whole WebGPU instance, so every GPUDevice of the page is lost ("Device was
// destroyed", "A valid external Instance reference no longer exists") — the compute device
// too, not just the viewer's. Reproduced without printmesh: two devices, one presents three
// frames to a canvas, then mapAsync on the other fails. These flags put ANGLE on SwiftShader
// and Chromium's compositor on Vulkan-SwiftShader, where the canvas presents (it shows in
// screenshots) and the devices survive. E2E_WEBGPU_COMPOSITING=0 runs with
// --enable-unsafe-webgpu alone, to see the limitation.
const WEBGPU_COMPOSITING = process.env.E2E_WEBGPU_COMPOSITING !== '0';
const WEBGPU_COMPOSITING_FLAGS = ['--use-angle=swiftshader', '--enable-features=Vulkan', '--use-vulkan=swiftshader'];
const GLOBAL_TIMEOUT_MS = Number(process.env.E2E_TIMEOUT_S || 1500) * 1000;
const STEP_TIMEOUT_MS = 10 * 60 * 1000; // one reconstruction on SwiftShader WebGPU, 2 cores
const STARTUP_TIMEOUT_MS = 3 * 60 * 1000;
// A mode whose heart reconstruction took less than this also runs the recovery and
// real-file reconstructions (otherwise only the cpu mode does, to keep CI time bounded).
const FAST_ENOUGH_S = 90;

// The CLI's two Dice lines ("Dice per part, mesh (...): LV 0.912, RV 0.873, ..." and
// "Dice per part, U-Net segmentation: ...") as { mesh: {part: v}, segmentation: {part: v} }.
function parseCliDice(stdout) {
  const out = {};
  for (const [kind, re] of [['mesh', /Dice per part, mesh[^:]*:(.*)/], ['segmentation', /Dice per part, U-Net[^:]*:(.*)/]]) {
    const m = stdout.match(re);
    if (!m) return null;
    out[kind] = Object.fromEntries(m[1].split(',').map((cell) => cell.trim().split(/\s+/)).filter((c) => c.length === 2 && c[1] !== '-').map(([n, v]) => [n, Number(v)]));
  }
  return out;
}

// Vertex-position tolerance between the page's GLB and the native CLI's GLB of the same input.
// The pipeline is deterministic; the differences come from float arithmetic only: the wasm CPU
// backend (flex, wasm SIMD) vs native flex differ in vectorisation / reduction order, WebGPU
// (SwiftShader) vs native CPU in the order of the convolution sums and in fused multiply-adds.
// Measured on this machine (Chromium 156, SwiftShader): heart phantom 1000, cpu mode max 5.0e-4
// mm / mean 1.7e-4 mm; WebGPU (the wasm engine in a bare page) max 8.5e-4 / mean 3.2e-4 mm;
// the CLI-written heart_1 NIfTI in the cpu mode max 1.9e-3 / mean 5.4e-4 mm; 100 % of vertices
// within 0.05 mm everywhere, index arrays identical. What could legitimately be larger: the
// alignment fits the template to the argmax of the U-Net's probabilities, and a voxel whose two
// top classes are within float noise can flip its label; one flip among the thousands of voxels
// of a chamber moves the fitted transform (and so every vertex) by far less than 0.1 mm. The
// bounds leave room for a few such flips (max 0.5 mm ≈ a quarter voxel, mean 0.01 mm, 99 %
// within 0.05 mm) and still fail on any real error: a wrong affine, axis order or spacing, a
// different model, a skipped or broken stage all move vertices by millimetres.
const TOL_MAX_MM = 0.5;
const TOL_MEAN_MM = 0.01;
const TOL_FRACTION_WITHIN_005 = 0.99;

// The page fetches its shipped models (the wasm embeds none): www/models/NAME.safetensors,
// f16 copies of models/NAME.safetensors made by www/build.sh (www/tools/f16.mjs). The native
// CLI embeds the f32 originals; every native reference here is reconstructed with the page's
// f16 files instead (--weights, and --localiser for the heart and the hippocampus, as their
// shipped models have), so the comparisons below measure the page against native on the same weights, not
// the f16 rounding (which moves vertices by up to 0.02 mm on the heart phantom, 0.12 mm on
// the lungs: www/README.md).
const SHIPPED_MODELS = ['heart', 'heart_localiser', 'hippocampus', 'hippocampus_localiser', 'lungs'];
const modelPath = (name) => join(REPO, 'www', 'models', `${name}.safetensors`);
const PAGE_MODELS = {
  heart: ['--weights', modelPath('heart'), '--localiser', modelPath('heart_localiser')],
  hippocampus: ['--weights', modelPath('hippocampus'), '--localiser', modelPath('hippocampus_localiser')],
};
// The two-series DICOM folder (the series picker): these files of patient27 get their own
// Series Instance UID, the others have none.
const SCOUT_FILES = ['IMG00081.dcm', 'IMG00082.dcm', 'IMG00083.dcm'];
const SCOUT_UID = '1.2.826.0.1.3680043.10.99';
/**
 * `bytes` (an Implicit VR Little Endian DICOM file, as patient27's are) with a Series Instance
 * UID (0020,000E) inserted before Image Position (Patient) (0020,0032), keeping tag order.
 */
function withSeriesUid(bytes, uid) {
  const at = bytes.indexOf(Buffer.from([0x20, 0, 0x32, 0]), 132);
  if (at < 0) throw new Error('no Image Position (Patient) element');
  const value = Buffer.from(uid.length % 2 ? `${uid}\0` : uid, 'latin1');
  const head = Buffer.alloc(8);
  head.writeUInt16LE(0x0020, 0);
  head.writeUInt16LE(0x000e, 2);
  head.writeUInt32LE(value.length, 4);
  return Buffer.concat([bytes.subarray(0, at), head, value, bytes.subarray(at)]);
}
// The page's wasm, gzip -9 (issue 14.6: a small download).
const MAX_WASM_GZIP_BYTES = 5_000_000;
// Independent of www/tools/f16.mjs: numpy's float16 rounding of the f32 originals, compared
// bit for bit with the page's files (and the metadata, names and shapes kept).
const F16_PY = `
import sys, json, struct
import numpy as np
def read(path):
    raw = open(path, 'rb').read()
    n = struct.unpack('<Q', raw[:8])[0]
    head = json.loads(raw[8:8 + n])
    data = raw[8 + n:]
    out = {}
    for k, t in head.items():
        if k == '__metadata__':
            continue
        b, e = t['data_offsets']
        dt = {'F32': np.float32, 'F16': np.float16}[t['dtype']]
        out[k] = (t['dtype'], t['shape'], np.frombuffer(data[b:e], dtype=np.dtype(dt).newbyteorder('<')))
    return head.get('__metadata__'), out
report = []
for name in sys.argv[2:]:
    m32, t32 = read(f'{sys.argv[1]}/models/{name}.safetensors')
    m16, t16 = read(f'{sys.argv[1]}/www/models/{name}.safetensors')
    bad = [k for k in t32 if k not in t16 or t16[k][0] != 'F16' or t16[k][1] != t32[k][1]
           or not np.array_equal(t32[k][2].astype(np.float16).view(np.uint16), t16[k][2].view(np.uint16))]
    report.append({'name': name, 'tensors': len(t32), 'values': int(sum(t[2].size for t in t32.values())),
                   'bad': bad[:3] + ([] if set(t16) == set(t32) else ['names differ']), 'metadata': m16 == m32})
print(json.dumps(report))
`;

async function bundleChecks() {
  const wasmPath = join(REPO, 'www', 'pkg', 'printmesh_bg.wasm');
  const wasm = await readFile(wasmPath);
  const gz = gzipSync(wasm, { level: 9 }).length;
  check('setup', `the page's wasm is at most ${(MAX_WASM_GZIP_BYTES / 1e6).toFixed(1)} MB gzip -9`, gz <= MAX_WASM_GZIP_BYTES, `www/pkg/printmesh_bg.wasm: ${(wasm.length / 1e6).toFixed(2)} MB raw, ${(gz / 1e6).toFixed(2)} MB gzip -9`);
  // No model inside: the first 256 bytes of each original's tensor data are nowhere in it.
  const embedded = [];
  for (const name of SHIPPED_MODELS) {
    const f = await readFile(join(REPO, 'models', `${name}.safetensors`));
    const data = 8 + Number(f.readBigUInt64LE(0));
    if (wasm.indexOf(f.subarray(data, data + 256)) >= 0) embedded.push(name);
  }
  check('setup', 'the wasm embeds no shipped model', embedded.length === 0, embedded.length ? `embedded: ${embedded.join(', ')}` : `none of ${SHIPPED_MODELS.join(', ')}`);
  const missing = SHIPPED_MODELS.filter((n) => !existsSync(modelPath(n)));
  if (!check('setup', 'www/models/*.safetensors present (www/build.sh makes them)', missing.length === 0, missing.length ? `missing: ${missing.join(', ')}` : SHIPPED_MODELS.join(', '))) return false;
  const py = await run('python3', ['-c', F16_PY, REPO, ...SHIPPED_MODELS]);
  let rep = null;
  try {
    rep = py.code === 0 ? JSON.parse(py.stdout) : null;
  } catch {
    rep = null;
  }
  const ok = rep && rep.length === SHIPPED_MODELS.length && rep.every((r) => r.bad.length === 0 && r.metadata && r.tensors > 0);
  check('setup', 'www/models = numpy float16 of models/*.safetensors (every value bit for bit, names, shapes, metadata)', ok, rep ? rep.map((r) => `${r.name}: ${r.values} values in ${r.tensors} tensors${r.bad.length ? `, differ: ${r.bad.join(', ')}` : ''}${r.metadata ? '' : ', metadata differs'}`).join('; ') : py.stderr.trim().split('\n').pop());
  return true;
}

// The region section: a box drawn on the slice views of the heart phantom stored LPS (as
// DICOM-derived files are: voxel axes i → left, j → posterior, k → superior). The slice views
// follow the voxel axes (www/API.md): axis 0 shows columns j and rows k, axis 1 columns i and
// rows k, axis 2 columns i and rows j, the row axis pointing up (image row 0 = its last voxel).
// Two drags, from voxel centre to voxel centre (inclusive ranges): on the axial view (axis 2)
// i 8..85 × j 8..85, then on the sagittal view (axis 0) j 10..88 × k 14..76, which replaces j
// and sets k (the whole scan until then). So the region is i 8..85, j 10..88, k 14..76.
const PLANE_AXES = [[1, 2], [0, 2], [0, 1]]; // [columns axis, rows axis] of the slices along each axis
const REGION_DRAGS = [
  { axis: 2, cols: [8, 85], rows: [8, 85] },
  { axis: 0, cols: [10, 88], rows: [14, 76] },
];
const REGION_VOXELS = { lo: [8, 10, 14], hi: [85, 88, 76] };
// nibabel (independent of printmesh's reader): stores the phantom LPS, and prints the file's
// axis codes, shape, spacing, the region's world box (the 8 corner voxel centres through the
// file's affine, their bounding box, one decimal: the text the page must write into #roi) and
// the middle axial slice's voxels (to check the slice view shows the scan the right way round).
const REGION_PY = `
import sys, json, itertools
import nibabel as nib, numpy as np
src, dst, lo, hi = sys.argv[1], sys.argv[2], json.loads(sys.argv[3]), json.loads(sys.argv[4])
img = nib.load(src)
o = nib.orientations
nib.save(img.as_reoriented(o.ornt_transform(o.io_orientation(img.affine), o.axcodes2ornt(('L', 'P', 'S')))), dst)
f = nib.load(dst)
corners = np.array([[x, y, z, 1.0] for x, y, z in itertools.product(*zip(lo, hi))])
w = (f.affine @ corners.T).T[:, :3]
fmt = lambda v: '0.0' if f'{v:.1f}' == '-0.0' else f'{v:.1f}'
data = np.asarray(f.dataobj, dtype=np.float64)
k = (data.shape[2] - 1) // 2
print(json.dumps({'codes': ''.join(o.aff2axcodes(f.affine)), 'shape': list(f.shape), 'zooms': [float(z) for z in f.header.get_zooms()[:3]],
                  'roi': ','.join(fmt(v) for v in [*w.min(0), *w.max(0)]), 'axial_index': k, 'axial': data[:, :, k].tolist()}))
`;

// A head holding two hippocampi: a phantom head (argv[1], its labels argv[2]) and its mirror
// image side by side along x, the mirror on the side away from the phantom's hippocampus;
// written to argv[3]. Prints the seam's world x (the midline) and the phantom hippocampus's
// side ("right" when the mirror took the low x: RAS).
const TWO_SIDES_PY = `
import sys, json
import nibabel as nib, numpy as np
img, lab = nib.load(sys.argv[1]), nib.load(sys.argv[2])
data, labels, a = np.asarray(img.dataobj, dtype=np.float32), np.asarray(lab.dataobj), img.affine.copy()
assert np.allclose(a[:3, :3], np.diag(np.diag(a[:3, :3]))) and a[0, 0] > 0, a
nx = data.shape[0]
mirror_low = np.argwhere(labels > 0)[:, 0].mean() > nx / 2
if mirror_low:
    data = np.concatenate([data[::-1], data], axis=0)
    a[0, 3] -= nx * a[0, 0]
else:
    data = np.concatenate([data, data[::-1]], axis=0)
nib.save(nib.Nifti1Image(data, a), sys.argv[3])
print(json.dumps({'seam_x': float(a[0, 3] + (nx - 0.5) * a[0, 0]), 'phantom_side': 'right' if mirror_low else 'left'}))
`;

/** The mean x of every vertex of a parsed GLB (world mm, RAS). */
function meanX(glb) {
  let [sum, n] = [0, 0];
  for (const node of glb.nodes) {
    for (const p of node.primitives) {
      for (let i = 0; i < (p.positions?.length ?? 0); i += 3) {
        sum += p.positions[i];
        n++;
      }
    }
  }
  return n ? sum / n : NaN;
}

// --------------------------------------------------------------------------------------------
// Checks and printing

const results = [];
function check(mode, name, ok, detail = '') {
  results.push({ mode, name, ok: !!ok, detail });
  const tag = ok ? 'PASS' : 'FAIL';
  console.log(`${tag} [${mode}] ${name}${detail ? ' — ' + detail : ''}`);
  return !!ok;
}
function info(mode, text) {
  console.log(`     [${mode}] ${text}`);
}
const fmt = (x, d = 3) => (typeof x === 'number' ? x.toFixed(d) : String(x));

// --------------------------------------------------------------------------------------------
// Native CLI

function run(cmd, args, { timeout = 5 * 60 * 1000 } = {}) {
  return new Promise((ok) => {
    const t0 = performance.now();
    execFile(cmd, args, { timeout, maxBuffer: 64 << 20 }, (err, stdout, stderr) => {
      ok({
        code: err ? (err.code ?? 1) : 0,
        error: err,
        stdout,
        stderr,
        seconds: (performance.now() - t0) / 1000,
      });
    });
  });
}

// --------------------------------------------------------------------------------------------
// GLB comparison

function canonical(v) {
  if (Array.isArray(v)) return `[${v.map(canonical).join(',')}]`;
  if (v && typeof v === 'object') {
    return `{${Object.keys(v)
      .sort()
      .map((k) => `${JSON.stringify(k)}:${canonical(v[k])}`)
      .join(',')}}`;
  }
  return JSON.stringify(v);
}

/**
 * Exports the page's mesh as GLB (`file` in `modeOut`) and checks it against the native
 * reconstruction `reference`: "`what`: GLB export" fails when the download does, else
 * "`what`: GLB = `against`" asserts the structure exactly and the positions within tolerance.
 * Whether both passed.
 */
async function checkGlbMatchesNative(page, mode, modeOut, file, reference, what, against) {
  const glb = await download(page, '#export-glb', join(modeOut, file)).catch((err) => ({ err }));
  if (glb.err) return check(mode, `${what}: GLB export`, false, String(glb.err));
  const cmp = compareGlbs(parseGlb(glb.bytes), reference);
  return check(mode, `${what}: GLB = ${against}`, cmp.structureOk && cmp.maxD < TOL_MAX_MM && cmp.meanD < TOL_MEAN_MM && cmp.fractionWithin >= TOL_FRACTION_WITHIN_005, `${glb.name}: ${cmp.problems.slice(0, 3).join('; ') || 'structure ok'}; max ${cmp.maxD.toExponential(3)} mm, mean ${cmp.meanD.toExponential(3)} mm, ${fmt(100 * cmp.fractionWithin, 3)} % within 0.05 mm`);
}

/** Compares two parsed GLBs: structure exactly, positions within tolerance. */
function compareGlbs(a, b) {
  const problems = [];
  const namesA = a.nodes.map((n) => n.name);
  const namesB = b.nodes.map((n) => n.name);
  if (canonical(namesA) !== canonical(namesB)) {
    problems.push(`node names differ: ${namesA.join(',')} vs ${namesB.join(',')}`);
  }
  const pick = (e) => ({ class_id: e?.class_id, kind: e?.kind, parts: e?.parts ?? null, name: e?.name, supervised: e?.supervised });
  let extrasDiffer = 0;
  let indexCountsDiffer = 0;
  let indexValuesDiffer = 0;
  const n = Math.min(a.nodes.length, b.nodes.length);
  for (let i = 0; i < n; i++) {
    const na = a.nodes[i];
    const nb = b.nodes[i];
    if (canonical(pick(na.extras)) !== canonical(pick(nb.extras))) {
      extrasDiffer++;
      problems.push(`node ${na.name} extras ${canonical(na.extras)} vs ${canonical(nb.extras)}`);
    }
    if (na.primitives.length !== nb.primitives.length) {
      problems.push(`node ${na.name}: ${na.primitives.length} vs ${nb.primitives.length} primitives`);
      continue;
    }
    na.primitives.forEach((pa, j) => {
      const pb = nb.primitives[j];
      if (pa.mode !== pb.mode) problems.push(`node ${na.name}: mode ${pa.mode} vs ${pb.mode}`);
      const ia = pa.indices ?? new Uint32Array();
      const ib = pb.indices ?? new Uint32Array();
      if (ia.length !== ib.length) {
        indexCountsDiffer++;
        problems.push(`node ${na.name}: ${ia.length} vs ${ib.length} indices`);
        return;
      }
      let bad = 0;
      for (let k = 0; k < ia.length; k++) if (ia[k] !== ib[k]) bad++;
      if (bad) {
        indexValuesDiffer += bad;
        problems.push(`node ${na.name}: ${bad} of ${ia.length} indices differ`);
      }
    });
  }
  if (canonical(a.sceneExtras ?? null) !== canonical(b.sceneExtras ?? null)) {
    problems.push('scene extras (printmesh_classes) differ');
  }
  // Positions: printmesh writes one shared POSITION accessor; compare every distinct one.
  const posA = a.nodes.flatMap((nd) => nd.primitives.map((p) => p.positions)).filter(Boolean);
  const posB = b.nodes.flatMap((nd) => nd.primitives.map((p) => p.positions)).filter(Boolean);
  let maxD = 0;
  let sumD = 0;
  let maxComp = 0;
  let within = 0;
  let count = 0;
  const seen = new Set();
  for (let i = 0; i < Math.min(posA.length, posB.length); i++) {
    const pa = posA[i];
    const pb = posB[i];
    if (seen.has(pa)) continue; // the shared accessor, already compared
    seen.add(pa);
    if (pa.length !== pb.length) {
      problems.push(`vertex count ${pa.length / 3} vs ${pb.length / 3}`);
      continue;
    }
    for (let v = 0; v < pa.length; v += 3) {
      const dx = pa[v] - pb[v];
      const dy = pa[v + 1] - pb[v + 1];
      const dz = pa[v + 2] - pb[v + 2];
      const d = Math.hypot(dx, dy, dz);
      if (!Number.isFinite(d)) {
        problems.push(`non-finite position at vertex ${v / 3}`);
        maxD = Infinity;
        continue;
      }
      maxComp = Math.max(maxComp, Math.abs(dx), Math.abs(dy), Math.abs(dz));
      maxD = Math.max(maxD, d);
      sumD += d;
      if (d <= 0.05) within++;
      count++;
    }
  }
  return {
    problems,
    structureOk: problems.length === 0 && a.nodes.length > 0,
    extrasDiffer,
    indexCountsDiffer,
    indexValuesDiffer,
    vertices: count,
    maxD,
    meanD: count ? sumD / count : NaN,
    maxComp,
    fractionWithin: count ? within / count : 0,
  };
}

/** faces per class id from a parsed GLB's nodes (index count / 3). */
function facesByClass(glb) {
  const m = new Map();
  for (const nd of glb.nodes) {
    const id = nd.extras?.class_id;
    const idx = nd.primitives.reduce((s, p) => s + (p.indices?.length ?? 0), 0);
    m.set(id, { name: nd.name, faces: idx / 3 });
  }
  return m;
}

/** Checks stats.classes[].faces against a GLB's nodes; returns [ok, detail]. */
function classFacesMatch(stats, glb) {
  const byId = facesByClass(glb);
  const bad = [];
  const parts = [];
  for (const c of stats?.classes ?? []) {
    const g = byId.get(c.id);
    const want = g ? g.faces : 0;
    parts.push(`${c.name} ${c.faces}/${want}`);
    if (c.faces !== want || (g && g.name !== c.name)) bad.push(`${c.name}: page ${c.faces}, glb ${want}`);
  }
  for (const [id, g] of byId) {
    if (!(stats?.classes ?? []).some((c) => c.id === id)) bad.push(`glb class ${id} ${g.name} not in stats`);
  }
  const ok = bad.length === 0 && (stats?.classes?.length ?? 0) > 0;
  return [ok, ok ? parts.join(', ') : bad.join('; ') + ` (all: ${parts.join(', ')})`];
}

async function validateGlb(bytes) {
  const report = await validator.validateBytes(new Uint8Array(bytes), {
    maxIssues: 50,
    externalResourceFunction: () => Promise.reject(new Error('no external resources')),
  });
  return report.issues;
}

// --------------------------------------------------------------------------------------------
// Page helpers

// WebGPU, seen from outside the page's code, on the page (an init script) and in each of its
// workers (evaluated there as soon as Playwright reports the worker, before any
// reconstruction): every device that creates compute pipelines, and how many each creates.
// The viewer creates render pipelines only, so a device with compute pipelines is the compute
// engine's (the worker's); the lost-device check destroys that one. A device is recorded at
// requestDevice when the hook was there first, else at its first compute pipeline (`this`).
const GPU_HOOK = `
(() => {
  if (self.__e2eGpu) return;
  self.__e2eGpu = { devices: [], computePipelines: 0 };
  if (typeof GPUAdapter === 'undefined' || typeof GPUDevice === 'undefined') return;
  const record = (device) => {
    let d = self.__e2eGpu.devices.find((x) => x.device === device);
    if (!d) self.__e2eGpu.devices.push((d = { device, computePipelines: 0 }));
    return d;
  };
  const requestDevice = GPUAdapter.prototype.requestDevice;
  GPUAdapter.prototype.requestDevice = async function (...args) {
    const device = await requestDevice.apply(this, args);
    record(device);
    return device;
  };
  for (const name of ['createComputePipeline', 'createComputePipelineAsync']) {
    const f = GPUDevice.prototype[name];
    if (!f) continue;
    GPUDevice.prototype[name] = function (...args) {
      self.__e2eGpu.computePipelines++;
      record(this).computePipelines++;
      return f.apply(this, args);
    };
  }
})();
`;

// The compute worker's WebGPU device held to WebGPU's default buffer limits, and every call
// that costs a round trip counted (webgpu mode; prepended to www/worker.js as it is served,
// so it runs before the worker asks for a device). The adapter reports at most the defaults
// (wgpu asks for what the adapter offers, and burn sizes its memory pages by it), the device
// is requested with at most them, and each buffer and storage binding over them is recorded
// (the device would refuse it too, with a validation error, also recorded). Counted: buffers
// created, compute dispatches, queue submits and read-backs (mapAsync for reading), with a
// snapshot at each progress message the worker posts, so that each step's share shows.
const WORKER_LIMITS_HOOK = `
(() => {
  if (self.__e2eLimits || typeof GPUAdapter === 'undefined') return;
  const DEFAULT = { maxBufferSize: 268435456, maxStorageBufferBindingSize: 134217728 };
  const s = (self.__e2eLimits = { deviceLimits: null, buffers: 0, maxBuffer: 0, maxStorageBinding: 0, dispatches: 0, submits: 0, readbacks: 0, violations: [], errors: [], snapshots: [] });
  const limits = Object.getOwnPropertyDescriptor(GPUAdapter.prototype, 'limits').get;
  Object.defineProperty(GPUAdapter.prototype, 'limits', {
    configurable: true,
    get() {
      const real = limits.call(this);
      const o = {};
      for (const k in real) o[k] = real[k];
      for (const [k, v] of Object.entries(DEFAULT)) o[k] = Math.min(o[k], v);
      return o;
    },
  });
  const requestDevice = GPUAdapter.prototype.requestDevice;
  GPUAdapter.prototype.requestDevice = async function (desc = {}) {
    const required = { ...(desc.requiredLimits ?? {}) };
    for (const [k, v] of Object.entries(DEFAULT)) if (required[k] > v) required[k] = v;
    const device = await requestDevice.call(this, { ...desc, requiredLimits: required });
    s.deviceLimits = { maxBufferSize: device.limits.maxBufferSize, maxStorageBufferBindingSize: device.limits.maxStorageBufferBindingSize };
    device.addEventListener('uncapturederror', (e) => s.errors.push(String(e.error?.message ?? e.error)));
    return device;
  };
  const createBuffer = GPUDevice.prototype.createBuffer;
  GPUDevice.prototype.createBuffer = function (desc) {
    s.buffers++;
    s.maxBuffer = Math.max(s.maxBuffer, desc.size);
    if (desc.size > DEFAULT.maxBufferSize) s.violations.push('buffer of ' + desc.size + ' bytes');
    return createBuffer.call(this, desc);
  };
  const createBindGroup = GPUDevice.prototype.createBindGroup;
  GPUDevice.prototype.createBindGroup = function (desc) {
    for (const e of desc.entries ?? []) {
      const b = e.resource?.buffer;
      if (!b || !(b.usage & GPUBufferUsage.STORAGE)) continue;
      const size = e.resource.size ?? b.size - (e.resource.offset ?? 0);
      s.maxStorageBinding = Math.max(s.maxStorageBinding, size);
      if (size > DEFAULT.maxStorageBufferBindingSize) s.violations.push('storage binding of ' + size + ' bytes');
    }
    return createBindGroup.call(this, desc);
  };
  for (const name of ['dispatchWorkgroups', 'dispatchWorkgroupsIndirect']) {
    const f = GPUComputePassEncoder.prototype[name];
    GPUComputePassEncoder.prototype[name] = function (...a) { s.dispatches++; return f.apply(this, a); };
  }
  const submit = GPUQueue.prototype.submit;
  GPUQueue.prototype.submit = function (...a) { s.submits++; return submit.apply(this, a); };
  const mapAsync = GPUBuffer.prototype.mapAsync;
  GPUBuffer.prototype.mapAsync = function (mode, ...a) { if (mode & GPUMapMode.READ) s.readbacks++; return mapAsync.call(this, mode, ...a); };
  const post = self.postMessage.bind(self);
  self.postMessage = (msg, transfer) => {
    if (msg && typeof msg === 'object' && 'id' in msg) {
      const step = msg.progress !== undefined ? String(msg.progress) : 'end';
      s.snapshots.push({ id: msg.id, step, t: performance.now(), buffers: s.buffers, dispatches: s.dispatches, submits: s.submits, readbacks: s.readbacks });
    }
    return post(msg, transfer);
  };
})();
`;

/** The limits hook's records of the page's live workers (webgpu mode), those that used a device. */
async function workerGpuRecords(page) {
  const all = await Promise.all(page.workers().map((w) => w.evaluate(() => self.__e2eLimits ?? null).catch(() => null)));
  return all.filter((r) => r && r.deviceLimits);
}

/**
 * Per-step counts of one request from a record's snapshots: the request (by id) whose steps
 * include `firstStep`, the latest such; each step's dispatches, submits, read-backs, buffers
 * and milliseconds, up to the next snapshot.
 */
function stepCounts(record, firstStep) {
  const ids = [...new Set(record.snapshots.filter((x) => x.step === firstStep).map((x) => x.id))];
  const id = ids[ids.length - 1];
  // A step's repeated messages (a model download's progress) count as one.
  const snaps = record.snapshots.filter((x, i, all) => x.id === id && !(i > 0 && all[i - 1].id === id && all[i - 1].step === x.step));
  const steps = [];
  for (let i = 0; i + 1 < snaps.length; i++) {
    const [a, b] = [snaps[i], snaps[i + 1]];
    steps.push({ step: a.step, ms: b.t - a.t, dispatches: b.dispatches - a.dispatches, submits: b.submits - a.submits, readbacks: b.readbacks - a.readbacks, buffers: b.buffers - a.buffers });
  }
  const total = steps.reduce((t, x) => ({ ms: t.ms + x.ms, dispatches: t.dispatches + x.dispatches, submits: t.submits + x.submits, readbacks: t.readbacks + x.readbacks, buffers: t.buffers + x.buffers }), { ms: 0, dispatches: 0, submits: 0, readbacks: 0, buffers: 0 });
  return { steps, total };
}

/** Checks that the worker's device kept WebGPU's default buffer limits so far; its counts, logged. */
async function checkGpuLimits(page, mode, what, modeOut, file) {
  const records = await workerGpuRecords(page);
  const r = records[records.length - 1];
  if (!check(mode, `${what}: the compute device ran held to WebGPU's default buffer limits (256 MiB a buffer, 128 MiB a storage binding), none requested beyond them, no device error`, r && r.deviceLimits.maxBufferSize <= 268435456 && r.deviceLimits.maxStorageBufferBindingSize <= 134217728 && r.violations.length === 0 && r.errors.length === 0 && r.buffers > 0, r ? `device limits ${r.deviceLimits.maxBufferSize} / ${r.deviceLimits.maxStorageBufferBindingSize}; largest buffer ${r.maxBuffer} bytes, largest storage binding ${r.maxStorageBinding} bytes; ${r.violations.length} over the limits${r.violations.length ? ': ' + r.violations.slice(0, 3).join(', ') : ''}; ${r.errors.length} device errors${r.errors.length ? ': ' + r.errors.slice(0, 2).join(' | ') : ''}` : 'no worker record (the hook did not run, or no device)')) return;
  const c = stepCounts(r, 'preprocess + u-net');
  info(mode, `${what}: WebGPU calls of the reconstruction, per step (dispatches / submits / read-backs / buffers created, ms): ${c.steps.map((x) => `${x.step} ${x.dispatches}/${x.submits}/${x.readbacks}/${x.buffers} ${fmt(x.ms, 0)}`).join('; ')}; total ${c.total.dispatches}/${c.total.submits}/${c.total.readbacks}/${c.total.buffers} in ${fmt(c.total.ms, 0)} ms`);
  await writeFile(join(modeOut, file), JSON.stringify({ what, deviceLimits: r.deviceLimits, maxBuffer: r.maxBuffer, maxStorageBinding: r.maxStorageBinding, ...c }, null, 2) + '\n').catch(() => {});
}

// Records every change of body[data-state] (MutationObserver, attributeOldValue), so an
// action's transitions are seen even when they are quicker than any polling.
const INIT_SCRIPT = `
(() => {
  window.__e2eStates = [];
  const push = (s) => window.__e2eStates.push({ s, t: performance.now() });
  const obs = new MutationObserver((records) => {
    const recs = records.filter((r) => r.target === document.body);
    for (let i = 0; i < recs.length; i++) {
      push(i + 1 < recs.length ? recs[i + 1].oldValue : recs[i].target.getAttribute('data-state'));
    }
  });
  obs.observe(document, { subtree: true, attributes: true, attributeFilter: ['data-state'], attributeOldValue: true });
})();
${GPU_HOOK}
`;

// The workers GPU_HOOK was evaluated in: worker → Promise of true, or of the error text.
const hookedWorkers = new Map();
function hookWorker(worker) {
  if (!hookedWorkers.has(worker)) {
    hookedWorkers.set(worker, worker.evaluate(GPU_HOOK).then(() => true, (e) => String(e)));
    worker.on('close', () => hookedWorkers.delete(worker));
  }
  return hookedWorkers.get(worker);
}

/** Waits until GPU_HOOK is in every live worker of the page; the texts of failed installs. */
async function hookWorkers(page) {
  const got = await Promise.all(page.workers().map(hookWorker));
  return got.filter((g) => g !== true);
}

/** `fn` (no arguments) evaluated on the page and in each live worker, hook installed first. */
async function everywhere(page, fn) {
  await hookWorkers(page);
  const workers = await Promise.all(page.workers().map((w) => w.evaluate(fn).catch(() => null)));
  return [await page.evaluate(fn), ...workers];
}

/** WebGPU compute pipelines the page and its live workers have created so far (all devices). */
async function computePipelines(page) {
  const counts = await everywhere(page, () => self.__e2eGpu?.computePipelines ?? 0);
  return counts.reduce((a, b) => a + (b ?? 0), 0);
}

// The oracle of the automatic backend choice (independent of the page's rule in
// src/web/engine.rs): a software rasteriser by name, or the browser's fallback adapter.
const SOFTWARE_ADAPTER_RE = /swiftshader|llvmpipe|lavapipe|softpipe|basic render driver/i;
function isSoftwareAdapter(a) {
  return !!a?.available && (!!a.fallback || SOFTWARE_ADAPTER_RE.test(`${a.vendor} ${a.architecture} ${a.description}`));
}
// pm.software_adapter(info) on adapter infos as browsers report them: [info, expected name].
const SOFTWARE_ADAPTER_CASES = [
  [{ vendor: 'google', architecture: 'swiftshader', device: '', description: '', isFallbackAdapter: true }, 'SwiftShader'],
  [{ vendor: 'google', architecture: 'swiftshader', device: '', description: '', isFallbackAdapter: false }, 'SwiftShader'],
  [{ vendor: 'mesa', architecture: '', description: 'llvmpipe (LLVM 15.0.6, 256 bits)' }, 'llvmpipe'],
  [{ vendor: 'mesa', architecture: 'lavapipe', description: '' }, 'lavapipe'],
  [{ vendor: 'microsoft', architecture: '', description: 'Microsoft Basic Render Driver' }, 'Microsoft Basic Render Driver'],
  [{ vendor: 'unknown', architecture: '', description: '', isFallbackAdapter: true }, 'fallback adapter'],
  [{ vendor: 'nvidia', architecture: 'ampere', description: 'NVIDIA GeForce RTX 3080', isFallbackAdapter: false }, null],
  [{ vendor: 'apple', architecture: 'metal-3', description: '' }, null],
  [{ vendor: 'intel', architecture: 'gen-12lp', description: 'Intel(R) Iris(R) Xe Graphics' }, null],
  [{ vendor: 'amd', architecture: 'rdna-3', description: 'AMD Radeon RX 7800 XT (RADV NAVI32)' }, null],
  [{}, null],
];

/** navigator.gpu's adapter in the page (as burn asks for it), independent of the page's code. */
async function probeAdapter(page) {
  return page.evaluate(async () => {
    if (!navigator.gpu) return { available: false, why: 'navigator.gpu is undefined' };
    try {
      const a = await navigator.gpu.requestAdapter({ powerPreference: 'high-performance' });
      if (!a) return { available: false, why: 'requestAdapter() returned null' };
      const i = a.info ?? {};
      return { available: true, vendor: i.vendor, architecture: i.architecture, description: i.description, fallback: !!(i.isFallbackAdapter ?? a.isFallbackAdapter) };
    } catch (e) {
      return { available: false, why: `requestAdapter threw ${e}` };
    }
  });
}

const BUSY = ['starting', 'loading', 'reconstructing'];
// The compute worker's module graph (www/worker.js and what it imports), relative to the
// server's root: what a worker started after "ready" (after Cancel) loads again.
const WORKER_MODULES = ['www/worker.js', 'www/pkg/printmesh.js', 'www/messages.js', 'www/panics.js'];

async function stateCount(page) {
  return page.evaluate(() => window.__e2eStates.length);
}
async function currentState(page) {
  return page.evaluate(() => document.body?.dataset.state);
}

/**
 * Waits for the first state in `terminal` recorded after index k (the count before the action).
 * Returns { state, seconds (from the first state after k), sequence }.
 */
async function waitTerminal(page, k, terminal, timeout) {
  const t0 = Date.now();
  try {
    await page.waitForFunction(
      ({ k, terminal }) => window.__e2eStates.slice(k).some((x) => terminal.includes(x.s)),
      { k, terminal },
      { timeout, polling: 200 },
    );
  } catch (e) {
    const seq = await page.evaluate((k) => window.__e2eStates.slice(k).map((x) => x.s), k).catch(() => []);
    const cur = await currentState(page).catch(() => '?');
    throw new Error(
      `no state in [${terminal}] within ${Math.round((Date.now() - t0) / 1000)} s (states since: ${seq.join(' → ') || 'none'}; now ${cur})`,
    );
  }
  return page.evaluate(
    ({ k, terminal }) => {
      const seq = window.__e2eStates.slice(k);
      const end = seq.findIndex((x) => terminal.includes(x.s));
      return {
        state: seq[end].s,
        seconds: (seq[end].t - seq[0].t) / 1000,
        sequence: seq.slice(0, end + 1).map((x) => x.s),
      };
    },
    { k, terminal },
  );
}

async function errorText(page) {
  const el = page.locator('#error');
  const visible = await el.isVisible().catch(() => false);
  const text = ((await el.textContent().catch(() => '')) || '').replace(/\s+/g, ' ').trim();
  return { visible, text };
}

async function appSnapshot(page) {
  return page.evaluate(() => {
    const a = window.printmeshApp;
    return a
      ? { stats: a.stats ?? null, backend: a.backend, graphicsApi: a.graphicsApi, hasVolume: !!a.volume, hasRec: !!a.reconstruction }
      : null;
  });
}

/** Each slice view's caption and the letters at its edges: [{ caption, top, bottom, left, right }]. */
async function sliceViews(page) {
  return page.evaluate(() => [0, 1, 2].map((i) => {
    const wrap = document.getElementById(`slice-${i}`).parentElement;
    const edge = (e) => wrap.querySelector(`.slice-dir-${e}`)?.textContent ?? '';
    return {
      caption: document.getElementById(`slice-label-${i}`).textContent,
      top: edge('top'), bottom: edge('bottom'), left: edge('left'), right: edge('right'),
    };
  }));
}

/** Opens `files` (a path or several) through #volume-file and waits for the page to settle. */
async function loadFile(page, files) {
  const k = await stateCount(page);
  await page.setInputFiles('#volume-file', files);
  return waitTerminal(page, k, ['ready', 'done', 'error'], STEP_TIMEOUT_MS);
}

async function loadPhantom(page, organ, seed) {
  await page.selectOption('#phantom-select', organ);
  await page.fill('#phantom-seed', String(seed));
  const k = await stateCount(page);
  await page.click('#load-phantom');
  return waitTerminal(page, k, ['ready', 'done', 'error'], STEP_TIMEOUT_MS);
}

// The page's responsiveness during a reconstruction: a 10 ms interval timer on the page; the
// longest wait between its ticks (a busy main thread delays them) while the worker computes
// (ticks that land while a progress step runs: maxGapMs, asserted), and apart from it the
// longest wait once the steps are over (the page showing the new mesh and slices:
// afterGapMs, reported), each with when it ended (the step then running, or the state).
const MAX_GAP_MS = 100;
async function startGapTimer(page) {
  await page.evaluate(() => {
    clearInterval(window.__e2eGap?.timer);
    const g = { last: performance.now(), max: 0, after: 0, ticks: 0, when: '', afterWhen: '' };
    g.timer = setInterval(() => {
      const now = performance.now();
      const gap = now - g.last;
      const running = document.querySelector('#progress li.step.running')?.dataset.step;
      const when = running ?? `state ${document.body.dataset.state}`;
      if (running && gap > g.max) [g.max, g.when] = [gap, when];
      if (!running && gap > g.after) [g.after, g.afterWhen] = [gap, when];
      g.last = now;
      g.ticks++;
    }, 10);
    window.__e2eGap = g;
  });
}
async function stopGapTimer(page) {
  return page.evaluate(() => {
    const g = window.__e2eGap;
    clearInterval(g.timer);
    const tail = performance.now() - g.last;
    const running = !!document.querySelector('#progress li.step.running');
    const max = Math.max(g.max, running ? tail : 0);
    const after = Math.max(g.after, running ? 0 : tail);
    return { maxGapMs: max, gapWhen: g.when, afterGapMs: after, afterGapWhen: g.afterWhen, ticks: g.ticks };
  });
}

/** Clicks Reconstruct; the terminal state, with the timer's longest gap (maxGapMs) meanwhile. */
async function reconstruct(page) {
  await hookWorkers(page);
  const k = await stateCount(page);
  await startGapTimer(page);
  await page.click('#reconstruct');
  const r = await waitTerminal(page, k, ['done', 'error'], STEP_TIMEOUT_MS);
  return { ...r, ...(await stopGapTimer(page)) };
}

async function download(page, selector, outPath) {
  const [dl] = await Promise.all([page.waitForEvent('download', { timeout: 60_000 }), page.click(selector)]);
  const failure = await dl.failure();
  if (failure) throw new Error(`download ${selector} failed: ${failure}`);
  await dl.saveAs(outPath);
  return { name: dl.suggestedFilename(), bytes: await readFile(outPath), url: dl.url() };
}

/** All downloads a click starts within `windowMs` (STL exports one file per part). */
async function downloadsOf(page, selector, outDir, windowMs = 4000) {
  const got = [];
  const onDl = (dl) => got.push(dl);
  page.on('download', onDl);
  try {
    await page.click(selector);
    const t0 = Date.now();
    while (Date.now() - t0 < windowMs) await page.waitForTimeout(250);
  } finally {
    page.off('download', onDl);
  }
  const files = [];
  for (const dl of got) {
    const p = join(outDir, dl.suggestedFilename());
    await dl.saveAs(p);
    files.push({ name: dl.suggestedFilename(), bytes: await readFile(p) });
  }
  return files;
}

// --------------------------------------------------------------------------------------------
// One mode: a fresh browser, one page, the whole session.

/** A valid NIfTI-1 header (+ 4 extension bytes) for a 2048³ float32 volume, with no voxels. */
function hugeNiftiHeader() {
  const b = Buffer.alloc(352);
  b.writeInt32LE(348, 0); // sizeof_hdr
  for (const [i, v] of [3, 2048, 2048, 2048, 1, 1, 1, 1].entries()) b.writeInt16LE(v, 40 + 2 * i); // dim
  b.writeInt16LE(16, 70); // datatype: float32
  b.writeInt16LE(32, 72); // bitpix
  for (const [i, v] of [1, 1, 1, 1].entries()) b.writeFloatLE(v, 76 + 4 * i); // pixdim
  b.writeFloatLE(352, 108); // vox_offset
  b.write('n+1\0', 344, 'latin1'); // magic
  return b;
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

/**
 * Kills, by pid, the Chromium processes this test started with the profile `userDir` (a fresh
 * mkdtemp folder, so no other process has it on its command line). context.close() cannot
 * finish while the renderer is inside a long synchronous wasm call, and Playwright does not
 * kill the browser on process.exit, so this is what guarantees that nothing is left behind.
 */
async function killBrowserOf(userDir) {
  const flag = `--user-data-dir=${userDir}`;
  let killed = 0;
  for (const pid of await readdir('/proc').catch(() => [])) {
    if (!/^\d+$/.test(pid)) continue;
    const cmd = await readFile(`/proc/${pid}/cmdline`, 'utf8').catch(() => '');
    if (cmd.split('\0').includes(flag)) {
      try {
        process.kill(Number(pid), 'SIGKILL');
        killed++;
      } catch {}
    }
  }
  return killed;
}

/** Closes the browser of a mode: politely for 10 s, then by killing its processes. */
async function closeBrowser(context, userDir) {
  if (context) await Promise.race([context.close().catch(() => {}), sleep(10_000)]);
  const killed = await killBrowserOf(userDir);
  if (killed) console.log(`     (killed ${killed} leftover Chromium processes of ${userDir})`);
}

// --------------------------------------------------------------------------------------------
// The region drawn on the slice views

/** Resolves after the page has painted twice (the slice views draw in requestAnimationFrame). */
function painted(page) {
  return page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(() => setTimeout(r, 50)))));
}

/**
 * Where the slice image lies on canvas `#slice-<axis>`, worked out here from the scan's size and
 * spacing (the page fits the image, centred, keeping the pixel aspect): CSS px of the canvas's
 * box, image size, and the image-pixel → page mapping.
 */
// Whether a voxel axis stored with this axis code (nibabel's) runs the way the page's view of a
// plane shows rightwards or upwards: the patient's right, anterior, superior.
const VIEW_WAY = { R: true, L: false, A: true, P: false, S: true, I: false };

/**
 * Where the slices along `axis` of a scan of `shape` voxels (spacing `zooms`, nibabel's axis
 * `codes`) lie on the page: each plane as on a RAS scan, so a voxel axis stored L, P or I runs
 * right to left, or top to bottom along the rows (for the scans here, whose columns and rows
 * are the plane's own two axes).
 */
async function sliceGeometry(page, axis, shape, zooms, codes = 'RAS') {
  const canvas = page.locator(`#slice-${axis}`);
  await canvas.scrollIntoViewIfNeeded();
  const box = await canvas.boundingBox();
  const [c, r] = PLANE_AXES[axis];
  const w = shape[c];
  const h = shape[r];
  const aspect = zooms[r] / zooms[c];
  const s = Math.min(box.width / w, box.height / (h * aspect));
  const ox = (box.width - w * s) / 2;
  const oy = (box.height - h * aspect * s) / 2;
  // Image pixel coordinates (x right, y down, pixel (u, row) covers [u, u+1) × [row, row+1)).
  const toPage = (x, y) => [box.x + ox + x * s, box.y + oy + y * aspect * s];
  // The image column and row of voxel index `v` along the columns and rows axes.
  const colOf = (v) => (VIEW_WAY[codes[c]] ? v : w - 1 - v);
  const rowOf = (v) => (VIEW_WAY[codes[r]] ? h - 1 - v : v);
  return { box, w, h, c, r, toPage, colOf, rowOf };
}

/** Drags on `#slice-<axis>` from the centre of one voxel to the centre of another. */
async function dragVoxels(page, geo, cols, rows) {
  const [x0, y0] = geo.toPage(geo.colOf(cols[0]) + 0.5, geo.rowOf(rows[1]) + 0.5);
  const [x1, y1] = geo.toPage(geo.colOf(cols[1]) + 0.5, geo.rowOf(rows[0]) + 0.5);
  await page.mouse.move(x0, y0);
  await page.mouse.down();
  await page.mouse.move((x0 + x1) / 2, (y0 + y1) / 3, { steps: 4 });
  await page.mouse.move(x1, y1, { steps: 6 });
  await page.mouse.up();
}

/**
 * The slice canvases' pixels: per view its size, a hash of its RGB, the count and bounding box
 * of the region outline's yellow pixels, and (with `withBytes`) the RGBA itself.
 */
function canvasPixels(page, withBytes = false) {
  return page.evaluate((withBytes) => [0, 1, 2].map((i) => {
    const c = document.getElementById(`slice-${i}`);
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let n = 0;
    let x0 = Infinity;
    let y0 = Infinity;
    let x1 = -Infinity;
    let y1 = -Infinity;
    let hash = 0;
    for (let p = 0; p < d.length; p += 4) {
      hash = (Math.imul(hash, 31) + (d[p] << 16 | d[p + 1] << 8 | d[p + 2])) | 0;
      // The outline's yellow; the scan is grey (r = g = b), dimmed or not.
      if (d[p] > 170 && d[p + 1] > 130 && d[p + 2] < 100 && d[p] - d[p + 2] > 100) {
        const x = (p / 4) % c.width;
        const y = Math.floor(p / 4 / c.width);
        n++;
        x0 = Math.min(x0, x);
        y0 = Math.min(y0, y);
        x1 = Math.max(x1, x + 1);
        y1 = Math.max(y1, y + 1);
      }
    }
    return { width: c.width, height: c.height, dpr: window.devicePixelRatio || 1, yellow: n, bbox: [x0, y0, x1, y1], hash, bytes: withBytes ? Array.from(d) : null };
  }), withBytes);
}

/** Pearson correlation of two equally long arrays. */
function correlation(a, b) {
  const n = a.length;
  const ma = a.reduce((s, v) => s + v, 0) / n;
  const mb = b.reduce((s, v) => s + v, 0) / n;
  let sab = 0;
  let saa = 0;
  let sbb = 0;
  for (let i = 0; i < n; i++) {
    sab += (a[i] - ma) * (b[i] - mb);
    saa += (a[i] - ma) ** 2;
    sbb += (b[i] - mb) ** 2;
  }
  return sab / Math.sqrt(saa * sbb);
}

async function regionSection(page, mode, ctx, modeOut) {
  const R = ctx.region;
  const [nx, ny, nz] = R.shape;
  await page.fill('#roi', '');
  const l = await loadFile(page, ctx.lpsPath);
  const e = await errorText(page);
  const infoL = await page.locator('#volume-info').textContent().catch(() => '');
  if (!check(mode, 'region: load heart_1_lps.nii.gz (stored LPS)', l.state !== 'error' && /LPS/.test(infoL), `${l.sequence.join(' → ')}: "${l.state === 'error' ? e.text : infoL}"`)) return;
  await page.selectOption('#organ-select', 'heart');

  // The scan on the slice views before any reconstruction of it: the axial view at the middle
  // slice against nibabel's voxels shown as on a RAS scan (LPS: i runs right to left, j top to
  // bottom), and the same picture rotated by 180° (what a view in the file's voxel order would
  // show) for contrast.
  await page.evaluate((v) => {
    const el = document.getElementById('slice-index-2');
    el.value = String(v);
    el.dispatchEvent(new Event('input', { bubbles: true }));
  }, R.axial_index);
  await painted(page);
  const seg = await page.locator('#slice-seg').isDisabled();
  const axial = await sliceGeometry(page, 2, R.shape, R.zooms, R.codes);
  const px = (await canvasPixels(page, true))[2];
  const got = [];
  const want = [];
  const rotated = [];
  const scale = px.width / axial.box.width;
  for (let j = 2; j < ny - 2; j += 3) {
    for (let i = 2; i < nx - 2; i += 3) {
      const [cx, cy] = axial.toPage(axial.colOf(i) + 0.5, axial.rowOf(j) + 0.5);
      const x = Math.floor((cx - axial.box.x) * scale);
      const y = Math.floor((cy - axial.box.y) * scale);
      got.push(px.bytes[(y * px.width + x) * 4]);
      want.push(R.axial[i][j]);
      rotated.push(R.axial[nx - 1 - i][ny - 1 - j]);
    }
  }
  const rho = correlation(got, want);
  const rhoRot = correlation(got, rotated);
  check(mode, 'region: the slice views show the loaded scan before reconstructing (axial slice = nibabel\'s voxels, the patient\'s right on the right, anterior up)', seg && rho > 0.95 && rho > rhoRot + 0.1, `overlay toggles disabled ${seg}; correlation with nibabel's slice ${R.axial_index}: ${fmt(rho)} (rotated 180°: ${fmt(rhoRot)}), ${got.length} pixels`);

  // Two drags: axial, then sagittal.
  for (const d of REGION_DRAGS) {
    await dragVoxels(page, await sliceGeometry(page, d.axis, R.shape, R.zooms, R.codes), d.cols, d.rows);
  }
  await painted(page);
  const roi = await page.inputValue('#roi');
  const said = (await page.textContent('#roi-status')) ?? '';
  check(mode, 'region: two drags (axial, then sagittal) write nibabel\'s box of the voxels into #roi', roi === R.roi, `#roi "${roi}", nibabel "${R.roi}"`);
  check(mode, 'region: #roi-status announces the region drawn', /sagittal view/.test(said) && said.includes(R.roi.split(',')[0]), `"${said.trim()}"`);

  // The box on all three views: where the region's voxels are, by this test's own mapping.
  const drawn = await canvasPixels(page);
  const where = [];
  let placed = true;
  for (const axis of [0, 1, 2]) {
    const g = await sliceGeometry(page, axis, R.shape, R.zooms, R.codes);
    const { lo, hi } = REGION_VOXELS;
    const cols = [g.colOf(lo[g.c]), g.colOf(hi[g.c])].sort((a, b) => a - b);
    const rows = [g.rowOf(lo[g.r]), g.rowOf(hi[g.r])].sort((a, b) => a - b);
    const [ax, ay] = g.toPage(cols[0], rows[0]);
    const [bx, by] = g.toPage(cols[1] + 1, rows[1] + 1);
    const sc = drawn[axis].width / g.box.width;
    const expect = [(ax - g.box.x) * sc, (ay - g.box.y) * sc, (bx - g.box.x) * sc, (by - g.box.y) * sc];
    const bb = drawn[axis].bbox;
    const off = Math.max(...bb.map((v, n) => Math.abs(v - expect[n])));
    placed = placed && drawn[axis].yellow > 100 && off <= 2.5 * drawn[axis].dpr;
    where.push(`view ${axis}: ${drawn[axis].yellow} px, box ${bb.map((v) => fmt(v, 0)).join(',')} vs ${expect.map((v) => fmt(v, 1)).join(',')}`);
  }
  check(mode, 'region: the box is outlined on all three views, over its voxels (within 2.5 px)', placed, where.join('; '));

  // The text field is the source of truth: Clear empties both, typing draws, Escape clears.
  const yellowOf = async () => (await canvasPixels(page)).map((v) => v.yellow);
  await page.click('#roi-clear');
  await painted(page);
  const cleared = [await page.inputValue('#roi'), await yellowOf()];
  await page.fill('#roi', R.roi);
  await painted(page);
  const typed = await yellowOf();
  await page.locator('#slice-1').focus();
  await page.keyboard.press('Escape');
  await painted(page);
  const escaped = [await page.inputValue('#roi'), await yellowOf()];
  check(mode, 'region: "Clear region" and Escape empty #roi and the views; a typed box is drawn', cleared[0] === '' && cleared[1].every((n) => n === 0) && typed.every((n) => n > 100) && escaped[0] === '' && escaped[1].every((n) => n === 0), `clear: "${cleared[0]}" ${cleared[1].join('/')} px; typed: ${typed.join('/')} px; Escape: "${escaped[0]}" ${escaped[1].join('/')} px`);

  // Reconstruct inside the typed box (the drawn one's text) and compare with the CLI's --roi.
  await page.fill('#roi', R.roi);
  await painted(page);
  const before = await canvasPixels(page);
  const rr = await reconstruct(page);
  const er = await errorText(page);
  if (!check(mode, `region: reconstruct heart_1_lps.nii.gz inside ${R.roi}`, rr.state === 'done', `${rr.sequence.join(' → ')} in ${fmt(rr.seconds, 1)} s${rr.state === 'done' ? '' : `: ${er.text}`}`)) return;
  await checkGlbMatchesNative(page, mode, modeOut, 'page_lps_roi.glb', ctx.native.lpsRoi, 'region', 'native reconstruct --roi with the same text');
  // After it, the box stays drawn over the reconstruction's slices; with the overlays off the
  // views are exactly what they were before (same image, place and aspect: nothing jumped).
  await page.uncheck('#slice-seg');
  await page.uncheck('#slice-outline');
  await painted(page);
  const after = await canvasPixels(page);
  const same = after.map((v, i) => v.width === before[i].width && v.height === before[i].height && v.hash === before[i].hash);
  check(mode, 'region: after reconstructing, the box stays drawn and the views do not move (overlays off: pixels identical)', same.every(Boolean) && after.every((v) => v.yellow > 100), `identical ${same.join('/')}, outline ${after.map((v) => v.yellow).join('/')} px`);
  await page.check('#slice-seg');
  await page.check('#slice-outline');
  await page.fill('#roi', '');
}

/** The responsiveness check: the page's timer never waited MAX_GAP_MS during reconstruction `r`. */
function checkResponsive(mode, what, r) {
  return check(mode, `page responsive while reconstructing ${what}: its 10 ms timer never waited ${MAX_GAP_MS} ms or more while the worker computed`, r.state === 'done' && r.ticks > 0 && r.maxGapMs < MAX_GAP_MS, `longest gap ${fmt(r.maxGapMs, 0)} ms (ending during "${r.gapWhen}") over ${r.ticks} ticks in ${fmt(r.seconds, 1)} s; showing the result: longest gap ${fmt(r.afterGapMs, 0)} ms (ending during "${r.afterGapWhen}")`);
}

/** Runs one part of a mode; an exception fails that part only. */
async function section(mode, name, fn) {
  try {
    await fn();
  } catch (e) {
    check(mode, `${name} ran to the end`, false, `${e.name}: ${String(e.message).split('\n')[0]}`);
  }
}

async function runMode(mode, ctx) {
  const { url, out, native } = ctx;
  const userDir = await mkdtemp(join(tmpdir(), `printmesh-e2e-profile-${mode}-`));
  const args = [
    '--headless=new',
    '--no-sandbox',
    '--no-first-run',
    '--disable-background-networking',
    '--disable-component-update',
    '--disable-sync',
    '--disable-quic',
  ];
  if (mode === 'webgpu') {
    args.push('--enable-unsafe-webgpu');
    if (WEBGPU_COMPOSITING) args.push(...WEBGPU_COMPOSITING_FLAGS);
  }
  let context = null;
  const modeOut = join(out, mode);
  await mkdir(modeOut, { recursive: true });
  const summary = { mode };
  try {
    context = await chromium.launchPersistentContext(userDir, {
      executablePath: '/usr/bin/chromium',
      headless: true,
      args,
      acceptDownloads: true,
      viewport: { width: 1280, height: 900 },
      timeout: 120_000,
    });
    ctx.closers.push(() => closeBrowser(context, userDir));
    if (aborted) throw new Error('global timeout');
    info(mode, `Chromium ${context.browser()?.version() ?? ''} (profile ${userDir}); flags ${args.join(' ')}`);

    // Privacy: route everything; anything not on 127.0.0.1 is aborted and is a failure.
    const foreign = [];
    const startup = [];
    const session = [];
    let phase = 'startup';
    const serverHost = new URL(url).host;
    // The model cache section blocks the shipped models' requests (as if offline).
    let blockModels = false;
    const blockedModels = [];
    await context.route('**/*', async (route) => {
      const u = new URL(route.request().url());
      if (u.hostname !== '127.0.0.1' || u.host !== serverHost) {
        foreign.push(route.request().url());
        return route.abort('blockedbyclient');
      }
      if (blockModels && u.pathname.startsWith('/www/models/')) {
        blockedModels.push(u.pathname);
        return route.abort('internetdisconnected');
      }
      if (mode === 'webgpu' && u.pathname === '/www/worker.js') {
        // The worker as served, with the default-limits hook in front (no conditional
        // request: a 304 would have no body to prepend to).
        const headers = { ...route.request().headers() };
        delete headers['if-none-match'];
        delete headers['if-modified-since'];
        const response = await route.fetch({ headers });
        return route.fulfill({ response, body: WORKER_LIMITS_HOOK + (await response.text()) });
      }
      return route.continue();
    });
    context.on('request', (req) => {
      const u = req.url();
      if (u.startsWith('blob:') || u.startsWith('data:')) return;
      (phase === 'startup' ? startup : session).push(`${req.method()} ${u}`);
    });
    const pageErrors = [];
    const consoleErrors = [];
    const consoleAll = [];
    ctx.consoleLogs = ctx.consoleLogs ?? {};
    ctx.consoleLogs[mode] = consoleAll;
    await context.addInitScript(INIT_SCRIPT);
    const page = context.pages()[0] ?? (await context.newPage());
    page.on('pageerror', (e) => pageErrors.push(`${e.name}: ${e.message}`));
    page.on('console', (m) => {
      consoleAll.push(`${m.type()}: ${m.text()}`);
      if (m.type() === 'error') consoleErrors.push(m.text());
    });
    page.on('websocket', (ws) => foreign.push(`websocket ${ws.url()}`));
    // The compute worker: GPU_HOOK in each; workers started after "ready" (Cancel, the switch
    // to the CPU) load the worker's modules again, which the privacy check allows for them.
    let workersAfterReady = 0;
    page.on('worker', (w) => {
      hookWorker(w);
      if (phase === 'session') workersAfterReady++;
    });
    page.setDefaultTimeout(60_000);

    // ---- start
    // ---- the automatic choice (webgpu mode: its browser has the adapter): a page load only,
    // before the session's privacy accounting starts (its requests count as startup ones)
    if (mode === 'webgpu') await section(mode, 'automatic backend section', async () => {
      await page.goto(url, { waitUntil: 'load', timeout: STARTUP_TIMEOUT_MS });
      await page.waitForFunction(() => ['ready', 'error', 'done'].includes(document.body?.dataset.state), null, { timeout: STARTUP_TIMEOUT_MS, polling: 200 });
      const a = await probeAdapter(page);
      const auto = await page.evaluate(() => ({ state: document.body.dataset.state, backend: window.printmeshApp?.backend, requested: window.printmeshApp?.requestedBackend, software: window.printmeshApp?.softwareAdapter }));
      auto.pipelines = await computePipelines(page);
      const text = ((await page.locator('#backend').textContent().catch(() => '')) || '').trim();
      info(mode, `no ?backend: adapter ${a.available ? `${a.vendor}/${a.architecture}${a.fallback ? ', fallback adapter' : ''}` : `none (${a.why})`}; page backend ${auto.backend} (requested ${auto.requested}, software adapter ${auto.software}); #backend "${text}"`);
      if (isSoftwareAdapter(a)) {
        const name = SOFTWARE_ADAPTER_RE.exec(`${a.vendor} ${a.architecture} ${a.description}`)?.[0];
        check(mode, 'no ?backend, software adapter: the page picks the CPU and #backend says why', auto.state === 'ready' && auto.requested === 'auto' && auto.backend === 'cpu' && /^CPU \(wasm\)/.test(text) && /software rasteriser/i.test(text) && /faster/i.test(text) && (!name || text.toLowerCase().includes(name.toLowerCase())) && auto.pipelines === 0, `state ${auto.state}, requested ${auto.requested}, backend ${auto.backend}, ${auto.pipelines} compute pipelines, "${text}"`);
      } else if (a.available) {
        check(mode, 'no ?backend, hardware adapter: the page picks WebGPU', auto.state === 'ready' && auto.requested === 'auto' && auto.backend === 'webgpu' && /^WebGPU/.test(text), `state ${auto.state}, backend ${auto.backend}, "${text}"`);
      } else {
        check(mode, 'no ?backend, no adapter: the page picks the CPU and #backend says why', auto.state === 'ready' && auto.backend === 'cpu' && /no WebGPU adapter/i.test(text), `state ${auto.state}, backend ${auto.backend}, "${text}"`);
      }
      // The rule itself (pm.software_adapter, the module the page loaded) on other adapters.
      const got = await page.evaluate(async (cases) => {
        const pm = await import('./www/pkg/printmesh.js');
        return cases.map(([infoObj]) => pm.software_adapter(infoObj) ?? null);
      }, SOFTWARE_ADAPTER_CASES);
      const wrong = SOFTWARE_ADAPTER_CASES.map(([infoObj, want], i) => [infoObj, want, got[i]]).filter(([, want, g]) => want !== g);
      check(mode, `pm.software_adapter: software rasterisers and fallback adapters named, real GPUs not (${SOFTWARE_ADAPTER_CASES.length} adapters)`, wrong.length === 0, wrong.length ? wrong.map(([i, w, g]) => `${JSON.stringify(i)}: ${g} (want ${w})`).join('; ') : `${got.filter(Boolean).length} software, ${got.filter((g) => !g).length} real`);
    });

    const target = url + (mode === 'cpu' ? '?backend=cpu' : '?backend=webgpu');
    const t0 = performance.now();
    await page.goto(target, { waitUntil: 'load', timeout: STARTUP_TIMEOUT_MS });
    await page.waitForFunction(() => ['ready', 'error', 'done'].includes(document.body?.dataset.state), null, {
      timeout: STARTUP_TIMEOUT_MS,
      polling: 200,
    });
    const startState = await currentState(page);
    phase = 'session';
    const startS = (performance.now() - t0) / 1000;
    info(mode, `time to "ready": ${fmt(startS, 2)} s (${mode === 'webgpu' ? 'the second load of this profile' : 'cold: a fresh profile, nothing cached'})`);
    const startErr = await errorText(page);
    if (!check(mode, 'page starts (state "ready")', startState === 'ready', `state ${startState} after ${fmt(startS, 1)} s, ${startup.length} startup requests${startErr.visible ? `, error: ${startErr.text}` : ''}`)) {
      if (startState !== 'ready') return summary;
    }

    // The page fits the mesh to the network's probabilities by default (as the CLI does); the
    // sections below test the network's own mesh, the fit section turns the fit back on.
    check(mode, '"Fit the mesh to the network\'s probabilities" is checked by default', await page.isChecked('#fit').catch(() => false), '');
    await page.uncheck('#fit');

    // ---- backend
    const adapter = await probeAdapter(page);
    const snap0 = await appSnapshot(page);
    const backendText = ((await page.locator('#backend').textContent().catch(() => '')) || '').trim();
    summary.backend = snap0?.backend;
    summary.graphicsApi = snap0?.graphicsApi;
    summary.adapter = adapter;
    info(mode, `navigator.gpu adapter: ${adapter.available ? `yes (${adapter.vendor}/${adapter.architecture}${adapter.fallback ? ', fallback adapter' : ''})` : `no (${adapter.why})`}`);
    info(mode, `page: backend ${snap0?.backend}, graphics ${snap0?.graphicsApi}, #backend "${backendText}"`);
    const requested = await page.evaluate(() => window.printmeshApp?.requestedBackend);
    if (mode === 'webgpu') {
      // No adapter, or a page that fell back to the CPU, fails: this mode tests the WebGPU path.
      check(mode, 'backend is "webgpu" with ?backend=webgpu, on a WebGPU adapter', adapter.available && requested === 'webgpu' && snap0?.backend === 'webgpu' && /^WebGPU — /.test(backendText), adapter.available ? `adapter ${adapter.vendor}/${adapter.architecture}; requested ${requested}, backend ${snap0?.backend}` : `no WebGPU adapter in this browser (${adapter.why}): requested ${requested}, backend ${snap0?.backend}`);
    } else {
      check(mode, 'backend is "cpu" with ?backend=cpu', requested === 'cpu' && snap0?.backend === 'cpu' && /^CPU \(wasm\) — requested with \?backend=cpu/.test(backendText), `requested ${requested}, backend ${snap0?.backend}`);
    }
    check(mode, 'graphics API reported', ['WebGPU', 'WebGL2'].includes(snap0?.graphicsApi), `${snap0?.graphicsApi}`);
    check(mode, '#backend names the backend', backendText.length > 0 && backendText.toLowerCase().includes(String(snap0?.backend ?? '?')), `"${backendText}"`);

    // ---- privacy and hygiene for the whole session (run at the end, and on an early end)
    const hygiene = async () => {
      if (startup.length) info(mode, `startup requests (before "ready", allowed): ${startup.length}`);
      // After "ready" only a restarted worker's own modules and the shipped models (each
      // worker fetches a model once, on its first reconstruction that needs it), from the
      // test server; anything else fails.
      const workerLoads = session.filter((r) => WORKER_MODULES.some((m) => r === `GET ${url}${m}`));
      const modelLoads = session.filter((r) => SHIPPED_MODELS.some((m) => r === `GET ${url}www/models/${m}.safetensors`));
      const others = session.filter((r) => !workerLoads.includes(r) && !modelLoads.includes(r));
      const perModel = SHIPPED_MODELS.map((m) => [m, modelLoads.filter((r) => r.endsWith(`/www/models/${m}.safetensors`)).length]);
      const modelsOk = perModel.every(([, n]) => n <= 1 + workersAfterReady);
      check(mode, 'privacy: 0 network requests after "ready" but a restarted worker\'s own modules and the shipped models, each at most once per worker (blob:/data: excepted)', others.length === 0 && workerLoads.length <= workersAfterReady * WORKER_MODULES.length && modelsOk, `${others.length ? others.slice(0, 8).join(', ') : '0 other requests'}; ${workerLoads.length} worker-module loads for ${workersAfterReady} workers started after "ready"; model fetches ${perModel.map(([m, n]) => `${m} ${n}`).join(', ')} (at most ${1 + workersAfterReady} each)`);
      check(mode, 'privacy: no request to anything but the test server on 127.0.0.1', foreign.length === 0, foreign.length ? foreign.slice(0, 8).join(', ') : 'none');
      check(mode, 'no uncaught page errors', pageErrors.length === 0, pageErrors.slice(0, 3).join(' | '));
      if (consoleErrors.length) info(mode, `console errors (${consoleErrors.length}): ${consoleErrors.slice(0, 6).map((t) => t.split('\n')[0]).join(' | ')}`);
      const finalSnap = await appSnapshot(page).catch(() => null);
      // summary.backend stays the backend the page started on (the lost-device check moves
      // the webgpu mode's page to the CPU at its end).
      summary.finalBackend = finalSnap?.backend;
      summary.graphicsApi = finalSnap?.graphicsApi ?? summary.graphicsApi;
    };

    // ---- heart phantom, seed 1000
    let rec = null;
    await section(mode, 'heart section', async () => {
      const load = await loadPhantom(page, 'heart', 1000);
      const loadErr = await errorText(page);
      check(mode, 'load heart phantom 1000', load.state !== 'error', `${load.sequence.join(' → ')} in ${fmt(load.seconds, 2)} s${load.state === 'error' ? `: ${loadErr.text}` : ''}`);
      // A phantom is stored RAS: voxel axes i, j, k run right, anterior, superior.
      const views = await sliceViews(page);
      const lettered = views.map((v) => `${v.caption.split(' ')[0]} ${v.left}${v.right}${v.bottom}${v.top}`);
      check(mode, 'slice views of a RAS scan: sagittal, coronal, axial, lettered with the patient\'s directions (axial: right on the right, anterior up)',
        lettered.join(', ') === 'Sagittal PAIS, Coronal LRIS, Axial LRPA', lettered.join(', '));
      rec = await reconstruct(page);
      const recErr = await errorText(page);
      const snap = await appSnapshot(page);
      const stats = snap?.stats;
      summary.heartSeconds = rec.seconds;
      summary.heartState = rec.state;
      check(mode, 'reconstruct heart (state "done")', rec.state === 'done' && stats, `${rec.sequence.join(' → ')} in ${fmt(rec.seconds, 1)} s${rec.state === 'error' ? `: ${recErr.text}` : ''}`);
      const fetched = await page.evaluate(() => ({ models: window.printmeshApp?.models ?? {}, bar: !!document.querySelector('#progress li.step[data-step="download model"] progress') }));
      const heartModels = ['heart', 'heart_localiser'].map((n) => fetched.models[n]);
      check(mode, 'first use: the shipped heart model and its localiser fetched from the server (f16, a "download model" step with its progress bar)', heartModels.every((m) => m?.source === 'network' && m.bytes > 0) && fetched.bar, `${['heart', 'heart_localiser'].map((n, i) => `${n}: ${heartModels[i] ? `${heartModels[i].source}, ${heartModels[i].bytes} bytes in ${fmt(heartModels[i].ms, 0)} ms` : 'not fetched'}`).join('; ')}; progress bar ${fetched.bar}`);
      info(mode, `heart: the page's longest timer gap during the reconstruction ${fmt(rec.maxGapMs, 0)} ms (ending during "${rec.gapWhen}")`);
      if (rec.state !== 'done' || !stats) return;
      info(mode, `stats: backend ${stats.backend}, ${stats.vertices} vertices, ${stats.faces} faces, watertight ${stats.watertight}, self-intersections ${stats.self_intersections}, total ${fmt(stats.total_seconds, 2)} s`);
      info(mode, `timings: ${(stats.timings ?? []).map((t) => `${t.step} ${fmt(t.seconds, 2)}`).join(', ')}`);
      // The CPU backend must run our WebAssembly-SIMD convolution (a wasm built without
      // simd128, or kernels that fell back to flex's, fail here); WebGPU reports none.
      if (stats.backend === 'cpu') check(mode, 'CPU backend: the convolutions ran on the WebAssembly SIMD kernels', stats.cpu_kernels === 'Simd128', `cpu_kernels ${stats.cpu_kernels}`);
      else check(mode, 'WebGPU backend: no CPU kernels reported', stats.cpu_kernels == null, `cpu_kernels ${stats.cpu_kernels}`);
      if (stats.dice) info(mode, `Dice mesh / U-Net: ${stats.dice.map((x) => `${x.name} ${fmt(x.mesh)}/${fmt(x.segmentation)}`).join(', ')}`);
      if (ctx.native.heartDice) {
        // The page's Dice (mesh and U-Net) against the CLI's printout on the same phantom: the
        // meshes agree to 1e-3 mm, so a part's Dice may move by a few boundary voxels at most.
        const diffs = [];
        for (const [kind, want] of Object.entries(ctx.native.heartDice)) {
          for (const [name, v] of Object.entries(want)) {
            const got = stats.dice?.find((d) => d.name === name)?.[kind];
            diffs.push([`${name} ${kind}`, typeof got === 'number' ? Math.abs(got - v) : Infinity]);
          }
        }
        const worst = diffs.reduce((a, b) => (b[1] > a[1] ? b : a), ['none', -1]);
        check(mode, 'stats.dice (mesh and U-Net per part) = native CLI within 0.01', diffs.length === 8 && worst[1] <= 0.01, `${diffs.length} values, largest difference ${worst[0]}: ${fmt(worst[1], 4)}`);
      }
      check(mode, 'stats.backend matches the page backend', stats.backend === snap.backend, `${stats.backend} / ${snap.backend}`);
      summary.heartBackend = stats.backend;
      // Seen from outside the page: WebGPU compute pipelines were created for the run (webgpu
      // mode), or none at all (cpu mode: the CPU backend never touches WebGPU).
      const pipelines = await computePipelines(page);
      if (mode === 'webgpu') {
        check(mode, 'heart ran on WebGPU (stats.backend "webgpu", WebGPU compute pipelines created)', stats.backend === 'webgpu' && pipelines > 0, `stats.backend ${stats.backend}, ${pipelines} compute pipelines`);
        await checkGpuLimits(page, mode, 'heart phantom 1000', modeOut, 'gpu_calls_heart.json');
      } else {
        check(mode, 'heart ran on the CPU (stats.backend "cpu", no WebGPU compute pipeline)', stats.backend === 'cpu' && pipelines === 0, `stats.backend ${stats.backend}, ${pipelines} compute pipelines`);
      }
      check(mode, 'stats: organ heart, timings present', stats.organ === 'heart' && Array.isArray(stats.timings) && stats.timings.length > 0, `organ ${stats.organ}, ${stats.timings?.length} timings`);
      check(mode, '#error hidden after a successful reconstruction', !(await errorText(page)).visible);

      // ---- screenshot of the final mesh (default view)
      await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(() => setTimeout(r, 300)))));
      const shotPath = join(modeOut, 'viewer_heart.png');
      const png = await page.locator('#viewer').screenshot({ path: shotPath, timeout: 60_000 });
      const an = await analyseScreenshot(page, png, stats.classes ?? []);
      const differFrac = an.differ / an.total;
      info(mode, `screenshot ${shotPath}: ${an.w}x${an.h}, background rgb(${an.bg.join(',')}) (${fmt(100 * an.bgFraction, 1)} % of pixels), ${fmt(100 * differFrac, 1)} % differ, ${an.coloured} coloured px (${an.unmatched} unmatched)`);
      info(mode, `pixels per class: ${Object.entries(an.counts).map(([k, v]) => `${k} ${v}`).join(', ')}`);
      check(mode, 'viewer not blank (> 5 % of pixels differ from the background)', differFrac > 0.05, `${fmt(100 * differFrac, 1)} %`);
      const partClasses = (stats.classes ?? []).filter((c) => c.kind === 'part');
      const minPx = Math.max(100, Math.round(0.002 * an.total));
      const visibleParts = partClasses.filter((c) => an.counts[c.name] >= minPx);
      const needParts = Math.min(3, partClasses.length);
      check(mode, `class colours visible (>= ${needParts} of ${partClasses.length} parts with >= ${minPx} px)`, visibleParts.length >= needParts, `${visibleParts.map((c) => c.name).join(', ')}: ${partClasses.map((c) => `${c.name} ${an.counts[c.name]}`).join(', ')}`);

      // ---- GLB export vs the native CLI on the same input
      const glb = await download(page, '#export-glb', join(modeOut, 'page_heart.glb'));
      check(mode, 'GLB download named <base>_mesh.glb', /_mesh\.glb$/.test(glb.name) && glb.bytes.length > 0, `${glb.name}, ${glb.bytes.length} bytes`);
      const issues = await validateGlb(glb.bytes);
      check(mode, 'glTF validator: page GLB has 0 errors', issues.numErrors === 0, `${issues.numErrors} errors, ${issues.numWarnings} warnings, ${issues.numInfos} infos${issues.numErrors ? ': ' + issues.messages.filter((m) => m.severity === 0).slice(0, 3).map((m) => `${m.code} ${m.pointer ?? ''} ${m.message}`).join(' | ') : ''}`);
      let pageGlb = null;
      try {
        pageGlb = parseGlb(glb.bytes);
      } catch (e) {
        check(mode, 'parse page GLB', false, String(e));
      }
      if (pageGlb && native.heart) {
        const cmp = compareGlbs(pageGlb, native.heart);
        summary.heartCompare = cmp;
        check(mode, 'GLB structure = native (node names, extras, index counts, index arrays)', cmp.structureOk, cmp.structureOk ? `${pageGlb.nodes.length} nodes: ${pageGlb.nodes.map((nd) => `${nd.name}:${nd.primitives[0]?.indices?.length}`).join(' ')}` : cmp.problems.slice(0, 6).join('; '));
        check(mode, `GLB positions = native (max < ${TOL_MAX_MM} mm, mean < ${TOL_MEAN_MM} mm, >= ${100 * TOL_FRACTION_WITHIN_005} % within 0.05 mm)`, cmp.vertices > 0 && cmp.maxD < TOL_MAX_MM && cmp.meanD < TOL_MEAN_MM && cmp.fractionWithin >= TOL_FRACTION_WITHIN_005, `${cmp.vertices} vertices: max ${cmp.maxD.toExponential(3)} mm, mean ${cmp.meanD.toExponential(3)} mm, max per-axis ${cmp.maxComp.toExponential(3)} mm, ${fmt(100 * cmp.fractionWithin, 3)} % within 0.05 mm`);
        const [okF, detF] = classFacesMatch(stats, native.heart);
        check(mode, 'stats.classes faces = native GLB index counts / 3', okF, detF);
        const [okP, detP] = classFacesMatch(stats, pageGlb);
        check(mode, 'stats.classes faces = page GLB index counts / 3', okP, detP);
      }

      // ---- the other exports (part of the privacy session too)
      const exportsSeen = [];
      const obj = await download(page, '#export-obj', join(modeOut, 'page_heart.obj')).catch((e) => ({ err: e }));
      const objText = obj.bytes ? obj.bytes.toString('utf8') : '';
      const objV = (objText.match(/^v /gm) || []).length;
      const objF = (objText.match(/^f /gm) || []).length;
      exportsSeen.push(`obj ${obj.name ?? obj.err}`);
      check(mode, 'OBJ export', !obj.err && objV > 0 && objF === stats.faces, obj.err ? String(obj.err) : `${obj.name}: ${objV} v, ${objF} f (stats.faces ${stats.faces})`);
      const vtk = await download(page, '#export-vtk', join(modeOut, 'page_heart.vtk')).catch((e) => ({ err: e }));
      check(mode, 'VTK export', !vtk.err && vtk.bytes.toString('latin1', 0, 40).startsWith('# vtk DataFile'), vtk.err ? String(vtk.err) : `${vtk.name}, ${vtk.bytes.length} bytes`);
      const seg = await download(page, '#export-seg', join(modeOut, 'page_heart_seg.nii.gz')).catch((e) => ({ err: e }));
      check(mode, 'segmentation export (.nii.gz)', !seg.err && seg.bytes[0] === 0x1f && seg.bytes[1] === 0x8b, seg.err ? String(seg.err) : `${seg.name}, ${seg.bytes.length} bytes`);
      const stlDir = join(modeOut, 'stl');
      await mkdir(stlDir, { recursive: true });
      const stls = await downloadsOf(page, '#export-stl', stlDir).catch((e) => ({ err: e }));
      const stlOk = Array.isArray(stls) && stls.length === partClasses.length && stls.every((f) => f.bytes.length > 84);
      check(mode, 'STL export (one file per part)', stlOk, Array.isArray(stls) ? `${stls.length} files: ${stls.map((f) => `${f.name} ${f.bytes.length} B`).join(', ')}` : String(stls.err));

      // ---- viewer controls, seen in screenshots of the same view: hide a class, x-ray, stages
      const shoot = async () => {
        await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(() => setTimeout(r, 300)))));
        return analyseScreenshot(page, await page.locator('#viewer').screenshot({ timeout: 60_000 }), stats.classes ?? []);
      };
      const setStage = (i) => page.evaluate((v) => {
        const el = document.getElementById('stage-slider');
        el.value = String(v === 'last' ? el.max : v);
        el.dispatchEvent(new Event('input', { bubbles: true }));
        el.dispatchEvent(new Event('change', { bubbles: true }));
      }, i);
      const shown = partClasses.filter((c) => an.counts[c.name] > 0);
      const biggest = shown.sort((a, b) => an.counts[b.name] - an.counts[a.name])[0];
      if (biggest) {
        const box = page.locator(`#legend input[data-class-id="${biggest.id}"]`);
        await box.uncheck();
        const hidden = await shoot();
        check(mode, `legend checkbox hides ${biggest.name}`, hidden.counts[biggest.name] < 0.05 * an.counts[biggest.name], `${biggest.name}: ${an.counts[biggest.name]} → ${hidden.counts[biggest.name]} px`);
        await box.check();
      }
      const walls = (stats.classes ?? []).filter((c) => c.kind === 'wall');
      const wallPx = (a) => walls.reduce((n, c) => n + (a.counts[c.name] ?? 0), 0);
      await page.locator('#xray').check();
      const xray = await shoot();
      // The walls lie inside the organ: hidden in the opaque view, seen through the parts in x-ray.
      check(mode, 'x-ray shows the shared walls', wallPx(xray) > Math.max(200, 5 * wallPx(an)), `wall pixels ${wallPx(an)} → ${wallPx(xray)} (${walls.map((c) => `${c.name} ${xray.counts[c.name]}`).join(', ')})`);
      await page.locator('#xray').uncheck();
      await setStage(0);
      const stageName = (await page.textContent('#stage-name')) ?? '';
      const template = await shoot();
      const moved = partClasses.reduce((n, c) => n + Math.abs((template.counts[c.name] ?? 0) - (an.counts[c.name] ?? 0)), 0);
      check(mode, 'stage slider shows the template (another mesh on screen)', /template/i.test(stageName) && moved > 0.1 * an.coloured, `"${stageName.trim()}", per-part pixel change ${moved} of ${an.coloured} coloured px`);
      await setStage('last');

    });

    // ---- Cancel: a reconstruction stopped mid-way; the page at once usable, the mesh shown
    // before still there, then a new reconstruction that gives the native mesh again
    if (rec?.state === 'done' && native.heart) await section(mode, 'cancel section', async () => {
      const before = await page.evaluate(() => {
        window.__e2eShown = window.printmeshApp.reconstruction;
        window.__e2eWorker = window.printmeshApp.worker;
        document.getElementById('cancel').addEventListener('click', () => { window.__e2eCancelAt = performance.now(); }, { capture: true, once: true });
        return window.printmeshApp.stats?.total_seconds;
      });
      await hookWorkers(page);
      const k = await stateCount(page);
      await startGapTimer(page);
      await page.click('#reconstruct');
      // Mid-way: once a step after loading the model runs.
      await page.waitForSelector('#progress li.step.running:not([data-step="load model"])', { timeout: STEP_TIMEOUT_MS });
      const step = await page.getAttribute('#progress li.step.running', 'data-step').catch(() => null);
      await page.click('#cancel', { timeout: 5000 });
      const c = await waitTerminal(page, k, ['done', 'ready', 'error'], 10_000);
      const gap = await stopGapTimer(page);
      const after = await page.evaluate(() => {
        const usable = !document.getElementById('reconstruct').disabled && !document.getElementById('load-phantom').disabled;
        const settled = window.__e2eStates.at(-1);
        return {
          usable,
          ms: settled.t - window.__e2eCancelAt,
          sameMesh: window.printmeshApp.reconstruction === window.__e2eShown,
          total: window.printmeshApp.stats?.total_seconds,
          newWorker: !!window.printmeshApp.worker && window.printmeshApp.worker !== window.__e2eWorker,
          cancelled: document.querySelectorAll('#progress li.step.cancelled').length,
          note: document.querySelector('#progress li.note')?.textContent ?? '',
          cancelEnabled: !document.getElementById('cancel').disabled,
        };
      });
      const e = await errorText(page);
      info(mode, `cancel: clicked during "${step}"; ${c.sequence.join(' → ')}; usable after ${fmt(after.ms, 0)} ms; note "${after.note}"; longest timer gap ${fmt(gap.maxGapMs, 0)} ms`);
      check(mode, 'Cancel mid-way: back to "done" within 2 s, controls usable, Cancel disabled, no error', c.state === 'done' && after.usable && !after.cancelEnabled && after.ms < 2000 && !e.visible, `state ${c.state} ${fmt(after.ms, 0)} ms after the click (during "${step}"), usable ${after.usable}, Cancel enabled ${after.cancelEnabled}, #error ${e.visible ? `"${e.text}"` : 'hidden'}`);
      check(mode, 'Cancel: a clear "cancelled" status (the step marked cancelled, a note)', after.cancelled === 1 && /cancelled/i.test(after.note), `${after.cancelled} step(s) .cancelled, note "${after.note}"`);
      check(mode, 'Cancel: the mesh shown before stays shown (same reconstruction and stats), the worker replaced', after.sameMesh && after.total === before && after.newWorker, `same reconstruction ${after.sameMesh}, total_seconds ${after.total} (before ${before}), new worker ${after.newWorker}`);
      const shot = await analyseScreenshot(page, await page.locator('#viewer').screenshot({ timeout: 60_000 }), []);
      check(mode, 'Cancel: the 3D view still shows the mesh', shot.differ / shot.total > 0.05, `${fmt((100 * shot.differ) / shot.total, 1)} % of pixels differ from the background`);

      // Again, to the end: the native mesh.
      const r = await reconstruct(page);
      const s = (await appSnapshot(page))?.stats;
      const er = await errorText(page);
      if (!check(mode, 'after Cancel: a new reconstruction of the heart runs to "done"', r.state === 'done' && s, `${r.sequence.join(' → ')} in ${fmt(r.seconds, 1)} s${r.state === 'done' ? '' : `: ${er.text}`}`)) return;
      info(mode, `after Cancel: longest timer gap ${fmt(r.maxGapMs, 0)} ms (ending during "${r.gapWhen}")`);
      if (mode === 'webgpu') {
        const pipelines = await computePipelines(page);
        check(mode, 'after Cancel: it ran on WebGPU in the new worker (stats.backend "webgpu", compute pipelines created there)', s.backend === 'webgpu' && pipelines > 0, `stats.backend ${s.backend}, ${pipelines} compute pipelines in the live workers`);
      }
      await checkGlbMatchesNative(page, mode, modeOut, 'page_heart_after_cancel.glb', native.heart, 'after Cancel', 'native (structure exact, positions within tolerance)');
    });

    // ---- corrupt files: readable error, not stuck
    await section(mode, 'corrupt-file section', async () => {
      const corrupt = ctx.phantomGz.subarray(0, 100);
      const bad = [
        { name: 'corrupt.nii.gz', mimeType: 'application/gzip', buffer: corrupt, expect: /truncated/i, what: 'a truncated .nii.gz' },
        { name: 'noise.nii', mimeType: 'application/octet-stream', buffer: randomBytes(4096), expect: /not a NIfTI|sizeof_hdr/i, what: 'random bytes' },
        { name: 'huge.nii', mimeType: 'application/octet-stream', buffer: hugeNiftiHeader(), expect: /more than the \d+ MB the page handles \(printmesh::limits::MAX_WEB_VOLUME_BYTES\)/, kind: /InputTooLarge/, what: 'a header claiming 2048³ float32 voxels (32 GiB)' },
      ];
      for (const f of bad) {
        const k = await stateCount(page);
        await page.setInputFiles('#volume-file', { name: f.name, mimeType: f.mimeType, buffer: f.buffer });
        let res;
        try {
          res = await waitTerminal(page, k, ['ready', 'done', 'error'], 60_000);
        } catch (e) {
          check(mode, `${f.name}: error state`, false, String(e.message));
          continue;
        }
        await page.locator('#error').waitFor({ state: 'visible', timeout: 5000 }).catch(() => {});
        const err = await errorText(page);
        info(mode, `${f.name} (${f.what}) → "${err.text}"`);
        check(mode, `${f.name}: state "error", #error visible`, res.state === 'error' && err.visible, `${res.sequence.join(' → ')}, visible ${err.visible}`);
        const kind = f.kind ?? /VolumeError/;
        check(mode, `${f.name}: message is ${kind.source} + NIfTI + ${f.expect.source}`, kind.test(err.text) && /NIfTI/i.test(err.text) && f.expect.test(err.text) && !/panic|unreachable|RuntimeError/i.test(err.text), `"${err.text}"`);
        const cur = await currentState(page);
        const enabled = await page.locator('#load-phantom').isEnabled().catch(() => false);
        check(mode, `${f.name}: not stuck (state settles, controls enabled)`, !BUSY.includes(cur) && enabled, `state ${cur}, #load-phantom enabled ${enabled}`);
      }

      // A MetaImage header without its data file: the message names the missing file.
      if (existsSync(ctx.mhdPath)) {
        const k = await stateCount(page);
        await page.setInputFiles('#volume-file', ctx.mhdPath);
        const res = await waitTerminal(page, k, ['ready', 'done', 'error'], 60_000).catch((e) => ({ state: String(e.message), sequence: [] }));
        const err = await errorText(page);
        info(mode, `heart_1.mhd alone → "${err.text}"`);
        check(mode, 'heart_1.mhd alone: error naming heart_1.raw and asking for both files', res.state === 'error' && /VolumeError/.test(err.text) && /heart_1\.raw/.test(err.text) && /both files/.test(err.text), `"${err.text}"`);
      }

    });

    // A failure that came quickly also counts as fast: the follow-up runs then show whether
    // the page recovers from it.
    const fast = rec && rec.seconds < FAST_ENOUGH_S;
    const runExtra = FULL || mode === 'cpu' || !MODES.includes('cpu') || fast;
    if (!runExtra) info(mode, `skipping the recovery and real-file reconstructions in this mode (heart ${rec ? `took ${fmt(rec.seconds, 0)} s >= ${FAST_ENOUGH_S} s` : 'did not run'}; the cpu mode runs them; E2E_FULL=1 forces them)`);
    // Responsiveness is asserted on the largest scan a mode reconstructs: the DICOM series
    // (its section), else the heart phantom. (On SwiftShader the WebGPU "GPU" computes on the
    // same two cores, so the heart's compute steps there can starve even an idle page.)
    if (rec?.state === 'done' && !(runExtra && ctx.native.dicom)) checkResponsive(mode, 'the heart phantom (the largest scan of this mode)', rec);

    // ---- still works after the errors: the hippocampus phantom
    if (runExtra) await section(mode, 'recovery section', async () => {
      const l2 = await loadPhantom(page, 'hippocampus', 1000);
      const r2 = l2.state === 'error' ? l2 : await reconstruct(page);
      const s2 = (await appSnapshot(page))?.stats;
      const e2 = await errorText(page);
      check(mode, 'after the errors: hippocampus phantom reconstructs', r2.state === 'done' && s2?.organ === 'hippocampus', `${l2.sequence.join(' → ')}; ${r2.sequence.join(' → ')} in ${fmt(r2.seconds, 1)} s${r2.state === 'error' ? `: ${e2.text}` : ''}`);
      if (r2.state === 'done' && s2 && native.hippocampus) {
        const wantNames = native.hippocampus.nodes.map((nd) => nd.name);
        const gotNames = (s2.classes ?? []).filter((c) => c.faces > 0).map((c) => c.name);
        check(mode, 'hippocampus classes = native', canonical(wantNames) === canonical(gotNames), gotNames.join(', '));
        const [okF, detF] = classFacesMatch(s2, native.hippocampus);
        check(mode, 'hippocampus faces per class = native', okF, detF);
        check(mode, '#error cleared after the successful run', !e2.visible, e2.visible ? `still shows "${e2.text}"` : '');
      }
    });

    // ---- "Smooth away self-intersections": a phantom whose raw mesh folds (the heart's no
    // longer does: results/heart/mr_mix), reconstructed without and then with the box checked
    if (runExtra) await section(mode, 'untangle section', async () => {
      const l = await loadPhantom(page, 'lungs', 1008);
      const r0 = l.state === 'error' ? l : await reconstruct(page);
      const raw = (await appSnapshot(page))?.stats?.self_intersections;
      check(mode, 'untangle: lungs 1008 folds without it (the case the check needs)', r0.state === 'done' && raw > 0, `${r0.sequence.join(' → ')}; ${raw} self-intersecting pairs`);
      if (!(raw > 0)) return;
      await page.check('#untangle');
      const r = await reconstruct(page);
      await page.uncheck('#untangle');
      const s = (await appSnapshot(page))?.stats;
      check(mode, 'untangle: reconstruct lungs 1008 with the box checked', r.state === 'done' && s?.untangle, `${r.sequence.join(' → ')}`);
      if (!s?.untangle) return;
      const shown = await page.locator('#metric-untangle').textContent().catch(() => '');
      check(mode, 'untangle: the raw mesh\'s crossing pairs, smoothed to 0 (stats and #metrics)', s.untangle.before === raw && s.untangle.after === 0 && s.self_intersections === 0 && s.untangle.moved_vertices > 0 && shown.includes('→ 0'), `${raw} pairs in the raw mesh; untangle ${JSON.stringify(s.untangle)}; "${shown.trim()}"`);
      check(mode, 'untangle: a step of its own in the timings', (s.timings ?? []).some((t) => t.step === 'untangle'), (s.timings ?? []).map((t) => t.step).join(', '));
    });

    // ---- "Fit the mesh to the network's probabilities": the same phantom without and with
    // the box checked (the page's default); the fitted mesh overlaps the truth better and
    // keeps the guarantees
    if (runExtra) await section(mode, 'fit section', async () => {
      const l = await loadPhantom(page, 'heart', 1003);
      const r0 = l.state === 'error' ? l : await reconstruct(page);
      const s0 = (await appSnapshot(page))?.stats;
      const meanDice = (s) => { const d = (s?.dice ?? []).map((p) => p.mesh); return d.length ? d.reduce((a, b) => a + b, 0) / d.length : NaN; };
      check(mode, 'fit: heart 1003 reconstructs without it', r0.state === 'done' && !s0?.fit && Number.isFinite(meanDice(s0)), `${r0.sequence.join(' → ')}; fit ${JSON.stringify(s0?.fit)}`);
      await page.check('#fit');
      const r = await reconstruct(page);
      await page.uncheck('#fit');
      const s = (await appSnapshot(page))?.stats;
      check(mode, 'fit: reconstruct heart 1003 with the box checked', r.state === 'done' && s?.fit?.kept === true, `${r.sequence.join(' → ')}; ${JSON.stringify(s?.fit)}`);
      if (!s?.fit) return;
      check(mode, 'fit: mean Dice of the mesh up by more than 0.02, no self-intersection, watertight', meanDice(s) > meanDice(s0) + 0.02 && s.self_intersections === 0 && s.watertight, `Dice ${fmt(meanDice(s0), 3)} → ${fmt(meanDice(s), 3)}; ${s.self_intersections} pairs`);
      check(mode, 'fit: the same faces per class as without it', JSON.stringify((s.classes ?? []).map((c) => c.faces)) === JSON.stringify((s0.classes ?? []).map((c) => c.faces)), '');
      const shown = await page.locator('#metric-fit').textContent().catch(() => '');
      check(mode, 'fit: a step of its own in the timings, and shown in #metrics', (s.timings ?? []).some((t) => t.step === 'fit') && shown.includes('vertices moved'), `${(s.timings ?? []).map((t) => t.step).join(', ')}; "${shown.trim()}"`);
    });

    // ---- a side of a head that holds two hippocampi: the picker shows for the hippocampus
    // only, stands aside while a region is given, and gives the CLI's --side mesh
    if (runExtra && ctx.native.sides?.right) await section(mode, 'side section', async () => {
      await page.fill('#roi', '');
      const l = await loadFile(page, ctx.twoPath);
      if (!check(mode, 'side: load two_hippocampi.nii.gz', l.state !== 'error', l.sequence.join(' → '))) return;
      await page.selectOption('#organ-select', 'heart');
      const heartHidden = await page.isHidden('#side-field');
      await page.selectOption('#organ-select', 'hippocampus');
      const shown = await page.isVisible('#side-field');
      await page.fill('#roi', '1,2,3,40,50,60');
      const asideWithRegion = await page.isDisabled('#side-select');
      await page.fill('#roi', '');
      const backWithout = await page.isEnabled('#side-select');
      check(mode, 'side: the picker is hidden for the heart, shown for the hippocampus, and disabled while a region is typed', heartHidden && shown && asideWithRegion && backWithout, `heart hidden ${heartHidden}, hippocampus shown ${shown}, disabled with a region ${asideWithRegion}, enabled after ${backWithout}`);
      await page.selectOption('#side-select', 'right');
      const r = await reconstruct(page);
      const e = await errorText(page);
      if (check(mode, 'side: reconstruct the patient\'s right hippocampus', r.state === 'done', `${r.sequence.join(' → ')} in ${fmt(r.seconds, 1)} s${r.state === 'done' ? '' : `: ${e.text}`}`)) {
        await checkGlbMatchesNative(page, mode, modeOut, 'page_side_right.glb', ctx.native.sides.right, 'side', 'native reconstruct --side right');
      }
      await page.selectOption('#side-select', '');
    });

    // ---- "not found": the slice views show what the network marked instead
    if (runExtra && ctx.headPath) await section(mode, 'not-found section', async () => {
      const l = await loadFile(page, ctx.headPath);
      if (!check(mode, 'not found: load a hippocampus inside a whole head', l.state !== 'error', l.sequence.join(' → '))) return;
      const colourful = async () => (await page.evaluate(() => [0, 1, 2].map((i) => {
        const c = document.getElementById(`slice-${i}`);
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let n = 0;
        // The scan alone is grey (r = g = b); the marks' magenta is not.
        for (let p = 0; p < d.length; p += 4) if (d[p] - d[p + 1] > 60 && d[p + 2] - d[p + 1] > 60) n++;
        return n;
      }))).reduce((a, b) => a + b, 0);
      const before = await colourful();
      await page.selectOption('#organ-select', 'hippocampus');
      const r = await reconstruct(page);
      const e = await errorText(page);
      check(mode, 'not found: the run fails, saying so and where the marks are', r.state === 'error' && e.text.includes('was not found') && e.text.includes('marked instead'), `${r.sequence.join(' → ')}: "${e.text}"`);
      const marked = await page.evaluate(() => !!window.printmeshApp.marked);
      await page.waitForTimeout(300);
      const shown = await colourful();
      const segEnabled = await page.isEnabled('#slice-seg');
      let hidden = -1;
      if (segEnabled) {
        await page.uncheck('#slice-seg');
        await page.waitForTimeout(300);
        hidden = await colourful();
        await page.check('#slice-seg');
      }
      check(mode, 'not found: the slice views show the marks, and the overlay box hides them', marked && before === 0 && shown > 100 && hidden === 0, `marked ${marked}; magenta px before ${before}, after ${shown}, overlay off ${hidden}`);
    });

    // ---- a real NIfTI through the real reader
    if (runExtra) await section(mode, 'real-file section', async () => {
      const l3 = await loadFile(page, ctx.phantomPath);
      const e3 = await errorText(page);
      check(mode, `load ${ctx.phantomName} via #volume-file`, l3.state !== 'error', `${l3.sequence.join(' → ')} in ${fmt(l3.seconds, 2)} s${l3.state === 'error' ? `: ${e3.text}` : ''}`);
      if (l3.state !== 'error') {
        await page.selectOption('#organ-select', 'heart');
        const r3 = await reconstruct(page);
        const s3 = (await appSnapshot(page))?.stats;
        const e3b = await errorText(page);
        check(mode, 'reconstruct the file with organ heart', r3.state === 'done' && s3?.organ === 'heart', `${r3.sequence.join(' → ')} in ${fmt(r3.seconds, 1)} s${r3.state === 'done' ? `, scan ${s3?.scan?.name} ${canonical(s3?.scan?.dims)}` : `: ${e3b.text}`}`);
        if (r3.state === 'done' && s3 && native.file) {
          const [okF, detF] = classFacesMatch(s3, native.file);
          check(mode, 'file: faces per class = the heart template (native CLI, same file)', okF, detF);
          await checkGlbMatchesNative(page, mode, modeOut, 'page_file.glb', native.file, 'file', 'native (structure exact, positions within tolerance)');
        }
      }
    });

    // ---- a region drawn on the slice views, then reconstructed inside it
    if (runExtra && ctx.region && native.lpsRoi) await section(mode, 'region section', () => regionSection(page, mode, ctx, modeOut));

    // ---- a scan unlike the training data: the page shows the CLI's warnings
    if (mode === 'cpu' && ctx.thickWarnings?.length) await section(mode, 'scan warnings section', async () => {
      await page.fill('#roi', '');
      const l = await loadFile(page, ctx.thickPath);
      if (!check(mode, 'warnings: load heart_1_thick.nii.gz', l.state !== 'error', l.sequence.join(' → '))) return;
      await page.selectOption('#organ-select', 'heart');
      const r = await reconstruct(page);
      const stats = await page.evaluate(() => window.printmeshApp.stats);
      const notes = await page.locator('#progress li.note').allTextContents();
      const shown = ctx.thickWarnings.every((w) => notes.some((n) => n.includes(w)));
      check(mode, 'warnings: the page shows the CLI\'s warning for thick slices (stats.warnings, a note under the steps)', r.state === 'done' && JSON.stringify(stats?.warnings) === JSON.stringify(ctx.thickWarnings) && shown, `stats.warnings ${JSON.stringify(stats?.warnings)}; notes ${JSON.stringify(notes)}`);
    });

    // ---- the organ not found: the page says so, with the CLI's warnings
    if (mode === 'cpu' && ctx.notFoundWarnings?.length) await section(mode, 'organ not found section', async () => {
      await page.fill('#roi', '');
      await page.selectOption('#phantom-select', 'hippocampus');
      await page.fill('#phantom-seed', '1000');
      const k = await stateCount(page);
      await page.click('#load-phantom');
      const l = await waitTerminal(page, k, ['ready', 'done', 'error'], STEP_TIMEOUT_MS);
      if (!check(mode, 'not found: load the hippocampus phantom 1000', l.state !== 'error', l.sequence.join(' → '))) return;
      await page.selectOption('#organ-select', 'heart');
      const r = await reconstruct(page);
      const e = await errorText(page);
      const notes = await page.locator('#progress li.note').allTextContents();
      const shown = ctx.notFoundWarnings.every((w) => notes.some((n) => n.includes(w)));
      check(mode, 'not found: the page names the error and shows the CLI\'s warnings under the steps', r.state === 'error' && /the heart was not found/.test(e.text) && shown, `${r.state}: "${e.text}"; notes ${JSON.stringify(notes)}`);
      await page.selectOption('#phantom-select', 'heart');
    });

    // ---- a DICOM series as a .zip: read as its folder, the mesh as the folder's native one
    if (runExtra && ctx.native.dicom && existsSync(ctx.dicomZip ?? '')) await section(mode, 'DICOM zip section', async () => {
      await page.fill('#roi', '');
      const l = await loadFile(page, ctx.dicomZip);
      const e = await errorText(page);
      const infoZ = await page.locator('#volume-info').textContent().catch(() => '');
      if (!check(mode, 'open patient27.zip (the DICOM folder zipped) via #volume-file', l.state !== 'error' && /DICOM MRI? series/.test(infoZ) && /510×640×83 voxels/.test(infoZ), `${l.sequence.join(' → ')}: "${l.state === 'error' ? e.text : infoZ}"`)) return;
      await page.selectOption('#organ-select', 'heart');
      const r = await reconstruct(page);
      if (!check(mode, 'reconstruct the zipped DICOM series with organ heart', r.state === 'done', `${r.sequence.join(' → ')} in ${fmt(r.seconds, 1)} s`)) return;
      await checkGlbMatchesNative(page, mode, modeOut, 'page_dicom_zip.glb', ctx.native.dicom, 'DICOM zip', 'native reconstruction of the folder');
    });

    // ---- a DICOM folder of two series: the picker offers both, and reads the one chosen
    if (runExtra && ctx.scoutShape) await section(mode, 'DICOM series picker section', async () => {
      const k = await stateCount(page);
      await page.setInputFiles('#volume-folder', ctx.seriesDir);
      const l = await waitTerminal(page, k, ['ready', 'done', 'error'], STEP_TIMEOUT_MS);
      const info1 = await page.locator('#volume-info').textContent().catch(() => '');
      const picker = await page.evaluate(() => {
        const sel = document.getElementById('series-select');
        return { hidden: document.getElementById('series-field').hidden, value: sel.value, options: [...sel.options].map((o) => ({ value: o.value, label: o.textContent })) };
      });
      const offered = picker.options.map((o) => o.value).sort().join(',') === ['', SCOUT_UID].sort().join(',');
      if (!check(mode, 'series picker: a two-series folder reads the largest and offers both', l.state !== 'error' && !picker.hidden && offered && picker.value === '' && /510×640×80 voxels/.test(info1) && /largest of 2 series/.test(info1), `${l.state}; ${JSON.stringify(picker)}; "${info1}"`)) return;
      const k2 = await stateCount(page);
      await page.selectOption('#series-select', SCOUT_UID);
      const l2 = await waitTerminal(page, k2, ['ready', 'done', 'error'], STEP_TIMEOUT_MS);
      const info2 = await page.locator('#volume-info').textContent().catch(() => '');
      const dims = await page.evaluate(() => [...window.printmeshApp.volume.dims()].join(' × '));
      check(mode, 'series picker: the chosen series is the one the CLI reads with --series', l2.state !== 'error' && dims === ctx.scoutShape && /510×640×3 voxels/.test(info2), `${l2.state}; dims ${dims} (CLI ${ctx.scoutShape}); "${info2}"`);
    });

    // ---- a MetaImage pair (.mhd + .raw, picked together) through the real reader
    if (runExtra && existsSync(ctx.mhdPath)) await section(mode, 'MetaImage and NRRD pair section', async () => {
      if (existsSync(ctx.nhdrPath)) {
        // The detached NRRD pair, data file first: the header is found by its extension.
        const kn = await stateCount(page);
        await page.setInputFiles('#volume-file', [ctx.nrrdDataPath, ctx.nhdrPath]);
        const ln = await waitTerminal(page, kn, ['ready', 'done', 'error'], STEP_TIMEOUT_MS);
        const en = await errorText(page);
        const infoN = await page.locator('#volume-info').textContent().catch(() => '');
        check(mode, 'load heart_1.raw.gz + heart_1.nhdr together (detached NRRD)', ln.state !== 'error' && /96×96×96/.test(infoN) && /NRRD/.test(infoN), `${ln.sequence.join(' → ')}: "${ln.state === 'error' ? en.text : infoN}"`);
      }
      const k = await stateCount(page);
      await page.setInputFiles('#volume-file', [ctx.mhdPath, ctx.rawPath]);
      const l4 = await waitTerminal(page, k, ['ready', 'done', 'error'], STEP_TIMEOUT_MS);
      const e4 = await errorText(page);
      const info4 = await page.locator('#volume-info').textContent().catch(() => '');
      check(mode, 'load heart_1.mhd + heart_1.raw together', l4.state !== 'error' && /96×96×96/.test(info4) && /MetaImage/i.test(info4), `${l4.sequence.join(' → ')}: "${l4.state === 'error' ? e4.text : info4}"`);
      if (l4.state === 'error') return;
      await page.selectOption('#organ-select', 'heart');
      const r4 = await reconstruct(page);
      const e4b = await errorText(page);
      if (!check(mode, 'reconstruct the MetaImage pair with organ heart', r4.state === 'done', `${r4.sequence.join(' → ')} in ${fmt(r4.seconds, 1)} s${r4.state === 'done' ? '' : `: ${e4b.text}`}`)) return;
      if (!native.file) return;
      // Same voxels and geometry as the NIfTI (ITK writes the offset with 17 digits), so the
      // mesh is the native one of the NIfTI within the usual tolerance.
      await checkGlbMatchesNative(page, mode, modeOut, 'page_mhd.glb', native.file, 'MetaImage pair', 'native reconstruction of the same phantom as NIfTI');
    });

    // ---- a DICOM series, chosen as a folder (one file per slice), through the real reader
    if (runExtra && ctx.native.dicom) await section(mode, 'DICOM folder section', async () => {
      const k = await stateCount(page);
      await page.setInputFiles('#volume-folder', ctx.dicomDir);
      const l = await waitTerminal(page, k, ['ready', 'done', 'error'], STEP_TIMEOUT_MS);
      const e = await errorText(page);
      const infoD = await page.locator('#volume-info').textContent().catch(() => '');
      if (!check(mode, 'load the DICOM folder patient27 via #volume-folder', l.state !== 'error' && /DICOM MRI? series/.test(infoD) && /510×640×83 voxels/.test(infoD), `${l.sequence.join(' → ')} in ${fmt(l.seconds, 1)} s: "${l.state === 'error' ? e.text : infoD}"`)) return;
      // The series is 83 sagittal slices (../shared/DATA.md): the view along the axis of 83
      // slices is the sagittal one, and every plane is shown as a RAS scan shows it (anterior
      // right and superior up on the sagittal view; the patient's right on the right).
      const views = await sliceViews(page);
      const counts = await page.evaluate(() => [0, 1, 2].map((i) => Number(document.getElementById(`slice-index-${i}`).max) + 1));
      const lettered = views.map((v) => `${v.caption.split(' ')[0]} ${v.left}${v.right}${v.bottom}${v.top}`);
      const sag = lettered[counts.indexOf(83)];
      check(mode, 'slice views of the sagittal DICOM series: the 83-slice view is Sagittal, and every plane is shown as on a RAS scan',
        sag === 'Sagittal PAIS' && [...lettered].sort().join(', ') === 'Axial LRPA, Coronal LRIS, Sagittal PAIS',
        `${views.map((v, i) => `${counts[i]} slices: ${lettered[i]}`).join('; ')}`);
      await page.selectOption('#organ-select', 'heart');
      const r = await reconstruct(page);
      const eb = await errorText(page);
      if (!check(mode, 'reconstruct the DICOM series with organ heart', r.state === 'done', `${r.sequence.join(' → ')} in ${fmt(r.seconds, 1)} s${r.state === 'done' ? '' : `: ${eb.text}`}`)) return;
      summary.dicomGapMs = r.maxGapMs;
      if (mode === 'webgpu') await checkGpuLimits(page, mode, 'DICOM series 510×640×83', modeOut, 'gpu_calls_dicom.json');
      checkResponsive(mode, 'the DICOM series (510×640×83, the largest scan here)', r);
      await checkGlbMatchesNative(page, mode, modeOut, 'page_dicom.glb', ctx.native.dicom, 'DICOM', 'native reconstruction of the same folder');
      if (!ctx.native.dicomRoi) return;
      // The region typed into the page: the same box as the command line's --roi.
      await page.fill('#roi', ctx.dicomRoi);
      const rr = await reconstruct(page);
      const er = await errorText(page);
      if (!check(mode, `reconstruct the DICOM series inside the region ${ctx.dicomRoi}`, rr.state === 'done', `${rr.sequence.join(' → ')} in ${fmt(rr.seconds, 1)} s${rr.state === 'done' ? '' : `: ${er.text}`}`)) return;
      await checkGlbMatchesNative(page, mode, modeOut, 'page_dicom_roi.glb', ctx.native.dicomRoi, 'DICOM region', 'native reconstruct --roi');
      // A malformed region is refused with the box's own message, not a silent whole-scan run.
      await page.fill('#roi', '1,2,3');
      const rb = await reconstruct(page);
      const ebad = await errorText(page);
      check(mode, 'a malformed region is an Argument error naming the box format', rb.state === 'error' && /x0,y0,z0,x1,y1,z1/.test(ebad.text), `${rb.state}: ${ebad.text}`);
      await page.fill('#roi', '');
    });

    // ---- a lost WebGPU device: the compute device destroyed (as a driver reset or a GPU
    // process crash would lose it), then a reconstruction: it must run again on the CPU, say
    // so, and leave the page usable. Last, because the page stays on the CPU afterwards.
    if (mode === 'webgpu') await section(mode, 'lost device section', async () => {
      if ((await appSnapshot(page))?.backend !== 'webgpu') {
        check(mode, 'lost device: the page is on WebGPU before the device is lost', false, `backend ${(await appSnapshot(page))?.backend}`);
        return;
      }
      const l = await loadPhantom(page, 'heart', 1000);
      if (!check(mode, 'lost device: load heart phantom 1000', l.state !== 'error', l.sequence.join(' → '))) return;
      const destroyed = (await everywhere(page, () => {
        const compute = self.__e2eGpu.devices.filter((d) => d.computePipelines > 0);
        for (const d of compute) d.device.destroy();
        return compute.length;
      })).reduce((a, b) => a + (b ?? 0), 0);
      if (!check(mode, 'lost device: the compute engine\'s GPUDevice destroyed', destroyed === 1, `${destroyed} devices with compute pipelines destroyed`)) return;
      const r = await reconstruct(page);
      const s = (await appSnapshot(page))?.stats;
      const e = await errorText(page);
      const text = ((await page.locator('#backend').textContent().catch(() => '')) || '').trim();
      const note = ((await page.locator('#progress li.note').first().textContent({ timeout: 2000 }).catch(() => '')) || '').trim();
      const enabled = await page.locator('#reconstruct').isEnabled().catch(() => false);
      info(mode, `lost device: ${r.sequence.join(' → ')} in ${fmt(r.seconds, 1)} s; #backend "${text}"; note "${note}"`);
      check(mode, 'lost device: the reconstruction runs again on the CPU and says so (#backend, a note), page usable', r.state === 'done' && s?.backend === 'cpu' && /^CPU \(wasm\) — WebGPU failed/.test(text) && /again on the CPU/i.test(note) && !e.visible && enabled, `state ${r.state}, stats.backend ${s?.backend}, #error ${e.visible ? `"${e.text}"` : 'hidden'}, #reconstruct enabled ${enabled}`);
      if (r.state === 'done' && s && native.heart) {
        const [okF, detF] = classFacesMatch(s, native.heart);
        check(mode, 'lost device: the CPU rerun\'s faces per class = native', okF, detF);
      }
    });

    await hygiene();

    // ---- the model cache: the page loaded again with the models' requests failing (offline)
    // must reconstruct from the Cache API, the same mesh as before. After the privacy
    // accounting (a reload makes its own startup requests).
    if (mode === 'cpu') await section(mode, 'model cache section', async () => {
      phase = 'warm';
      blockModels = true;
      const t1 = performance.now();
      await page.goto(target, { waitUntil: 'load', timeout: STARTUP_TIMEOUT_MS });
      await page.waitForFunction(() => ['ready', 'error', 'done'].includes(document.body?.dataset.state), null, { timeout: STARTUP_TIMEOUT_MS, polling: 200 });
      await page.uncheck('#fit');
      const warmS = (performance.now() - t1) / 1000;
      info(mode, `time to "ready": cold ${fmt(startS, 2)} s (fresh profile), warm ${fmt(warmS, 2)} s (the page loaded again)`);
      summary.readyCold = startS;
      summary.readyWarm = warmS;
      if (!check(mode, 'second load: the page starts (state "ready")', (await currentState(page)) === 'ready', `state ${await currentState(page)} after ${fmt(warmS, 2)} s`)) return;
      const l = await loadPhantom(page, 'heart', 1000);
      const r = l.state === 'error' ? l : await reconstruct(page);
      const e = await errorText(page);
      const models = await page.evaluate(() => window.printmeshApp?.models ?? {});
      const from = ['heart', 'heart_localiser'].map((n) => `${n}: ${models[n]?.source ?? 'not loaded'}`).join(', ');
      check(mode, 'second load, the models\' requests failing: the heart reconstructs with the models from the Cache API', r.state === 'done' && models.heart?.source === 'cache' && models.heart_localiser?.source === 'cache' && blockedModels.length >= 2, `${r.sequence.join(' → ')}${r.state === 'done' ? '' : `: ${e.text}`}; ${from}; ${blockedModels.length} model requests blocked`);
      if (r.state !== 'done' || !native.heart) return;
      await checkGlbMatchesNative(page, mode, modeOut, 'page_cached_models.glb', native.heart, 'cached models', 'native (structure exact, positions within tolerance)');
      blockModels = false;
    });
    return summary;
  } catch (e) {
    check(mode, 'mode ran to the end', false, `${e.name}: ${e.message.split('\n')[0]}`);
    return summary;
  } finally {
    if (ctx.consoleLogs?.[mode]?.length) {
      await writeFile(join(modeOut, 'console.log'), ctx.consoleLogs[mode].join('\n') + '\n').catch(() => {});
    }
    await closeBrowser(context, userDir);
    await rm(userDir, { recursive: true, force: true }).catch(() => {});
  }
}

// --------------------------------------------------------------------------------------------

async function main(ctx) {
  const out = process.env.E2E_OUT ? resolve(process.env.E2E_OUT) : await mkdtemp(join(tmpdir(), 'printmesh-e2e-'));
  await mkdir(out, { recursive: true });
  ctx.out = out;
  console.log(`printmesh browser e2e — output in ${out}`);
  console.log(`native CLI: ${BIN}; modes: ${MODES.join(', ')}`);

  for (const f of ['www/pkg/printmesh.js', 'www/app.js', 'index.html']) {
    if (!existsSync(join(REPO, f))) {
      check('setup', `${f} exists`, false, 'build the wasm (www/build.sh) / the page first');
      return;
    }
  }
  if (!check('setup', 'native CLI present', existsSync(BIN), BIN)) return;
  if (!(await bundleChecks())) return;

  // Native references: the heart phantom 1000, the hippocampus phantom 1000, and a NIfTI
  // written by the CLI (reconstructed natively too, for the real-file check). All of them the
  // decoder's own mesh (`--no-fit`), as the page's sections reconstruct with the fit unchecked.
  const NETWORK_MESH = ['--no-fit'];
  const nat = join(out, 'native');
  await mkdir(nat, { recursive: true });
  const heart = await run(BIN, ['reconstruct', ...NETWORK_MESH, '--phantom', 'heart:1000', ...PAGE_MODELS.heart, '-o', join(nat, 'native.glb'), '--force']);
  check('native', 'reconstruct --phantom heart:1000', heart.code === 0, `${fmt(heart.seconds, 2)} s${heart.code ? ': ' + heart.stderr.trim() : ''}`);
  if (heart.code === 0) ctx.native.heart = parseGlb(await readFile(join(nat, 'native.glb')));
  if (heart.code === 0) ctx.native.heartDice = parseCliDice(heart.stdout);
  // What the f16 rounding costs: the CLI's own embedded f32 models on the same phantom.
  const heart32 = await run(BIN, ['reconstruct', ...NETWORK_MESH, '--phantom', 'heart:1000', '-o', join(nat, 'native_f32.glb'), '--force']);
  if (heart.code === 0 && heart32.code === 0) {
    const cmp = compareGlbs(ctx.native.heart, parseGlb(await readFile(join(nat, 'native_f32.glb'))));
    // The CLI's validity report (components, each part closed / oriented / manifold / Euler,
    // walls shared, duplicated vertices, self-intersections, valid), volumes left out.
    const validity = (out) => out.split('\n').filter((l) => /\b(ok|FAIL)\b|connected components/.test(l)).map((l) => l.trim().replace(/\s+\d+\.\d+$/, ''));
    const [v16, v32] = [validity(heart.stdout), validity(heart32.stdout)];
    const same = v16.length > 5 && v16.join('|') === v32.join('|');
    check('native', 'f16 models (the page\'s) vs the embedded f32 ones, heart phantom 1000: same structure and validity report, vertices within 0.1 mm', cmp.structureOk && cmp.maxD < 0.1 && same, `max ${cmp.maxD.toExponential(3)} mm, mean ${cmp.meanD.toExponential(3)} mm; validity report ${same ? `the same (${v16.length} lines; ${v16.filter((l) => /self-intersecting|valid:/.test(l)).join(', ')})` : `differs: ${v16.filter((l, i) => l !== v32[i]).slice(0, 3).join(' | ')}`}`);
  } else {
    check('native', 'reconstruct --phantom heart:1000 with the embedded f32 models', false, heart32.stderr.trim());
  }
  const hip = await run(BIN, ['reconstruct', ...NETWORK_MESH, '--phantom', 'hippocampus:1000', ...PAGE_MODELS.hippocampus, '-o', join(nat, 'native_hippocampus.glb'), '--force']);
  check('native', 'reconstruct --phantom hippocampus:1000', hip.code === 0, `${fmt(hip.seconds, 2)} s${hip.code ? ': ' + hip.stderr.trim() : ''}`);
  if (hip.code === 0) ctx.native.hippocampus = parseGlb(await readFile(join(nat, 'native_hippocampus.glb')));
  const phDir = join(out, 'phantom');
  const ph = await run(BIN, ['phantom', '--organ', 'heart', '--seed', '1', '--count', '1', '-o', phDir, '--force']);
  ctx.phantomName = 'heart_1_image.nii.gz';
  ctx.phantomPath = join(phDir, ctx.phantomName);
  if (!check('native', 'phantom --organ heart --seed 1 (a real .nii.gz)', ph.code === 0 && existsSync(ctx.phantomPath), `${fmt(ph.seconds, 2)} s, ${(await readdir(phDir).catch(() => [])).join(' ')}`)) return;
  ctx.phantomGz = await readFile(ctx.phantomPath);
  // A hippocampus inside a phantom head whose localiser pass marks a region a fifth of a
  // hippocampus's size ("not found"; the page then shows what it marked).
  const head = await run(BIN, ['phantom', '--organ', 'hippocampus', '--seed', '1000', '--context', '3', '-o', phDir, '--force']);
  ctx.headPath = join(phDir, 'hippocampus_1000_image.nii.gz');
  if (!check('native', 'phantom --organ hippocampus --seed 1000 --context 3', head.code === 0 && existsSync(ctx.headPath), head.stderr.trim())) ctx.headPath = null;
  // Two hippocampi, one each side of a head's midline: the CLI's --side for each side, which
  // the page's side picker must match.
  const one = await run(BIN, ['phantom', '--organ', 'hippocampus', '--seed', '1004', '--grid', '96', '--context', '2.5', '--random-appearance', '0.3', '-o', phDir, '--force']);
  ctx.twoPath = join(phDir, 'two_hippocampi.nii.gz');
  const two = one.code === 0 ? await run('python3', ['-c', TWO_SIDES_PY, join(phDir, 'hippocampus_1004_image.nii.gz'), join(phDir, 'hippocampus_1004_label.nii.gz'), ctx.twoPath]) : one;
  try {
    ctx.two = two.code === 0 ? JSON.parse(two.stdout) : null;
  } catch {
    ctx.two = null;
  }
  if (check('native', 'nibabel writes a head with two hippocampi (phantom 1004 and its mirror image)', !!ctx.two, ctx.two ? `midline x ${fmt(ctx.two.seam_x, 1)} mm` : two.stderr.trim().split('\n').pop())) {
    ctx.native.sides = {};
    for (const side of ['left', 'right']) {
      const r = await run(BIN, ['reconstruct', ...NETWORK_MESH, ctx.twoPath, '--organ', 'hippocampus', ...PAGE_MODELS.hippocampus, '--side', side, '-o', join(nat, `native_side_${side}.glb`), '--force']);
      const glb = r.code === 0 ? parseGlb(await readFile(join(nat, `native_side_${side}.glb`))) : null;
      const x = glb ? meanX(glb) : NaN;
      // RAS: the patient's right is +x.
      const onSide = side === 'right' ? x > ctx.two.seam_x + 10 : x < ctx.two.seam_x - 10;
      if (check('native', `reconstruct two_hippocampi.nii.gz --side ${side}: the mesh lies on that side of the midline`, r.code === 0 && onSide, r.code ? r.stderr.trim() : `mesh mean x ${fmt(x, 1)} mm, midline ${fmt(ctx.two.seam_x, 1)} mm`)) ctx.native.sides[side] = glb;
    }
  }
  const file = await run(BIN, ['reconstruct', ...NETWORK_MESH, ctx.phantomPath, '--organ', 'heart', ...PAGE_MODELS.heart, '-o', join(nat, 'native_file.glb'), '--force']);
  check('native', `reconstruct ${ctx.phantomName} --organ heart`, file.code === 0, `${fmt(file.seconds, 2)} s`);
  if (file.code === 0) ctx.native.file = parseGlb(await readFile(join(nat, 'native_file.glb')));
  // A real DICOM series (the cardiac MR of cardiacmodelgenerator, tests/tools/fetch_test_data.sh):
  // the page reads its folder and must give the native mesh of the same folder.
  ctx.dicomDir = join(process.env.PRINTMESH_DATA || join(homedir(), '.cache', 'printmesh', 'data'), 'cardiacmodelgenerator-0.1.9', 'ExampleData', 'patient27');
  if (existsSync(ctx.dicomDir)) {
    const dcm = await run(BIN, ['reconstruct', ...NETWORK_MESH, ctx.dicomDir, '--organ', 'heart', ...PAGE_MODELS.heart, '-o', join(nat, 'native_dicom.glb'), '--force']);
    check('native', 'reconstruct the DICOM folder patient27 --organ heart', dcm.code === 0, `${fmt(dcm.seconds, 2)} s${dcm.code ? ': ' + dcm.stderr.trim() : ''}`);
    if (dcm.code === 0) ctx.native.dicom = parseGlb(await readFile(join(nat, 'native_dicom.glb')));
    // The heart's box (world mm) with a margin, as a user would type it into the page.
    ctx.dicomRoi = '-6.0,-136.9,-64.6,102.2,-48.3,54.3';
    const dcmRoi = await run(BIN, ['reconstruct', ...NETWORK_MESH, ctx.dicomDir, '--organ', 'heart', ...PAGE_MODELS.heart, '--roi', ctx.dicomRoi, '-o', join(nat, 'native_dicom_roi.glb'), '--force']);
    check('native', `reconstruct the DICOM folder with --roi ${ctx.dicomRoi}`, dcmRoi.code === 0, `${fmt(dcmRoi.seconds, 2)} s${dcmRoi.code ? ': ' + dcmRoi.stderr.trim() : ''}`);
    if (dcmRoi.code === 0) ctx.native.dicomRoi = parseGlb(await readFile(join(nat, 'native_dicom_roi.glb')));
    // The same folder holding two series, as an export with a scout beside the volume: its
    // last 3 files get a Series Instance UID of their own (the others have none). The CLI
    // refuses it listing both, and reads the chosen one; the page must offer both.
    ctx.seriesDir = join(out, 'dicom_two_series');
    await mkdir(ctx.seriesDir, { recursive: true });
    for (const name of await readdir(ctx.dicomDir)) {
      const bytes = await readFile(join(ctx.dicomDir, name));
      await writeFile(join(ctx.seriesDir, name), SCOUT_FILES.includes(name) ? withSeriesUid(bytes, SCOUT_UID) : bytes);
    }
    // The folder as a .zip (Python's zipfile, deflated, inside a subfolder), as a PACS
    // export gives it: the page must read it as the folder.
    ctx.dicomZip = join(out, 'patient27.zip');
    const zipped = await run('python3', ['-c', `import os, zipfile, sys
src = ${JSON.stringify(ctx.dicomDir)}
with zipfile.ZipFile(${JSON.stringify(ctx.dicomZip)}, 'w', zipfile.ZIP_DEFLATED) as z:
    for f in sorted(os.listdir(src)):
        z.write(os.path.join(src, f), 'patient27/' + f)`]);
    check('native', 'zipfile writes patient27.zip', zipped.code === 0 && existsSync(ctx.dicomZip), zipped.stderr.trim().split('\n').pop() ?? '');
    const both = await run(BIN, ['info', ctx.seriesDir]);
    check('native', 'printmesh info refuses the two-series folder, listing both', both.code !== 0 && both.stderr.includes(SCOUT_UID) && /80 slices of 510x640/.test(both.stderr), both.stderr.trim().split('\n').slice(0, 3).join(' | '));
    const scout = await run(BIN, ['info', ctx.seriesDir, '--series', SCOUT_UID]);
    ctx.scoutShape = scout.code === 0 ? /shape\s+(.*)/.exec(scout.stdout)?.[1]?.trim() : null;
    check('native', `printmesh info --series ${SCOUT_UID} reads the 3-slice series`, ctx.scoutShape === '510 × 640 × 3', ctx.scoutShape ?? scout.stderr.trim());
  } else {
    info('native', `no DICOM test series at ${ctx.dicomDir} (tests/tools/fetch_test_data.sh fetches it): the DICOM section is skipped`);
  }
  // A scan in which the heart model finds no heart (the hippocampus phantom: a 59 mm field of
  // view): the CLI's error and its `warning:` lines, which the page must show too.
  const notFound = await run(BIN, ['reconstruct', ...NETWORK_MESH, '--phantom', 'hippocampus:1000', '--organ', 'heart', ...PAGE_MODELS.heart, '-o', join(nat, 'native_not_found.glb'), '--force']);
  ctx.notFoundWarnings = notFound.stdout.split('\n').filter((l) => l.startsWith('warning: ')).map((l) => l.slice('warning: '.length));
  check('native', 'reconstruct --phantom hippocampus:1000 --organ heart: not found, with a warning', notFound.code !== 0 && /the heart was not found/.test(notFound.stderr) && ctx.notFoundWarnings.length >= 1, `${JSON.stringify(ctx.notFoundWarnings)}; ${notFound.stderr.trim().split('\n').pop()}`);
  // The same phantom as MetaImage .mhd + .raw, written by SimpleITK (an independent writer):
  // the page must read the pair dropped together, and name the .raw when given the .mhd alone.
  ctx.mhdPath = join(phDir, 'heart_1.mhd');
  ctx.rawPath = join(phDir, 'heart_1.raw');
  const itk = await run('python3', ['-c', `import SimpleITK as s; s.WriteImage(s.ReadImage(${JSON.stringify(ctx.phantomPath)}), ${JSON.stringify(ctx.mhdPath)})`]);
  check('native', 'SimpleITK writes the phantom as heart_1.mhd + heart_1.raw', itk.code === 0 && existsSync(ctx.mhdPath) && existsSync(ctx.rawPath), itk.code ? itk.stderr.trim().split('\n').pop() : '');
  ctx.nhdrPath = join(phDir, 'heart_1.nhdr');
  ctx.nrrdDataPath = join(phDir, 'heart_1.raw.gz');
  const itkN = await run('python3', ['-c', `import SimpleITK as s; s.WriteImage(s.ReadImage(${JSON.stringify(ctx.phantomPath)}), ${JSON.stringify(ctx.nhdrPath)}, useCompression=True)`]);
  check('native', 'SimpleITK writes the phantom as heart_1.nhdr + heart_1.raw.gz (detached NRRD)', itkN.code === 0 && existsSync(ctx.nhdrPath) && existsSync(ctx.nrrdDataPath), itkN.code ? itkN.stderr.trim().split('\n').pop() : '');
  // The region section's scan (the phantom stored LPS by nibabel), the box its drags select
  // (computed by nibabel from the file's affine) and the native mesh inside that box.
  ctx.lpsPath = join(phDir, 'heart_1_lps.nii.gz');
  const py = await run('python3', ['-c', REGION_PY, ctx.phantomPath, ctx.lpsPath, JSON.stringify(REGION_VOXELS.lo), JSON.stringify(REGION_VOXELS.hi)]);
  try {
    ctx.region = py.code === 0 ? JSON.parse(py.stdout) : null;
  } catch {
    ctx.region = null;
  }
  if (check('native', 'nibabel stores the phantom LPS and computes the drawn region\'s box', ctx.region?.codes === 'LPS', ctx.region ? `${ctx.region.codes} ${ctx.region.shape.join('×')}, region i ${REGION_VOXELS.lo[0]}..${REGION_VOXELS.hi[0]}, j ${REGION_VOXELS.lo[1]}..${REGION_VOXELS.hi[1]}, k ${REGION_VOXELS.lo[2]}..${REGION_VOXELS.hi[2]} → ${ctx.region.roi}` : py.stderr.trim().split('\n').pop())) {
    const lpsRoi = await run(BIN, ['reconstruct', ...NETWORK_MESH, ctx.lpsPath, '--organ', 'heart', ...PAGE_MODELS.heart, `--roi=${ctx.region.roi}`, '-o', join(nat, 'native_lps_roi.glb'), '--force']);
    check('native', `reconstruct heart_1_lps.nii.gz --roi=${ctx.region.roi}`, lpsRoi.code === 0, `${fmt(lpsRoi.seconds, 2)} s${lpsRoi.code ? ': ' + lpsRoi.stderr.trim() : ''}`);
    if (lpsRoi.code === 0) ctx.native.lpsRoi = parseGlb(await readFile(join(nat, 'native_lps_roi.glb')));
  }
  // A scan with slices far thicker than its pixels (the phantom's z spacing × 3: 7.6 mm against
  // 1.9 mm; header only, written by nibabel; × 3.5 and more the heart is no longer found): the CLI's `warning:` lines for it, which the page must show too.
  ctx.thickPath = join(phDir, 'heart_1_thick.nii.gz');
  const thick = await run('python3', ['-c', `import nibabel as nib, numpy as np
img = nib.load(${JSON.stringify(ctx.phantomPath)})
a = img.affine.copy(); a[:3, 2] *= 3
nib.save(nib.Nifti1Image(np.asarray(img.dataobj), a), ${JSON.stringify(ctx.thickPath)})`]);
  const thickRec = thick.code === 0
    ? await run(BIN, ['reconstruct', ...NETWORK_MESH, ctx.thickPath, '--organ', 'heart', ...PAGE_MODELS.heart, '-o', join(nat, 'native_thick.glb'), '--force'])
    : thick;
  ctx.thickWarnings = thickRec.code === 0
    ? thickRec.stdout.split('\n').filter((l) => l.startsWith('warning: ')).map((l) => l.slice('warning: '.length))
    : null;
  check('native', 'reconstruct heart_1_thick.nii.gz (z spacing × 3) warns about its slices', ctx.thickWarnings?.length === 1 && /slices are .* mm thick/.test(ctx.thickWarnings[0]), ctx.thickWarnings ? JSON.stringify(ctx.thickWarnings) : thickRec.stderr.trim().split('\n').pop());
  const nIssues = await validateGlb(await readFile(join(nat, 'native.glb')));
  check('native', 'glTF validator: native GLB has 0 errors', nIssues.numErrors === 0, `${nIssues.numErrors} errors, ${nIssues.numWarnings} warnings`);

  const server = await startServer({ port: 0 });
  ctx.closers.push(() => server.close());
  ctx.url = server.url;
  console.log(`server: ${server.url}`);
  for (const mode of MODES) {
    if (aborted) break;
    if (!['webgpu', 'cpu'].includes(mode)) {
      check('setup', `mode ${mode}`, false, 'unknown mode (webgpu, cpu)');
      continue;
    }
    console.log(`--- mode ${mode}`);
    ctx.summaries.push(await runMode(mode, ctx));
  }
}

const ctxRef = { closers: [], native: {}, summaries: [] };
let exitCode = 1;
// The global timeout: no new mode starts, the browsers and the server are closed (which makes
// whatever the main flow awaits fail fast, so it still prints its summary), and the process
// exits with 3 at the latest 30 s later.
let aborted = false;
const timer = setTimeout(async () => {
  aborted = true;
  check('global', `finished within ${GLOBAL_TIMEOUT_MS / 1000} s`, false, 'global timeout; closing the browser and the server');
  setTimeout(() => process.exit(3), 30_000);
  for (const c of ctxRef.closers.splice(0).reverse()) await Promise.race([c().catch(() => {}), sleep(15_000)]);
}, GLOBAL_TIMEOUT_MS);

try {
  const started = performance.now();
  await main(ctxRef).catch((e) => {
    check('global', 'test harness', false, e.stack || String(e));
  });
  console.log('--- summary');
  for (const s of ctxRef.summaries) {
    const a = s.adapter;
    console.log(
      `mode ${s.mode}: compute backend ${s.backend ?? '?'}${s.finalBackend && s.finalBackend !== s.backend ? ` (${s.finalBackend} at the end)` : ''}, graphics API ${s.graphicsApi ?? '?'}` +
        (s.mode === 'webgpu' ? (a?.available ? ` (WebGPU adapter: ${a.vendor}/${a.architecture})` : ` (no WebGPU adapter: ${a?.why ?? '?'})`) : '') +
        (s.heartBackend ? `, heart ran on ${s.heartBackend}` : '') +
        (s.heartSeconds !== undefined ? `, heart reconstruction ${s.heartState === 'done' ? '' : `FAILED (${s.heartState}) after `}${fmt(s.heartSeconds, 1)} s` : '') +
        (s.readyCold !== undefined ? `, time to "ready" cold ${fmt(s.readyCold, 2)} s, warm ${fmt(s.readyWarm, 2)} s` : ''),
    );
  }
  const failed = results.filter((r) => !r.ok);
  console.log(`${results.length - failed.length} passed, ${failed.length} failed (${fmt((performance.now() - started) / 1000, 1)} s)`);
  for (const f of failed) console.log(`  FAILED [${f.mode}] ${f.name}`);
  exitCode = aborted ? 3 : failed.length === 0 && results.length > 0 ? 0 : 1;
} finally {
  for (const c of ctxRef.closers.splice(0).reverse()) await c().catch(() => {});
  clearTimeout(timer);
}
process.exit(exitCode);

// The compute worker: reads scans, reconstructs and exports off the page's main thread, so
// that the page keeps repainting, orbiting the shown mesh and answering its Cancel button
// while a reconstruction runs (www/compute.js starts it, and terminates it to cancel).
// It runs its own instance of the wasm module (compiled once by the page, sent with `start`)
// and holds the compute engine — WebGPU where the worker has `navigator.gpu` (Chromium), else
// the CPU backend, by create_engine's rule (src/web/engine.rs) — and the last scan it read
// or was sent. What it sends back are transfer objects (www/API.md); its copies are freed.
// The messages are www/messages.js's.
import init, * as pm from './pkg/printmesh.js';
import { transferables } from './messages.js';
import { capturePanics, takePanic } from './panics.js';

let engine = null;
let scan = null; // { id, volume }: the scan this worker holds, under the page's id for it

// The shipped models are not in the wasm (it would be three times larger): each is a file of
// its own, www/models/NAME.safetensors (f16, made by www/build.sh), fetched from the same
// server the first time this worker's instance needs it and handed over with
// pm.set_shipped_model. Every download is also kept with the Cache API, so that a page opened
// again while the server cannot send the model (offline, stopped) still reconstructs.
// Network first (a conditional request: the server answers 304 when it has not changed), so
// a rebuilt model is never shadowed by an older copy in the cache.
const MODEL_CACHE = 'printmesh-models-v1';
const handedOver = new Set(); // the model names this instance holds

async function openModelCache() {
  try {
    return await self.caches.open(MODEL_CACHE);
  } catch {
    return null; // no Cache API here (not a secure context, or storage refused)
  }
}

/** Reads a response's body, reporting `(loaded, total)` bytes as they arrive. */
async function readBody(response, report) {
  const total = Number(response.headers.get('Content-Length')) || 0;
  if (!response.body) return new Uint8Array(await response.arrayBuffer());
  const reader = response.body.getReader();
  const chunks = [];
  let loaded = 0;
  for (;;) {
    const { done, value } = await reader.read();
    if (done) break;
    chunks.push(value);
    loaded += value.length;
    report(loaded, total);
  }
  const bytes = new Uint8Array(loaded);
  let at = 0;
  for (const c of chunks) {
    bytes.set(c, at);
    at += c.length;
  }
  return bytes;
}

/**
 * Hands the shipped model files of `organ` to this instance, fetching those it does not hold
 * yet; `report(info)` gets `{ name, source: "network" | "cache", loaded, total, done }`.
 */
async function ensureShippedModels(organ, report) {
  for (const name of pm.shipped_model_files(organ)) {
    if (handedOver.has(name)) continue;
    const url = new URL(`./models/${name}.safetensors`, import.meta.url).href;
    const cache = await openModelCache();
    let bytes = null;
    let source = 'network';
    let failure = null;
    const t0 = performance.now();
    try {
      const response = await fetch(url, { cache: 'no-cache', credentials: 'same-origin' });
      if (!response.ok) throw new Error(`HTTP ${response.status}`);
      bytes = await readBody(response, (loaded, total) => report({ name, source, loaded, total, done: false }));
      await cache?.put(url, new Response(bytes, { headers: { 'Content-Type': 'application/octet-stream' } })).catch(() => {});
    } catch (err) {
      failure = err;
      const cached = await cache?.match(url).catch(() => undefined);
      if (cached) {
        source = 'cache';
        bytes = new Uint8Array(await cached.arrayBuffer());
      }
    }
    if (!bytes) {
      const err = new Error(`the shipped ${organ} model could not be fetched from ${url} (${failure?.message ?? failure}) and is not in this browser's cache`);
      err.name = 'WeightsError';
      throw err;
    }
    pm.set_shipped_model(name, bytes);
    handedOver.add(name);
    report({ name, source, loaded: bytes.length, total: bytes.length, done: true, ms: performance.now() - t0 });
  }
}

function hold(id, volume) {
  scan?.volume.free();
  scan = { id, volume };
  return volume;
}

function held(id) {
  if (scan?.id !== id) {
    const err = new Error(`the compute worker does not hold scan ${id}`);
    err.name = 'ArgumentError';
    throw err;
  }
  return scan.volume;
}

const OPS = {
  async start({ module, backend }) {
    capturePanics();
    await init({ module_or_path: module });
    engine = await pm.create_engine(backend);
    return {
      backend: engine.backend(),
      requested: engine.requested(),
      detail: engine.detail(),
      adapter: engine.adapter() ?? null,
      softwareAdapter: engine.software_adapter() ?? null,
    };
  },

  // One file, a header with its data file, a DICOM series' files or a .zip of them (File objects: read here;
  // `series`: which series of a DICOM file set, by uid; null: the largest).
  async openFiles({ id, files, series = null }) {
    const names = files.map((f) => f.name);
    const bytes = [];
    for (const f of files) bytes.push(new Uint8Array(await f.arrayBuffer()));
    const volume = files.length === 1 && series == null ? pm.load_volume(names[0], bytes[0]) : pm.load_volume_files(names, bytes, series ?? undefined);
    return hold(id, volume).to_transfer();
  },

  phantom({ id, organ, seed }) {
    return hold(id, pm.phantom_volume(organ, seed)).to_transfer();
  },

  // The page's copy of its scan, for a worker that has none (a fresh one, after Cancel).
  putVolume({ id, volume }) {
    hold(id, pm.volume_from_transfer(volume));
    return null;
  },

  async reconstruct({ id, organ, weights, untangle, roi, fit, side }, progress) {
    if (!weights) await ensureShippedModels(organ, (model) => progress('download model', model));
    const rec = await pm.reconstruct(engine, held(id), organ, weights, (step) => progress(step), untangle, roi, fit, side);
    try {
      return rec.to_transfer();
    } finally {
      rec.free();
    }
  },

  exportMesh({ mesh, format }) {
    return pm.export_mesh(mesh, format);
  },

  exportSegmentation({ labels }) {
    return pm.segmentation_nifti(labels);
  },
};

async function run({ id, op, args }) {
  try {
    if (!Object.hasOwn(OPS, op)) throw new Error(`unknown request ${op}`);
    const value = await OPS[op](args, (step, model) => {
      self.postMessage(model ? { id, progress: String(step), model } : { id, progress: String(step) });
    });
    self.postMessage({ id, ok: true, value }, transferables(value));
  } catch (err) {
    const name = err?.name && err.name !== 'Error' ? err.name : 'Error';
    const panic = name === 'RuntimeError' ? takePanic() : null;
    const warnings = Array.isArray(err?.warnings) ? err.warnings.map(String) : null;
    // "Not found": what the network marked instead (one label per scan voxel), moved, not copied.
    const marks = err?.marks instanceof Uint16Array ? err.marks : null;
    self.postMessage({ id, ok: false, error: { name, message: String(err?.message ?? err), panic, warnings, marks } }, marks ? [marks.buffer] : []);
  }
}

// One request at a time, in order (a reconstruction's awaits must not let the next one in).
let queue = Promise.resolve();
self.addEventListener('message', (e) => {
  queue = queue.then(() => run(e.data));
});

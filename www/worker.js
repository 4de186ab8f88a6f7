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

  // One file, a header with its data file, or a DICOM series' files (File objects: read here).
  async openFiles({ id, files }) {
    const names = files.map((f) => f.name);
    const bytes = [];
    for (const f of files) bytes.push(new Uint8Array(await f.arrayBuffer()));
    const volume = files.length === 1 ? pm.load_volume(names[0], bytes[0]) : pm.load_volume_files(names, bytes);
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

  async reconstruct({ id, organ, weights, untangle, roi }, progress) {
    const rec = await pm.reconstruct(engine, held(id), organ, weights, progress, untangle, roi);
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
    const value = await OPS[op](args, (step) => {
      self.postMessage({ id, progress: String(step) });
    });
    self.postMessage({ id, ok: true, value }, transferables(value));
  } catch (err) {
    const name = err?.name && err.name !== 'Error' ? err.name : 'Error';
    const panic = name === 'RuntimeError' ? takePanic() : null;
    self.postMessage({ id, ok: false, error: { name, message: String(err?.message ?? err), panic } });
  }
}

// One request at a time, in order (a reconstruction's awaits must not let the next one in).
let queue = Promise.resolve();
self.addEventListener('message', (e) => {
  queue = queue.then(() => run(e.data));
});

// The page's handle on its compute worker (www/worker.js): starts it, sends it requests and
// turns the replies into promises, and replaces it. A worker inside a long wasm call can only
// be stopped by terminating it, so Cancel terminates it (at once, whatever step it is in) and
// starts a fresh one for what comes next; so does a wasm panic in it (its instance may be
// broken), a crash, and the switch to the CPU after WebGPU failed. The worker holds nothing
// the page cannot send again: the page keeps its own copy of the scan and of the shown
// reconstruction (www/app.js), and a fresh worker gets the scan when it needs it (`scanId`).
import { transferables } from './messages.js';
import { namedError } from './ui/errors.js';

const WORKER_URL = new URL('./worker.js', import.meta.url);

export class Compute {
  /**
   * `module`: the compiled wasm module (the page instantiates it too); `backend`: what
   * create_engine is asked for ("auto", "webgpu", "cpu"); `onEngine(info)`: called with each
   * new worker's engine ({ backend, requested, detail, adapter, softwareAdapter }).
   */
  constructor(module, backend, onEngine) {
    this.module = module;
    this.backend = backend;
    this.onEngine = onEngine;
    this.worker = null;
    this.engine = null; // the current worker's `start` request (its engine info)
    this.pending = new Map(); // request id → { resolve, reject, onProgress }
    this.nextId = 1;
    this.broken = false; // the worker panicked or crashed: the next request gets a fresh one
    this.scanId = null; // the page's id of the scan the worker holds
  }

  /**
   * Starts a worker on `backend` (terminating the current one, whose requests reject with
   * `reason`). Resolves to its engine info.
   */
  start(backend = this.backend, reason = namedError('WorkerError', 'the compute worker was replaced')) {
    this.#stop(reason);
    this.backend = backend;
    const worker = new Worker(WORKER_URL, { type: 'module', name: 'printmesh compute' });
    worker.addEventListener('message', (e) => this.#receive(e.data));
    worker.addEventListener('error', (e) => {
      // A script that did not load, or an error outside any request.
      e.preventDefault();
      this.#crashed(worker, e.message || 'its script could not be loaded');
    });
    worker.addEventListener('messageerror', () => this.#crashed(worker, 'a message could not be read'));
    this.worker = worker;
    const engine = this.#send('start', { module: this.module, backend });
    this.engine = engine;
    engine.then((info) => this.worker === worker && this.onEngine?.(info)).catch(() => {});
    return engine;
  }

  /** Stops what the worker does (its requests reject with a `Cancelled` error); starts a fresh one. */
  cancel() {
    this.start(this.backend, namedError('Cancelled', 'cancelled'));
  }

  /**
   * Runs `op` in the worker (www/worker.js) once its engine is up. `move`: the typed arrays
   * of `args` are transferred (unusable here afterwards), not copied; `onProgress(step, model)`: the
   * request's progress messages (`model`: a shipped model's download, www/worker.js).
   */
  async call(op, args, { move = false, onProgress = null } = {}) {
    if (!this.worker || this.broken) this.start();
    // The worker may be replaced while its engine starts: wait for the one that stays.
    for (let engine = null; engine !== this.engine;) {
      engine = this.engine;
      await engine;
    }
    return this.#send(op, args, move ? transferables(args) : [], onProgress);
  }

  #send(op, args, transfer = [], onProgress = null) {
    const id = this.nextId++;
    return new Promise((resolve, reject) => {
      this.pending.set(id, { resolve, reject, onProgress });
      this.worker.postMessage({ id, op, args }, transfer);
    });
  }

  #receive({ id, ok, value, error, progress, model }) {
    const p = this.pending.get(id);
    if (!p) return;
    if (progress !== undefined) {
      p.onProgress?.(progress, model);
      return;
    }
    this.pending.delete(id);
    if (ok) {
      p.resolve(value);
      return;
    }
    const err = namedError(error.name, error.message);
    err.panic = error.panic;
    // The scan warnings of a failed reconstruction (why the scan may not suit the model).
    err.warnings = error.warnings ?? null;
    // What a reconstruction that found no organ marked instead, one label per scan voxel.
    err.marks = error.marks ?? null;
    err.inWorker = true;
    if (error.name === 'RuntimeError') this.broken = true;
    p.reject(err);
  }

  #crashed(worker, why) {
    if (worker !== this.worker) return;
    this.broken = true;
    this.#rejectAll(namedError('WorkerError', `the compute worker stopped: ${why}`));
  }

  #stop(reason) {
    this.worker?.terminate();
    this.worker = null;
    this.broken = false;
    this.scanId = null;
    this.#rejectAll(reason);
  }

  #rejectAll(reason) {
    const pending = [...this.pending.values()];
    this.pending.clear();
    for (const p of pending) p.reject(reason);
  }
}

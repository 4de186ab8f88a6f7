// The error banner (#error, role="alert"): err.name as a short title, err.message as text.
import { byId } from './dom.js';
import { takePanic } from '../panics.js';

const TITLES = {
  VolumeError: 'Cannot read this scan',
  InputTooLarge: 'Input too large',
  WeightsError: 'Cannot use these weights',
  ReconstructError: 'Reconstruction failed',
  BackendError: 'Compute device failed',
  ViewerError: '3D view unavailable',
  ExportError: 'Export failed',
  ArgumentError: 'Invalid input',
  RuntimeError: 'Internal error (wasm)',
  WorkerError: 'Compute worker stopped',
};

/** Normalises anything thrown (Error, wasm-bindgen JsValue, string) to {name, message}. */
export function describeError(err) {
  if (err instanceof Error || (err && typeof err === 'object' && 'message' in err)) {
    const name = err.name && err.name !== 'Error' ? err.name : 'Error';
    let message = String(err.message || '').trim() || String(err);
    if (name === 'RuntimeError') {
      // The compute worker sends its panic's text with the error (and is replaced before the
      // next request); the page's own panics were logged here.
      const panic = err.inWorker ? err.panic : takePanic();
      if (panic) message = `${panic.split('\n').slice(0, 3).join(' ')} (${message})`;
      if (!err.inWorker) message += ' — the wasm module may be in a bad state; reload the page if things keep failing.';
    }
    return { name, message };
  }
  return { name: 'Error', message: String(err) };
}

export function showError(err, context) {
  const { name, message } = describeError(err);
  const box = byId('error');
  const title = TITLES[name] ? `${name} — ${TITLES[name]}` : name;
  byId('error-title').textContent = context ? `${title} (${context})` : title;
  byId('error-message').textContent = message;
  box.dataset.errorName = name;
  box.hidden = false;
  // Shown to the user; logged as a warning (it is handled, not a bug of the page).
  console.warn(`[printmesh] ${name}${context ? ` (${context})` : ''}: ${message}`, err);
}

export function clearError() {
  const box = byId('error');
  box.hidden = true;
  delete box.dataset.errorName;
  byId('error-title').textContent = '';
  byId('error-message').textContent = '';
}

export function initErrors() {
  byId('error-dismiss').addEventListener('click', clearError);
}

/** An Error with a given name (for checks the page makes itself before calling wasm). */
export function namedError(name, message) {
  const e = new Error(message);
  e.name = name;
  return e;
}

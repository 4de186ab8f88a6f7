// What crosses between the page (www/compute.js) and its compute worker (www/worker.js):
//   page → worker   { id, op, args }
//   worker → page   { id, progress: step } while a request runs (a reconstruction's steps),
//                   then { id, ok: true, value } or { id, ok: false, error: { name, message,
//                   panic } } (panic: the Rust panic text behind a RuntimeError, or null).
// Scans, meshes and reconstructions travel as transfer objects (www/API.md): plain objects of
// typed arrays whose buffers are transferred, not copied.

/** The ArrayBuffers of the typed arrays in `value`, in its plain objects and arrays. */
export function transferables(value, found = new Set()) {
  if (ArrayBuffer.isView(value)) {
    found.add(value.buffer);
  } else if (Array.isArray(value) || (value && Object.getPrototypeOf(value) === Object.prototype)) {
    for (const v of Object.values(value)) transferables(v, found);
  }
  return [...found];
}

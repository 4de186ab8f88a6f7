// A Rust panic reaches JS as `RuntimeError: unreachable`; its text went to console.error
// (console_error_panic_hook) just before. Remembering that text lets the error shown say what
// panicked. Used on the page (the viewer, the slices) and in the compute worker, each for
// its own instance of the wasm module.

let lastPanic = null;

/** Watches console.error for panic messages (call once, before the wasm module runs). */
export function capturePanics() {
  const orig = console.error.bind(console);
  console.error = (...args) => {
    const text = args.map((a) => (typeof a === 'string' ? a : '')).join(' ');
    if (text.includes('panicked at')) lastPanic = { text: text.trim(), at: performance.now() };
    orig(...args);
  };
}

/** The panic message logged in the last few seconds, if any (consumed). */
export function takePanic() {
  const p = lastPanic;
  lastPanic = null;
  return p && performance.now() - p.at < 10000 ? p.text : null;
}

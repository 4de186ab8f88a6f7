// Small DOM helpers shared by the page's modules.

/** The element with this id; throws when the page lacks it (a bug in index.html). */
export function byId(id) {
  const el = document.getElementById(id);
  if (!el) throw new Error(`the page has no #${id}`);
  return el;
}

/** Creates an element with attributes/properties and children (strings become text). */
export function h(tag, props = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(props)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === 'class') el.className = v;
    else if (k === 'dataset') Object.assign(el.dataset, v);
    else if (k === 'style' && typeof v === 'object') Object.assign(el.style, v);
    else if (k in el && typeof v !== 'string') el[k] = v;
    else el.setAttribute(k, v === true ? '' : String(v));
  }
  for (const c of children.flat()) {
    if (c === undefined || c === null || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

/** The page's coarse state, for people (CSS) and tests: body[data-state]. */
export function setState(state) {
  document.body.dataset.state = state;
}

/**
 * Resolves after the browser has painted a frame (requestAnimationFrame, then a macrotask), so
 * what the page just changed is visible before a long synchronous call. In a hidden tab
 * requestAnimationFrame does not fire, so there it only yields to the event loop.
 */
export function nextPaint() {
  return new Promise((resolve) => {
    if (document.hidden) {
      setTimeout(resolve, 0);
      return;
    }
    requestAnimationFrame(() => setTimeout(resolve, 0));
  });
}

export function fmt(x, digits = 2) {
  if (x === null || x === undefined || Number.isNaN(Number(x))) return '—';
  return Number(x).toFixed(digits);
}

export function fmtInt(x) {
  if (x === null || x === undefined || Number.isNaN(Number(x))) return '—';
  return Number(x).toLocaleString('en-US');
}

export function fmtBytes(n) {
  if (n < 1024) return `${n} B`;
  if (n < 1024 * 1024) return `${(n / 1024).toFixed(1)} KiB`;
  if (n < 1024 * 1024 * 1024) return `${(n / 1024 / 1024).toFixed(1)} MiB`;
  return `${(n / 1024 / 1024 / 1024).toFixed(2)} GiB`;
}

/** sRGB 0..1 triple → CSS colour. */
export function cssColour(rgb) {
  const c = (v) => Math.round(Math.min(1, Math.max(0, Number(v) || 0)) * 255);
  return `rgb(${c(rgb?.[0])}, ${c(rgb?.[1])}, ${c(rgb?.[2])})`;
}

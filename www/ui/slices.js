// The three slice views (#slice-0/1/2: sagittal, coronal, axial) of a reconstruction:
// the scan's slice with the segmentation overlay and the mesh's outline (rec.slice()).
import { byId } from './dom.js';

export const AXES = [
  { name: 'Sagittal', letter: 'x' },
  { name: 'Coronal', letter: 'y' },
  { name: 'Axial', letter: 'z' },
];

export class SliceViews {
  constructor(onError) {
    this.onError = onError;
    this.rec = null;
    this.views = AXES.map((axis, i) => ({
      ...axis,
      canvas: byId(`slice-${i}`),
      input: byId(`slice-index-${i}`),
      label: byId(`slice-label-${i}`),
      offscreen: document.createElement('canvas'),
      image: null, // { width, height, aspect } of the last drawn slice
      pending: 0,
    }));
    this.seg = byId('slice-seg');
    this.outline = byId('slice-outline');

    this.views.forEach((v, i) => {
      v.input.addEventListener('input', () => this.draw(i));
    });
    const all = () => this.drawAll();
    this.seg.addEventListener('change', all);
    this.outline.addEventListener('change', all);

    // Refit on size / devicePixelRatio changes (no wasm call: the offscreen image is kept).
    const ro = new ResizeObserver((entries) => {
      for (const e of entries) {
        const v = this.views.find((x) => x.canvas === e.target);
        if (v) this.#blit(v);
      }
    });
    for (const v of this.views) ro.observe(v.canvas);
  }

  /** Shows a reconstruction's slices (each axis at its middle) or clears the views. */
  setReconstruction(rec) {
    this.rec = rec;
    this.views.forEach((v, i) => {
      if (!rec) {
        v.image = null;
        v.input.max = '0';
        v.input.value = '0';
        v.label.textContent = `${v.name} (${v.letter})`;
        this.#blit(v);
        return;
      }
      let n = 0;
      try {
        n = rec.slice_count(i);
      } catch (err) {
        this.onError(err, `${v.name} slice count`);
      }
      v.input.min = '0';
      v.input.max = String(Math.max(0, n - 1));
      v.input.value = String(Math.max(0, Math.floor((n - 1) / 2)));
      v.count = n;
    });
    this.drawAll();
  }

  drawAll() {
    this.views.forEach((_, i) => this.draw(i));
  }

  /** Draws axis `i` now (coalesced into one frame while a slider moves). */
  draw(i) {
    const v = this.views[i];
    if (v.pending) return;
    v.pending = requestAnimationFrame(() => {
      v.pending = 0;
      this.#render(v, i);
    });
  }

  #render(v, axis) {
    if (!this.rec) return;
    const index = Number(v.input.value) || 0;
    const last = Math.max(0, (v.count ?? 1) - 1);
    v.label.textContent = `${v.name} (${v.letter}) · ${index} / ${last}`;
    v.canvas.setAttribute('aria-label', `${v.name} slice ${index} of 0–${last}`);
    let img = null;
    try {
      img = this.rec.slice(axis, index, this.seg.checked, this.outline.checked);
      const w = img.width;
      const h = img.height;
      const rgba = img.rgba();
      const aspect = Number(img.pixel_aspect) > 0 ? Number(img.pixel_aspect) : 1;
      v.offscreen.width = w;
      v.offscreen.height = h;
      const data = rgba instanceof Uint8ClampedArray ? rgba : new Uint8ClampedArray(rgba.buffer, rgba.byteOffset, rgba.byteLength);
      v.offscreen.getContext('2d').putImageData(new ImageData(data, w, h), 0, 0);
      v.image = { width: w, height: h, aspect };
    } catch (err) {
      v.image = null;
      this.onError(err, `${v.name} slice`);
    } finally {
      img?.free?.();
    }
    this.#blit(v);
  }

  /** Scales the offscreen slice into the visible canvas: fit, centred, pixel aspect kept. */
  #blit(v) {
    const c = v.canvas;
    const dpr = window.devicePixelRatio || 1;
    const r = c.getBoundingClientRect();
    const cw = Math.max(1, Math.round(r.width * dpr));
    const ch = Math.max(1, Math.round(r.height * dpr));
    if (c.width !== cw) c.width = cw;
    if (c.height !== ch) c.height = ch;
    const ctx = c.getContext('2d');
    ctx.fillStyle = '#000';
    ctx.fillRect(0, 0, cw, ch);
    if (!v.image) return;
    const { width: w, height: h, aspect } = v.image;
    const s = Math.min(cw / w, ch / (h * aspect));
    const dw = w * s;
    const dh = h * aspect * s;
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(v.offscreen, Math.round((cw - dw) / 2), Math.round((ch - dh) / 2), Math.round(dw), Math.round(dh));
  }

  /** Whether any slice is showing (for tests and CSS). */
  get shown() {
    return this.views.some((v) => v.image);
  }
}

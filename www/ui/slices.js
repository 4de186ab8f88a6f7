// The three slice views (#slice-0/1/2: along the scan's voxel axes i, j, k; a RAS-stored scan
// shows them sagittal, coronal, axial, another storage order in another order; each view shows
// its plane as a RAS scan does (the wasm lays it out), named and lettered at its edges with the
// patient's directions):
// the loaded scan alone (volume.slice()) until it is reconstructed, then the reconstruction's
// slices with the segmentation overlay and the mesh's outline (rec.slice()). Both render the
// same grey image, orientation and pixel aspect, so nothing moves when the overlays appear.
// Something else (the region, www/ui/region.js) may draw on top through `overlay`.
import { byId } from './dom.js';

export const AXES = [
  { name: 'Sagittal', letter: 'x' },
  { name: 'Coronal', letter: 'y' },
  { name: 'Axial', letter: 'z' },
];

// The patient's directions the edge letters stand for (RAS: R is +x).
const DIRECTION = { R: 'right', L: 'left', A: 'anterior', P: 'posterior', S: 'superior', I: 'inferior' };
const EDGES = ['top', 'bottom', 'left', 'right'];

export class SliceViews {
  constructor(onError) {
    this.onError = onError;
    this.source = null; // a Volume or a Reconstruction (both have slice_count and slice)
    this.isRec = false;
    this.dims = null; // slice counts of the shown source
    // (view, axis, ctx, toCanvas) after each blit: draws on top of the slice.
    this.overlay = null;
    // (axis, index) → extra words for the canvas's aria-label.
    this.describe = null;
    this.views = AXES.map((axis, i) => ({
      ...axis,
      canvas: byId(`slice-${i}`),
      input: byId(`slice-index-${i}`),
      label: byId(`slice-label-${i}`),
      offscreen: document.createElement('canvas'),
      orientation: null, // the shown scan's slice_orientation(i), parsed
      edges: Object.fromEntries(EDGES.map((edge) => {
        const letter = document.createElement('span');
        letter.className = `slice-dir slice-dir-${edge}`;
        letter.setAttribute('aria-hidden', 'true');
        byId(`slice-${i}`).parentElement.append(letter);
        return [edge, letter];
      })),
      image: null, // { width, height, aspect } of the last drawn slice
      fit: null, // where the image lies in the canvas: { x, y, w, h } in device pixels
      count: 0,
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
        const i = this.views.findIndex((x) => x.canvas === e.target);
        if (i >= 0) this.#blit(this.views[i], i);
      }
    });
    for (const v of this.views) ro.observe(v.canvas);
  }

  /** Shows a scan alone (a Volume), before it is reconstructed; null clears the views. */
  setVolume(volume) {
    this.#setSource(volume, false);
  }

  /** Shows a reconstruction's slices (with the overlays); null clears the views. */
  setReconstruction(rec) {
    this.#setSource(rec, true);
  }

  /**
   * Each axis at its middle, except when the new source has the same slice counts as the
   * shown one (the reconstruction of the scan on view): then the sliders stay where they are.
   */
  #setSource(source, isRec) {
    this.source = source;
    this.isRec = !!source && isRec;
    const counts = this.views.map((v, i) => {
      if (!source) return 0;
      try {
        return source.slice_count(i);
      } catch (err) {
        this.onError(err, `${v.name} slice count`);
        return 0;
      }
    });
    const same = this.dims && counts.every((n, i) => n === this.dims[i]);
    this.dims = source ? counts : null;
    this.views.forEach((v, i) => {
      const n = counts[i];
      v.count = n;
      v.orientation = null;
      if (source) {
        try {
          v.orientation = JSON.parse(source.slice_orientation(i));
        } catch (err) {
          this.onError(err, `${v.name} slice orientation`);
        }
      }
      for (const edge of EDGES) v.edges[edge].textContent = v.orientation?.[edge] ?? '';
      v.input.min = '0';
      v.input.max = String(Math.max(0, n - 1));
      if (!source) {
        v.image = null;
        v.input.value = '0';
        v.label.textContent = `${v.name} (${v.letter})`;
        this.#blit(v, i);
      } else if (!same) {
        v.input.value = String(Math.max(0, Math.floor((n - 1) / 2)));
      }
    });
    if (source) this.drawAll();
  }

  drawAll() {
    this.views.forEach((_, i) => this.draw(i));
  }

  /** Moves the sliders to slice `indices[i]` along each axis (clamped) and draws them. */
  goTo(indices) {
    this.views.forEach((v, i) => {
      const at = Math.min(Math.max(0, Number(indices[i]) || 0), Math.max(0, v.count - 1));
      v.input.value = String(at);
    });
    this.drawAll();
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

  /** Draws the shown slices again with the current overlay (no wasm rendering). */
  refreshOverlay() {
    this.views.forEach((v, i) => {
      this.#label(v, i);
      this.#blit(v, i);
    });
  }

  /** The slice index shown along axis `i`. */
  index(i) {
    return Number(this.views[i].input.value) || 0;
  }

  /**
   * The slice image's pixel coordinates (top-left origin, y down; may lie outside the image)
   * of a point given in the page's client coordinates over canvas `i`, or null when no slice
   * is shown there. The inverse of the fit #blit draws the image with.
   */
  imagePoint(i, clientX, clientY) {
    const v = this.views[i];
    if (!v.image || !v.fit) return null;
    const r = v.canvas.getBoundingClientRect();
    const sx = v.canvas.width / Math.max(1, r.width);
    const sy = v.canvas.height / Math.max(1, r.height);
    const x = (clientX - r.left) * sx;
    const y = (clientY - r.top) * sy;
    return { x: ((x - v.fit.x) * v.image.width) / v.fit.w, y: ((y - v.fit.y) * v.image.height) / v.fit.h };
  }

  #label(v, axis) {
    if (!this.source) return;
    const index = this.index(axis);
    const last = Math.max(0, v.count - 1);
    const o = v.orientation;
    const plane = o?.plane ?? v.name;
    v.label.textContent = `${plane} · ${index} / ${last}`;
    const where = o ? `; the patient's ${DIRECTION[o.right]} on the right, ${DIRECTION[o.top]} up` : '';
    const extra = this.describe?.(axis, index);
    v.canvas.setAttribute('aria-label', `${plane} slice ${index} of 0–${last}${where}${extra ? `; ${extra}` : ''}`);
  }

  #render(v, axis) {
    if (!this.source) return;
    const index = this.index(axis);
    this.#label(v, axis);
    let img = null;
    try {
      img = this.isRec ? this.source.slice(axis, index, this.seg.checked, this.outline.checked) : this.source.slice(axis, index);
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
    this.#blit(v, axis);
  }

  /** Scales the offscreen slice into the visible canvas: fit, centred, pixel aspect kept. */
  #blit(v, axis) {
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
    v.fit = null;
    if (!v.image) return;
    const { width: w, height: h, aspect } = v.image;
    const s = Math.min(cw / w, ch / (h * aspect));
    const fit = {
      x: Math.round((cw - w * s) / 2),
      y: Math.round((ch - h * aspect * s) / 2),
      w: Math.round(w * s),
      h: Math.round(h * aspect * s),
    };
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(v.offscreen, fit.x, fit.y, fit.w, fit.h);
    v.fit = fit;
    if (this.overlay) {
      const toCanvas = (x, y) => [fit.x + (x * fit.w) / w, fit.y + (y * fit.h) / h];
      ctx.save();
      try {
        this.overlay(v, axis, ctx, toCanvas);
      } catch (err) {
        this.onError(err, `${v.name} region`);
      } finally {
        ctx.restore();
      }
    }
  }

  /** Whether any slice is showing (for tests and CSS). */
  get shown() {
    return this.views.some((v) => v.image);
  }
}

// The region drawn on the slice views: the box (world mm, RAS) the reconstruction is limited
// to, as `printmesh reconstruct --roi`.
//
// The #roi text field is the single source of truth: a drag on a slice view writes the box
// there (live, rounded to 0.1 mm), typing a box there draws it, "Clear region" (#roi-clear) or
// Escape (in the field or on a slice view) empties it. A drag sets the region's two in-plane
// ranges (the axial view: the scan's first two voxel axes) and keeps the third, which is the
// whole scan until another view's drag sets it. Every pixel ↔ voxel ↔ world conversion is the
// wasm Volume's (region_from_drag, region_from_text, region_slice_rect; src/view/region.rs);
// this module only turns pointer positions into slice-image pixels (SliceViews.imagePoint) and
// draws. #roi-status (aria-live) says what the region is after each change.
import { byId } from './dom.js';
import { AXES } from './slices.js';

const COLOUR = 'rgb(255, 214, 10)';
const DIM = 'rgba(0, 0, 0, 0.5)';
// A press that moves less than this (CSS px) is a click, not a drag: it changes nothing.
const MIN_DRAG_PX = 3;

export class RegionTool {
  /**
   * `slices`: the SliceViews; `getVolume()`: the loaded wasm Volume (whose slices are shown,
   * or whose reconstruction is); `canEdit()`: false while the page is busy.
   */
  constructor(slices, { getVolume, canEdit, onChange = () => {} }) {
    this.slices = slices;
    this.getVolume = getVolume;
    this.canEdit = canEdit;
    // Told after every change of the field (typed, drawn, cleared).
    this.onChange = onChange;
    this.field = byId('roi');
    this.status = byId('roi-status');
    this.clearButton = byId('roi-clear');
    // The last region this tool wrote into the field: while the field still holds its text,
    // its voxels are what is drawn (on an oblique scan the text's box holds more voxels than
    // were drawn, so going back through the text would grow the box at each drag).
    this.written = null; // { text, voxels }
    this.region = null; // the shown region { voxels, world, text } or null
    this.drag = null;

    slices.overlay = (v, axis, ctx, toCanvas) => this.#paint(axis, ctx, toCanvas, v);
    slices.describe = (axis, index) => this.#describeOn(axis, index);

    this.field.addEventListener('input', () => this.sync());
    this.field.addEventListener('change', () => this.#announce());
    this.clearButton.addEventListener('click', () => this.clear());
    const onEscape = (e) => {
      if (e.key !== 'Escape') return;
      if (this.drag) this.#cancelDrag();
      else if (this.field.value.trim()) this.clear();
      else return;
      e.preventDefault();
    };
    this.field.addEventListener('keydown', onEscape);
    slices.views.forEach((v, axis) => {
      const c = v.canvas;
      c.addEventListener('keydown', onEscape);
      c.addEventListener('pointerdown', (e) => this.#down(axis, e));
      c.addEventListener('pointermove', (e) => this.#move(e));
      c.addEventListener('pointerup', (e) => this.#up(e));
      c.addEventListener('pointercancel', () => this.#cancelDrag());
      c.addEventListener('lostpointercapture', () => this.#up(null));
    });
    this.sync();
  }

  /** A new scan was loaded: the field's box is drawn on it (the field keeps its text). */
  volumeChanged() {
    this.written = null;
    this.drag = null;
    this.sync();
    this.#announce();
  }

  /** Empties the field: the whole scan is reconstructed. */
  clear() {
    this.drag = null;
    this.field.value = '';
    this.written = null;
    this.sync();
    this.#announce();
  }

  /** Draws what the field says (call after changing it from outside). */
  sync() {
    this.region = this.#fromField();
    this.clearButton.disabled = !this.field.value.trim();
    const canDraw = !!this.getVolume();
    for (const v of this.slices.views) v.canvas.classList.toggle('can-draw', canDraw);
    this.slices.refreshOverlay();
    this.onChange();
  }

  /** The region the field's text gives on the loaded scan, or null (empty, malformed, outside). */
  #fromField() {
    const text = this.field.value.trim();
    const vol = this.getVolume();
    this.problem = null;
    if (!text || !vol) return null;
    if (this.written && this.written.text === text) return this.written;
    try {
      const r = vol.region_from_text(text);
      if (!r) this.problem = 'the box does not overlap the scan';
      return r ?? null;
    } catch (err) {
      this.problem = err?.message ?? String(err);
      return null;
    }
  }

  // ------------------------------------------------------------------ dragging

  #down(axis, e) {
    if (e.button !== 0 || !this.canEdit() || !this.getVolume()) return;
    const p = this.slices.imagePoint(axis, e.clientX, e.clientY);
    if (!p) return;
    e.preventDefault();
    this.slices.views[axis].canvas.focus({ preventScroll: true });
    e.currentTarget.setPointerCapture?.(e.pointerId);
    this.drag = {
      axis,
      start: p,
      client: [e.clientX, e.clientY],
      base: this.region ? Array.from(this.region.voxels) : null,
      before: { value: this.field.value, written: this.written },
      moved: false,
    };
  }

  #move(e) {
    const d = this.drag;
    if (!d) return;
    if (!d.moved && Math.hypot(e.clientX - d.client[0], e.clientY - d.client[1]) < MIN_DRAG_PX) return;
    d.moved = true;
    const p = this.slices.imagePoint(d.axis, e.clientX, e.clientY);
    const vol = this.getVolume();
    if (!p || !vol) return;
    const r = vol.region_from_drag(d.axis, d.start.x, d.start.y, p.x, p.y, d.base);
    if (r) {
      this.field.value = r.text;
      this.written = r;
    } else {
      // Fewer than two voxels across: back to what was there before the drag.
      this.field.value = d.before.value;
      this.written = d.before.written;
    }
    this.sync();
  }

  #up(e) {
    const d = this.drag;
    if (!d) return;
    if (e) this.#move(e);
    this.drag = null;
    if (d.moved) this.#announce(AXES[d.axis].name.toLowerCase());
  }

  #cancelDrag() {
    const d = this.drag;
    if (!d) return;
    this.drag = null;
    this.field.value = d.before.value;
    this.written = d.before.written;
    this.sync();
  }

  // ------------------------------------------------------------------ drawing and words

  /** Outline of the region on one view; the rest of the slice dimmed when it cuts the box. */
  #paint(axis, ctx, toCanvas, v) {
    const vol = this.getVolume();
    if (!this.region || !vol || !v.fit) return;
    const rect = vol.region_slice_rect(axis, this.region.voxels);
    const [x0, y0] = toCanvas(rect[0], rect[1]);
    const [x1, y1] = toCanvas(rect[2], rect[3]);
    const dpr = window.devicePixelRatio || 1;
    const inside = this.#cuts(axis, this.slices.index(axis));
    const f = v.fit;
    if (inside) {
      ctx.fillStyle = DIM;
      ctx.beginPath();
      ctx.rect(f.x, f.y, f.w, f.h);
      ctx.rect(x0, y0, x1 - x0, y1 - y0);
      ctx.fill('evenodd');
    } else {
      ctx.setLineDash([5 * dpr, 4 * dpr]);
    }
    ctx.strokeStyle = COLOUR;
    ctx.lineWidth = Math.max(1, Math.round(2 * dpr));
    const inset = ctx.lineWidth / 2;
    ctx.strokeRect(x0 + inset, y0 + inset, Math.max(0, x1 - x0 - 2 * inset), Math.max(0, y1 - y0 - 2 * inset));
  }

  /** Whether slice `index` along `axis` passes through the region. */
  #cuts(axis, index) {
    const v = this.region.voxels;
    return index >= v[axis] && index <= v[axis + 3];
  }

  #describeOn(axis, index) {
    if (!this.region) return this.getVolume() ? 'drag to draw the region to reconstruct' : '';
    return this.#cuts(axis, index) ? 'the region is outlined, the rest dimmed' : 'the region (dashed) lies beside this slice';
  }

  /** Says the region in #roi-status (aria-live), after a drag, a clear or a typed change. */
  #announce(fromView = null) {
    const r = this.region;
    let text;
    if (r) {
      // The field's box (what the reconstruction gets), corners in either order.
      const t = this.field.value.split(',').map(Number);
      const lo = [0, 1, 2].map((a) => Math.min(t[a], t[a + 3]));
      const hi = [0, 1, 2].map((a) => Math.max(t[a], t[a + 3]));
      const size = [0, 1, 2].map((a) => (hi[a] - lo[a]).toFixed(1)).join(' × ');
      const ranges = ['x', 'y', 'z'].map((n, a) => `${n} ${lo[a].toFixed(1)} to ${hi[a].toFixed(1)}`).join(', ');
      text = `Region${fromView ? ` drawn on the ${fromView} view` : ''}: ${ranges} mm (${size} mm).`;
    } else if (this.field.value.trim()) {
      text = `Region not shown: ${this.problem ?? 'no scan loaded'}.`;
    } else {
      text = this.getVolume() ? 'No region: the whole scan. Drag a box on a slice view to set one.' : 'No region: the whole scan.';
    }
    this.status.textContent = text;
  }
}

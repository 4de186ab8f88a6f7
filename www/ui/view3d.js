// The 3D view: creating the wasm Viewer on #viewer, keeping its size in device pixels,
// coalescing renders into animation frames, and mouse / touch / keyboard camera control.
import { byId } from './dom.js';

const MAX_SIDE = 4096; // device pixels per side; keeps the surface within GPU texture limits

export class View3D {
  /**
   * @param pm the wasm module
   * @param onError (err, context) => void, for failures while rendering
   */
  constructor(pm, onError) {
    this.pm = pm;
    this.onError = onError;
    this.canvas = byId('viewer');
    this.container = byId('view3d');
    this.viewer = null;
    this.graphicsApi = null;
    this.frame = 0;
    this.renderFailed = false;
    this.size = [0, 0];
  }

  /**
   * Creates the viewer (WebGPU if allowed and present, else WebGL2). Returns true when it
   * runs; shows the reason in the view if not.
   */
  async create(allowWebgpu = true) {
    try {
      this.viewer = await this.pm.create_viewer(this.canvas, allowWebgpu);
      this.graphicsApi = this.viewer.graphics_api();
      byId('graphics-api').textContent = this.graphicsApi;
      byId('graphics-api').title = `3D view rendered with ${this.graphicsApi}`;
    } catch (err) {
      this.viewer = null;
      this.#showUnavailable(err, 'the 3D view cannot start.');
      console.warn('[printmesh] viewer unavailable:', err);
      return false;
    }
    this.#observeSize();
    this.#bindPointer();
    this.#bindKeys();
    this.requestRender();
    return true;
  }

  get available() {
    return this.viewer !== null;
  }

  /** Shows the reason the 3D view does not work, in the 3D area. */
  #showUnavailable(err, what) {
    const msg = byId('viewer-message');
    const name = err?.name && err.name !== 'Error' ? err.name : 'Error';
    const strong = document.createElement('strong');
    strong.textContent = `${name}: ${what}`;
    const p = document.createElement('p');
    p.textContent = String(err?.message ?? err).split('\n').slice(0, 4).join(' ');
    const p2 = document.createElement('p');
    p2.className = 'hint';
    p2.textContent = 'Reconstruction, slices, metrics and exports still work.';
    msg.replaceChildren(strong, p, p2);
    msg.hidden = false;
    byId('viewer-empty').hidden = true;
    this.canvas.classList.add('unavailable');
    byId('graphics-api').textContent = this.graphicsApi ? `${this.graphicsApi} (stopped)` : 'no 3D view';
  }

  /**
   * A Rust panic inside the viewer (RuntimeError) leaves the object unusable: every later call
   * throws "recursive use of an object". Such an error retires the viewer for this page.
   * Returns true when it did.
   */
  #retireIfFatal(err) {
    const fatal = err?.name === 'RuntimeError' || /recursive use of an object|null pointer passed to rust/i.test(String(err?.message ?? ''));
    if (!fatal || !this.viewer) return false;
    this.viewer = null;
    if (this.frame) cancelAnimationFrame(this.frame);
    this.frame = 0;
    this.#showUnavailable(err, 'the 3D view stopped working.');
    this.onRetired?.();
    return true;
  }

  /** Shows a stage of a reconstruction (throws on failure, for the action to report). */
  async show(rec, stage, applySettings) {
    if (!this.viewer) return;
    try {
      this.viewer.show(rec, stage);
      applySettings?.(this.viewer);
    } catch (err) {
      if (!(await this.#restartAfterLoss(err))) {
        this.#retireIfFatal(err);
        throw err;
      }
      this.viewer.show(rec, stage);
      applySettings?.(this.viewer);
    }
    this.requestRender();
  }

  /**
   * The GPU device of the view was lost (driver reset, GPU process crash): a canvas keeps its
   * context type, so start again once on a fresh canvas, with WebGL2. True when that worked.
   */
  async #restartAfterLoss(err) {
    if (this.restarted || err?.name !== 'ViewerError' || !/was lost/.test(String(err.message))) return false;
    this.restarted = true;
    console.warn('[printmesh] 3D view lost its device; restarting it with WebGL2:', err.message);
    this.viewer?.free?.();
    this.viewer = null;
    const fresh = this.canvas.cloneNode(false);
    this.canvas.replaceWith(fresh);
    this.canvas = fresh;
    return this.create(false);
  }

  /** Runs `fn(viewer)` if there is a viewer, then schedules a render. */
  apply(fn, context = '3D view') {
    if (!this.viewer) return;
    try {
      fn(this.viewer);
    } catch (err) {
      this.onError(err, context);
      if (this.#retireIfFatal(err)) return;
    }
    this.requestRender();
  }

  /** Renders on the next animation frame (many changes in a frame → one render). */
  requestRender() {
    if (!this.viewer || this.frame) return;
    this.frame = requestAnimationFrame(() => {
      this.frame = 0;
      this.renderNow();
    });
  }

  renderNow() {
    if (!this.viewer) return;
    try {
      this.viewer.render();
      this.renderFailed = false;
    } catch (err) {
      // Report once, not every frame.
      if (!this.renderFailed) this.onError(err, 'rendering');
      this.renderFailed = true;
      this.#retireIfFatal(err);
    }
  }

  #setSize(w, h) {
    if (!this.viewer) return;
    w = Math.max(1, Math.min(MAX_SIDE, Math.round(w)));
    h = Math.max(1, Math.min(MAX_SIDE, Math.round(h)));
    if (w === this.size[0] && h === this.size[1]) return;
    this.size = [w, h];
    this.canvas.width = w;
    this.canvas.height = h;
    try {
      this.viewer.resize(w, h);
    } catch (err) {
      this.onError(err, 'resizing the 3D view');
      if (this.#retireIfFatal(err)) return;
    }
    // Render right away: changing the canvas size clears it.
    if (this.frame) {
      cancelAnimationFrame(this.frame);
      this.frame = 0;
    }
    this.renderNow();
  }

  #observeSize() {
    const measure = (entry) => {
      const dpr = window.devicePixelRatio || 1;
      const dev = entry?.devicePixelContentBoxSize?.[0];
      if (dev) return [dev.inlineSize, dev.blockSize];
      const box = entry?.contentBoxSize?.[0];
      if (box) return [box.inlineSize * dpr, box.blockSize * dpr];
      const r = this.canvas.getBoundingClientRect();
      return [r.width * dpr, r.height * dpr];
    };
    const ro = new ResizeObserver((entries) => {
      for (const e of entries) if (e.target === this.canvas) this.#setSize(...measure(e));
    });
    try {
      ro.observe(this.canvas, { box: 'device-pixel-content-box' });
    } catch {
      ro.observe(this.canvas);
    }
    // devicePixelRatio changes (browser zoom, another monitor) without a CSS size change.
    const watchDpr = () => {
      const mq = window.matchMedia(`(resolution: ${window.devicePixelRatio || 1}dppx)`);
      mq.addEventListener('change', () => {
        this.#setSize(...measure(null));
        watchDpr();
      }, { once: true });
    };
    watchDpr();
    this.#setSize(...measure(null));
  }

  #bindPointer() {
    const c = this.canvas;
    const pointers = new Map(); // pointerId → {x, y}
    let mode = null; // 'orbit' | 'pan' | 'touch'
    let pinch = null; // {dist, cx, cy}
    const dpr = () => window.devicePixelRatio || 1;

    const twoFinger = () => {
      const [a, b] = [...pointers.values()];
      return { dist: Math.hypot(a.x - b.x, a.y - b.y), cx: (a.x + b.x) / 2, cy: (a.y + b.y) / 2 };
    };

    c.addEventListener('contextmenu', (e) => e.preventDefault());
    c.addEventListener('pointerdown', (e) => {
      if (!this.viewer) return;
      c.focus({ preventScroll: true });
      try { c.setPointerCapture(e.pointerId); } catch { /* not capturable */ }
      pointers.set(e.pointerId, { x: e.clientX, y: e.clientY });
      if (e.pointerType === 'touch') {
        mode = 'touch';
        pinch = pointers.size === 2 ? twoFinger() : null;
      } else {
        mode = e.button === 2 || e.button === 1 || e.shiftKey ? 'pan' : 'orbit';
      }
      e.preventDefault();
    });
    c.addEventListener('pointermove', (e) => {
      const p = pointers.get(e.pointerId);
      if (!p || !this.viewer) return;
      const dx = (e.clientX - p.x) * dpr();
      const dy = (e.clientY - p.y) * dpr();
      p.x = e.clientX;
      p.y = e.clientY;
      if (mode === 'touch') {
        if (pointers.size === 1) {
          this.apply((v) => v.orbit(dx, dy));
        } else if (pointers.size >= 2) {
          const now = twoFinger();
          if (pinch && pinch.dist > 0 && now.dist > 0) {
            const f = now.dist / pinch.dist;
            const pdx = (now.cx - pinch.cx) * dpr();
            const pdy = (now.cy - pinch.cy) * dpr();
            this.apply((v) => {
              if (Math.abs(f - 1) > 1e-4) v.zoom(f);
              if (pdx || pdy) v.pan(pdx, pdy);
            });
          }
          pinch = now;
        }
      } else if (mode === 'pan') {
        this.apply((v) => v.pan(dx, dy));
      } else if (mode === 'orbit') {
        this.apply((v) => v.orbit(dx, dy));
      }
    });
    const end = (e) => {
      pointers.delete(e.pointerId);
      if (pointers.size === 0) mode = null;
      pinch = pointers.size === 2 ? twoFinger() : null;
    };
    c.addEventListener('pointerup', end);
    c.addEventListener('pointercancel', end);
    c.addEventListener('lostpointercapture', end);

    c.addEventListener('wheel', (e) => {
      if (!this.viewer) return;
      e.preventDefault();
      // deltaMode: 0 pixels, 1 lines, 2 pages.
      const px = e.deltaY * (e.deltaMode === 1 ? 16 : e.deltaMode === 2 ? 400 : 1);
      const f = Math.exp(-Math.max(-500, Math.min(500, px)) * 0.001);
      this.apply((v) => v.zoom(f));
    }, { passive: false });

    c.addEventListener('dblclick', (e) => {
      e.preventDefault();
      this.resetView();
    });
  }

  #bindKeys() {
    this.canvas.addEventListener('keydown', (e) => {
      if (!this.viewer || e.ctrlKey || e.metaKey || e.altKey) return;
      const step = 20 * (window.devicePixelRatio || 1);
      const arrows = { ArrowLeft: [-step, 0], ArrowRight: [step, 0], ArrowUp: [0, -step], ArrowDown: [0, step] };
      if (arrows[e.key]) {
        const [dx, dy] = arrows[e.key];
        this.apply((v) => (e.shiftKey ? v.pan(dx, dy) : v.orbit(dx, dy)));
      } else if (e.key === '+' || e.key === '=') {
        this.apply((v) => v.zoom(1.15));
      } else if (e.key === '-' || e.key === '_') {
        this.apply((v) => v.zoom(1 / 1.15));
      } else if (e.key === 'r' || e.key === 'R' || e.key === '0') {
        this.resetView();
      } else {
        return;
      }
      e.preventDefault();
    });
  }

  resetView() {
    this.apply((v) => v.reset_view(), 'resetting the view');
  }
}

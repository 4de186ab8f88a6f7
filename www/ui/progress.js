// The step list (#progress) of a running reconstruction and the timings table (#timings).
import { byId, h, fmt } from './dom.js';

export class ProgressList {
  constructor() {
    this.list = byId('progress');
    this.timings = byId('timings');
    this.current = null; // { li, start }
    this.started = 0;
  }

  /** Empties the list; starts the wall clock. */
  start() {
    this.list.replaceChildren();
    this.timings.hidden = true;
    this.timings.replaceChildren();
    this.current = null;
    this.started = performance.now();
  }

  /**
   * A step of the reconstruction started (the worker's progress): closes the previous one.
   * `model` (the "download model" step: `{ name, source, loaded, total, done }`) shows a
   * progress bar of the shipped model's bytes, updated in place while the step runs.
   */
  step(name, model = null) {
    const now = performance.now();
    if (model && this.current?.name === name) {
      this.#showModel(model);
      return;
    }
    this.#close(now, 'ok');
    const time = h('span', { class: 'step-time' }, 'running…');
    const li = h('li', { class: 'step running', dataset: { step: name } },
      h('span', { class: 'step-name' }, name), time);
    this.list.append(li);
    this.current = { li, time, start: now, name };
    if (model) this.#showModel(model);
  }

  #showModel({ name, source, loaded, total, done }) {
    const { li } = this.current;
    let bar = li.querySelector('progress');
    if (!bar) {
      bar = h('progress', { class: 'step-bar', max: '1', value: '0' });
      li.append(bar);
    }
    const fraction = done ? 1 : total > 0 ? Math.min(1, loaded / total) : 0;
    bar.value = fraction;
    bar.dataset.model = name;
    li.dataset.source = source;
    const what = source === 'cache' ? 'from the browser\'s cache' : 'from the server';
    bar.title = `${name}: ${fmt(loaded / 1e6, 2)}${total ? ` of ${fmt(total / 1e6, 2)}` : ''} MB ${what}`;
    bar.setAttribute('aria-label', bar.title);
  }

  /** A line above the steps that is not a step (`li.note`), e.g. why the run started again. */
  note(text) {
    this.list.append(h('li', { class: 'note', role: 'status' }, String(text)));
  }

  /** Closes the last step; `ok` false marks it failed. Returns the wall-clock total (s). */
  finish(ok = true) {
    const now = performance.now();
    this.#close(now, ok ? 'ok' : 'failed');
    return (now - this.started) / 1000;
  }

  /** The run was cancelled: its running step is marked `.cancelled`, and a note says so. */
  cancel() {
    const now = performance.now();
    this.#close(now, 'cancelled');
    this.note(`Cancelled after ${fmt((now - this.started) / 1000, 1)} s: nothing shown was changed.`);
  }

  /** `status`: "ok", "failed" or "cancelled" (the class of the step's li). */
  #close(now, status) {
    if (!this.current) return;
    const { li, time, start } = this.current;
    const s = (now - start) / 1000;
    li.classList.remove('running');
    li.classList.add(status);
    li.dataset.seconds = s.toFixed(3);
    time.textContent = status === 'ok' ? `${fmt(s, 2)} s` : `${status} after ${fmt(s, 2)} s`;
    this.current = null;
  }

  /** Shows the engine's own per-step timings and total (stats.timings, stats.total_seconds). */
  showTimings(stats, wallSeconds) {
    const rows = (stats?.timings ?? []).map((t) =>
      h('tr', {}, h('th', { scope: 'row' }, t.step), h('td', {}, `${fmt(t.seconds, 3)} s`)));
    const table = h('table', { class: 'data-table compact' },
      h('caption', {}, 'Step timings (engine)'),
      h('thead', {}, h('tr', {}, h('th', { scope: 'col' }, 'step'), h('th', { scope: 'col' }, 'time'))),
      h('tbody', {}, rows),
      h('tfoot', {},
        h('tr', { class: 'total' }, h('th', { scope: 'row' }, 'total'),
          h('td', { id: 'total-time' }, `${fmt(stats?.total_seconds, 2)} s`)),
        wallSeconds !== undefined
          ? h('tr', { class: 'muted' }, h('th', { scope: 'row' }, 'wall clock (page)'), h('td', {}, `${fmt(wallSeconds, 2)} s`))
          : null));
    this.timings.replaceChildren(table);
    this.timings.hidden = false;
  }
}

// The legend (#legend): one row per class of the mesh (parts and the walls between them),
// with a colour swatch and a show/hide checkbox input[data-class-id].
import { byId, h, cssColour, fmtInt } from './dom.js';

/** "wall LV|RV" for a wall (parts given as class ids or names), "part" for a part. */
export function kindLabel(cls, classes) {
  if (cls.kind !== 'wall') return cls.kind || 'part';
  if (!Array.isArray(cls.parts)) return 'wall';
  const name = (p) => {
    if (typeof p === 'number') return classes.find((c) => c.id === p)?.name ?? String(p);
    return String(p);
  };
  return `wall ${cls.parts.map(name).join('|')}`;
}

export class Legend {
  /** onToggle(classId, visible) */
  constructor(onToggle) {
    this.root = byId('legend');
    this.onToggle = onToggle;
    this.classes = [];
  }

  clear() {
    this.classes = [];
    this.root.replaceChildren(h('p', { class: 'placeholder' }, 'Reconstruct a scan to list its parts and walls.'));
  }

  build(classes) {
    this.classes = classes ?? [];
    const parts = this.classes.filter((c) => c.kind !== 'wall');
    const walls = this.classes.filter((c) => c.kind === 'wall');
    const row = (cls) => {
      const id = `legend-class-${cls.id}`;
      const input = h('input', {
        type: 'checkbox',
        id,
        checked: true,
        dataset: { classId: String(cls.id) },
      });
      input.addEventListener('change', () => this.onToggle(cls.id, input.checked));
      const kind = kindLabel(cls, this.classes);
      return h('div', { class: `legend-row ${cls.kind === 'wall' ? 'is-wall' : 'is-part'}` },
        input,
        h('label', { for: id, class: 'legend-label' },
          h('span', { class: 'swatch', style: { backgroundColor: cssColour(cls.colour) }, 'aria-hidden': 'true' }),
          h('span', { class: 'legend-name' }, cls.name),
          h('span', { class: 'legend-kind' }, kind, cls.supervised === false ? ' · unsupervised' : ''),
          h('span', { class: 'legend-count', title: 'faces' }, `${fmtInt(cls.faces)} f`)));
    };
    const all = h('div', { class: 'legend-actions' },
      this.#bulkButton('Show all', () => true),
      this.#bulkButton('Parts only', (c) => c.kind !== 'wall'),
      this.#bulkButton('Walls only', (c) => c.kind === 'wall'));
    this.root.replaceChildren(
      all,
      ...parts.map(row),
      walls.length ? h('p', { class: 'legend-group' }, 'Walls (shared between two parts)') : null,
      ...walls.map(row),
    );
  }

  #bulkButton(text, pred) {
    const b = h('button', { type: 'button', class: 'btn btn-small' }, text);
    b.addEventListener('click', () => {
      for (const cls of this.classes) {
        const input = this.root.querySelector(`input[data-class-id="${cls.id}"]`);
        const on = pred(cls);
        if (input && input.checked !== on) {
          input.checked = on;
          this.onToggle(cls.id, on);
        }
      }
    });
    return b;
  }

  /** Calls fn(classId, visible) for every class, from the checkboxes. */
  forEachVisibility(fn) {
    for (const input of this.root.querySelectorAll('input[data-class-id]')) {
      fn(Number(input.dataset.classId), input.checked);
    }
  }

  setDisabled(disabled) {
    for (const el of this.root.querySelectorAll('input, button')) el.disabled = disabled;
  }
}

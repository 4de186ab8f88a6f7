// The metrics panel (#metrics): per-class counts, mesh quality and validity checks,
// part volumes, Dice against a phantom's exact labels and the total time.
import { byId, h, fmt, fmtInt, cssColour } from './dom.js';
import { kindLabel } from './legend.js';

const yesNo = (b) => h('span', { class: b ? 'good' : 'bad' }, b ? 'yes' : 'no');

export function clearMetrics() {
  byId('metrics').replaceChildren(h('p', { class: 'placeholder' }, 'No reconstruction yet.'));
}

export function showMetrics(stats) {
  const root = byId('metrics');
  const classes = stats.classes ?? [];

  const summary = h('table', { class: 'data-table kv', id: 'metrics-summary' },
    h('caption', {}, 'Whole mesh'),
    h('tbody', {},
      kv('organ', stats.organ),
      kv('backend', stats.backend),
      kv('scan', stats.scan?.name),
      kv('vertices', fmtInt(stats.vertices)),
      kv('faces', fmtInt(stats.faces)),
      kv('components', fmtInt(stats.components)),
      kv('watertight', yesNo(!!stats.watertight), 'every part closed, oriented, manifold, χ = 2', 'metric-watertight'),
      kv('self-intersections', h('span', { class: stats.self_intersections ? 'bad' : 'good' }, fmtInt(stats.self_intersections)),
        'intersecting face pairs', 'metric-self-intersections'),
      stats.fit
        ? kv('fitted', stats.fit.kept
          ? `vertices moved ${fmt(stats.fit.mean_move_mm, 2)} mm on average, ${fmt(stats.fit.max_move_mm, 1)} mm at most; self-intersecting pairs after it ${fmtInt(stats.fit.untangle.before)} → ${fmtInt(stats.fit.untangle.after)} (smoothed)`
          : 'not kept: it left more folds than the decoder\'s mesh had',
        'the mesh fitted to the network\'s class probabilities', 'metric-fit')
        : null,
      stats.untangle
        ? kv('smoothed away', `${fmtInt(stats.untangle.before)} → ${fmtInt(stats.untangle.after)} pairs, ${fmtInt(stats.untangle.moved_vertices)} vertices moved`,
          'self-intersections before and after smoothing the folds', 'metric-untangle')
        : null,
      kv('edge length CV', fmt(stats.edge_length_cv, 3), 'coefficient of variation of the edge lengths'),
      kv('min angle', `${fmt(stats.min_angle_deg, 1)}°`, 'smallest triangle angle'),
      kv('total time', `${fmt(stats.total_seconds, 2)} s`, null, 'metric-total-time'),
    ));

  const classTable = h('table', { class: 'data-table', id: 'metrics-classes' },
    h('caption', {}, 'Classes'),
    h('thead', {}, h('tr', {},
      h('th', { scope: 'col' }, 'class'), h('th', { scope: 'col' }, 'kind'),
      h('th', { scope: 'col', class: 'num' }, 'vertices'), h('th', { scope: 'col', class: 'num' }, 'faces'))),
    h('tbody', {}, classes.map((c) => h('tr', {},
      h('th', { scope: 'row' },
        h('span', { class: 'swatch small', style: { backgroundColor: cssColour(c.colour) }, 'aria-hidden': 'true' }),
        c.name),
      h('td', {}, kindLabel(c, classes)),
      h('td', { class: 'num' }, fmtInt(c.vertices)),
      h('td', { class: 'num' }, fmtInt(c.faces))))));

  // Dice per part on phantoms: the mesh (its closed surfaces voxelised) and the U-Net's
  // segmentation, both against the phantom's exact labels.
  const dice = Array.isArray(stats.dice) ? stats.dice : null;
  const diceOf = (name) => dice?.find((d) => d.name === name);
  const parts = stats.parts ?? [];
  const partTable = h('table', { class: 'data-table', id: 'metrics-parts' },
    h('caption', {}, dice ? 'Parts (Dice against the phantom\'s exact labels)' : 'Parts'),
    h('thead', {}, h('tr', {},
      h('th', { scope: 'col' }, 'part'),
      h('th', { scope: 'col', class: 'num' }, 'volume (mL)'),
      h('th', { scope: 'col' }, 'closed'),
      dice ? h('th', { scope: 'col', class: 'num', title: 'the part\'s closed surface filled on the scan grid' }, 'Dice mesh') : null,
      dice ? h('th', { scope: 'col', class: 'num', title: 'the U-Net\'s argmax segmentation' }, 'Dice U‑Net') : null)),
    h('tbody', {}, parts.map((p) => h('tr', {},
      h('th', { scope: 'row' }, p.name),
      h('td', { class: 'num' }, fmt(p.volume_ml, 2)),
      h('td', {}, yesNo(!!p.watertight)),
      dice ? h('td', { class: 'num' }, fmt(diceOf(p.name)?.mesh, 3)) : null,
      dice ? h('td', { class: 'num' }, fmt(diceOf(p.name)?.segmentation, 3)) : null))));

  root.replaceChildren(summary, classTable, partTable);
}

function kv(key, value, title, id) {
  const v = value instanceof Node ? value : String(value ?? '—');
  return h('tr', { title: title ?? undefined },
    h('th', { scope: 'row' }, key), h('td', { id: id ?? undefined }, v));
}

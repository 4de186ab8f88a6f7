// printmesh page: the entry module. Loads the wasm module (www/pkg, built by www/build.sh),
// creates the compute engine and the 3D viewer, and wires the controls to the API of
// www/API.md. Everything runs in this browser; nothing is uploaded or fetched from elsewhere.
import { byId, setState, nextPaint, fmtBytes } from './ui/dom.js';
import { showError, clearError, initErrors, namedError, capturePanics } from './ui/errors.js';
import { initInput, readFileBytes, clearWeightsInput } from './ui/input.js';
import { ProgressList } from './ui/progress.js';
import { View3D } from './ui/view3d.js';
import { Legend } from './ui/legend.js';
import { SliceViews } from './ui/slices.js';
import { RegionTool } from './ui/region.js';
import { showMetrics } from './ui/metrics.js';
import { downloadAll, baseName } from './ui/download.js';

const EXPORT_FORMATS = ['glb', 'obj', 'stl', 'vtk'];
// A scan is one file, or a MetaImage header and its data file; a few more are tolerated.
// A DICOM series is one file per slice: a few thousand at most (a thin-slice whole-body CT).
const MAX_DROPPED_FILES = 4096;

const app = {
  pm: null,
  engine: null,
  view: null, // View3D
  volume: null,
  rec: null,
  stats: null,
  weights: null, // { name, bytes } or null (shipped model)
  stage: 0,
  busy: true,
  limits: { max_voxels: 0, max_file_bytes: 0 },
};

// What the tests (and a curious user in the console) can see.
window.printmeshApp = {
  get stats() { return app.stats; },
  get backend() { return app.engine ? app.engine.backend() : null; },
  get backendDetail() { return app.engine ? app.engine.detail() : null; },
  get requestedBackend() { return app.engine ? app.engine.requested() : null; },
  get softwareAdapter() { return app.engine ? (app.engine.software_adapter() ?? null) : null; },
  get graphicsApi() { return app.view?.graphicsApi ?? null; },
  get volume() { return app.volume; },
  get reconstruction() { return app.rec; },
  get viewer() { return app.view?.viewer ?? null; },
  get engine() { return app.engine; },
  get stage() { return app.stage; },
  get state() { return document.body.dataset.state; },
};

const progress = new ProgressList();
let legend;
let slices;
let region;

// ---------------------------------------------------------------- controls enabled/disabled

function setDisabled(id, disabled) {
  byId(id).disabled = !!disabled;
}

/** Enables exactly the controls that make sense now (and none while something runs). */
function refreshControls() {
  const busy = app.busy;
  const hasViewer = !!app.view?.available;
  const hasRec = !!app.rec;
  for (const id of ['volume-file', 'phantom-select', 'phantom-seed', 'load-phantom', 'organ-select', 'weights-file']) {
    setDisabled(id, busy);
  }
  setDisabled('weights-clear', busy || !app.weights);
  setDisabled('reconstruct', busy || !app.engine || !app.volume);
  setDisabled('stage-slider', busy || !hasRec);
  for (const id of ['xray', 'clip-enabled', 'clip-axis', 'clip-position', 'clip-flip']) {
    setDisabled(id, busy || !hasViewer);
  }
  setDisabled('reset-view', !hasViewer);
  legend.setDisabled(busy || !hasViewer);
  // The slices show the loaded scan, or its reconstruction with the overlays.
  for (const id of ['slice-index-0', 'slice-index-1', 'slice-index-2']) setDisabled(id, busy || !slices.source);
  for (const id of ['slice-seg', 'slice-outline']) setDisabled(id, busy || !slices.isRec);
  for (const f of EXPORT_FORMATS) setDisabled(`export-${f}`, busy || !hasRec);
  setDisabled('export-seg', busy || !hasRec);
  document.body.classList.toggle('busy', busy);
  document.body.setAttribute('aria-busy', busy ? 'true' : 'false');
}

/** The state to return to when nothing runs and no error is shown. */
function restingState() {
  return app.rec ? 'done' : 'ready';
}

/**
 * Runs one user action: disables the controls, sets the state, lets the page repaint, runs
 * `fn`, clears the error on success or shows it on failure, and always re-enables the page.
 * `fn` returns the state to show afterwards (default: the resting state).
 */
async function runAction(state, fn, context) {
  if (app.busy) return false;
  app.busy = true;
  const before = document.body.dataset.state;
  if (state) setState(state);
  refreshControls();
  try {
    if (state) await nextPaint();
    const after = await fn();
    clearError();
    setState(after ?? (state ? restingState() : before === 'error' ? restingState() : before));
    return true;
  } catch (err) {
    showError(err, context);
    setState('error');
    return false;
  } finally {
    app.busy = false;
    refreshControls();
  }
}

// ---------------------------------------------------------------- volume

function setVolume(vol) {
  const old = app.volume;
  app.volume = vol;
  byId('volume-name').textContent = vol.name();
  const info = byId('volume-info');
  info.textContent = vol.describe();
  info.title = vol.has_truth() ? `${vol.name()} — a phantom with exact labels (Dice is reported)` : vol.name();
  const organ = vol.organ();
  if (organ) selectOrgan(organ);
  // The scan itself on the slice views (the region is drawn on it), until it is reconstructed.
  slices.setVolume(vol);
  region.volumeChanged();
  if (old && old !== vol) old.free?.();
}

function selectOrgan(organ) {
  const sel = byId('organ-select');
  if ([...sel.options].some((o) => o.value === organ)) sel.value = organ;
}

// One file, a MetaImage .mhd or NRRD .nhdr with its data file (the engine picks the header and
// the file it names; others are ignored), or the files of a DICOM series (a dropped or chosen
// folder).
async function openVolumeFiles(files) {
  const names = files.map((f) => f.name);
  const what = files.length > 3 ? `${names[0]} and ${files.length - 1} more files` : names.join(' + ');
  await runAction('loading', async () => {
    if (files.length > MAX_DROPPED_FILES) {
      throw namedError('Argument', `${files.length} files dropped: open one scan at a time (one DICOM series, or a header with its data file).`);
    }
    const total = files.reduce((n, f) => n + f.size, 0);
    if (total > app.limits.max_file_bytes) {
      throw namedError(
        'InputTooLarge',
        `the ${files.length} files hold ${(total / 1e6).toFixed(0)} MB; the page reads up to ${(app.limits.max_file_bytes / 1e6).toFixed(0)} MB at once (drop one series, or use the command-line printmesh).`,
      );
    }
    const bytes = [];
    for (const f of files) bytes.push(await readFileBytes(f, app.limits.max_file_bytes));
    const vol = files.length === 1 ? app.pm.load_volume(names[0], bytes[0]) : app.pm.load_volume_files(names, bytes);
    setVolume(vol);
  }, `opening ${what}`);
}

async function loadPhantom() {
  const organ = byId('phantom-select').value;
  const seedInput = byId('phantom-seed');
  let seed = Math.floor(Number(seedInput.value));
  if (!Number.isFinite(seed) || seed < 0) {
    seed = 1000;
    seedInput.value = '1000';
  }
  await runAction('loading', async () => {
    const vol = app.pm.phantom_volume(organ, seed);
    setVolume(vol);
    selectOrgan(organ);
  }, `phantom ${organ}:${seed}`);
}

// ---------------------------------------------------------------- weights

async function openWeightsFile(file) {
  await runAction(null, async () => {
    const bytes = await readFileBytes(file, app.limits.max_file_bytes);
    app.weights = { name: file.name, bytes };
    const label = byId('weights-name');
    label.textContent = `${file.name} (${fmtBytes(bytes.length)})`;
    label.classList.add('custom');
  }, `weights ${file.name}`);
}

function clearWeights() {
  app.weights = null;
  clearWeightsInput();
  const label = byId('weights-name');
  label.textContent = 'shipped model';
  label.classList.remove('custom');
  refreshControls();
}

// ---------------------------------------------------------------- reconstruction

async function reconstruct() {
  const organ = byId('organ-select').value;
  await runAction('reconstructing', async () => {
    progress.start();
    let rec;
    try {
      rec = await reconstructOnce(organ);
    } catch (err) {
      if (!retryOnCpu(err)) {
        progress.finish(false);
        throw err;
      }
      // The WebGPU device failed (lost: driver reset, GPU process crash, destroyed; or out of
      // memory): it cannot be started again in this page, so go on with the CPU backend rather
      // than leave the user stuck, and say so (#backend, a note above the steps, the console).
      const why = `WebGPU failed (${err.name}: ${String(err.message).split('\n')[0]})`;
      console.warn(`printmesh: ${why}; reconstructing again on the CPU backend`);
      progress.finish(false);
      app.engine = await app.pm.create_engine('cpu');
      showBackend(`${why}: running on the CPU now`);
      progress.start();
      progress.note(`${why}: reconstructing again on the CPU backend.`);
      try {
        rec = await reconstructOnce(organ);
      } catch (again) {
        progress.finish(false);
        throw again;
      }
    }
    const wall = progress.finish(true);
    const stats = JSON.parse(rec.stats_json());
    progress.showTimings(stats, wall);
    await adoptReconstruction(rec, stats);
    return 'done';
  }, `reconstructing ${organ}`);
}

/**
 * Whether a failed reconstruction should run again on the CPU: a device failure
 * (`BackendError`: lost device, out of memory, a failed read-back) or a wasm trap
 * (`RuntimeError`: burn's WebGPU runtime panics on some device errors) while on WebGPU.
 */
function retryOnCpu(err) {
  return app.engine?.backend() === 'webgpu' && ['BackendError', 'RuntimeError'].includes(err?.name);
}

function reconstructOnce(organ) {
  const roi = byId('roi').value.trim() || null;
  return app.pm.reconstruct(app.engine, app.volume, organ, app.weights?.bytes ?? null, progress.callback(), byId('untangle').checked, roi);
}

async function adoptReconstruction(rec, stats) {
  const old = app.rec;
  app.rec = rec;
  app.stats = stats;

  const n = rec.stage_count();
  const slider = byId('stage-slider');
  slider.min = '0';
  slider.max = String(Math.max(0, n - 1));
  slider.value = String(Math.max(0, n - 1));
  app.stage = Math.max(0, n - 1);
  updateStageName();

  legend.build(stats.classes);
  slices.setReconstruction(rec);
  showMetrics(stats);
  if (old && old !== rec) old.free?.();

  // Last, and not caught here: a failure to show the mesh is this action's error.
  if (app.view.available) {
    byId('viewer-empty').hidden = true;
    await app.view.show(rec, app.stage, pushDisplaySettings);
  }
}

function updateStageName() {
  const n = app.rec ? app.rec.stage_count() : 0;
  byId('stage-name').textContent = app.rec ? `${app.rec.stage_name(app.stage)} (${app.stage + 1}/${n})` : '—';
}

function showStage(i) {
  if (!app.rec) return;
  app.stage = i;
  updateStageName();
  app.view.apply((v) => {
    v.show(app.rec, i);
    pushDisplaySettings(v);
  }, 'showing the stage');
}

/** Pushes the legend, x-ray and clip settings to the viewer (after a new mesh or stage). */
function pushDisplaySettings(v) {
  legend.forEachVisibility((id, on) => v.set_class_visible(id, on));
  v.set_xray(byId('xray').checked);
  pushClip(v);
}

function pushClip(v) {
  const pos = Number(byId('clip-position').value);
  byId('clip-position-value').textContent = pos.toFixed(2);
  v.set_clip(byId('clip-enabled').checked, Number(byId('clip-axis').value), pos, byId('clip-flip').checked);
}

function applyClip() {
  const pos = Number(byId('clip-position').value);
  byId('clip-position-value').textContent = pos.toFixed(2);
  app.view.apply(pushClip, 'clip plane');
}

// ---------------------------------------------------------------- export

function exportBase() {
  return `${baseName(app.stats?.scan?.name ?? app.volume?.name())}_mesh`;
}

async function exportMesh(format) {
  await runAction(null, async () => {
    const files = app.rec.export_mesh(format, app.stage);
    await downloadAll(exportBase(), Array.from(files), format);
  }, `exporting ${format.toUpperCase()}`);
}

async function exportSegmentation() {
  await runAction(null, async () => {
    const bytes = app.rec.segmentation_nifti();
    const base = baseName(app.stats?.scan?.name ?? app.volume?.name());
    await downloadAll(`${base}_seg`, [['', bytes]], 'nii.gz');
  }, 'exporting the segmentation');
}

// ---------------------------------------------------------------- start

function wireControls() {
  byId('load-phantom').addEventListener('click', loadPhantom);
  byId('weights-clear').addEventListener('click', clearWeights);
  byId('reconstruct').addEventListener('click', reconstruct);
  byId('stage-slider').addEventListener('input', (e) => showStage(Number(e.target.value)));
  byId('xray').addEventListener('change', (e) => app.view.apply((v) => v.set_xray(e.target.checked), 'x-ray'));
  for (const id of ['clip-enabled', 'clip-axis', 'clip-flip']) byId(id).addEventListener('change', applyClip);
  byId('clip-position').addEventListener('input', applyClip);
  byId('reset-view').addEventListener('click', () => app.view.resetView());
  for (const f of EXPORT_FORMATS) byId(`export-${f}`).addEventListener('click', () => exportMesh(f));
  byId('export-seg').addEventListener('click', exportSegmentation);
  initInput({
    onVolumeFiles: openVolumeFiles,
    onWeightsFile: openWeightsFile,
    canAccept: () => !app.busy && !!app.pm,
  });
}

function fillOrganSelects(organs) {
  for (const id of ['organ-select', 'phantom-select']) {
    const sel = byId(id);
    const keep = sel.value;
    sel.replaceChildren(...organs.map((o) => new Option(o, o)));
    sel.value = organs.includes(keep) ? keep : organs[0];
  }
}

/** `?backend=webgpu|cpu` (anything else, or none: automatic). */
function requestedBackend() {
  const v = (new URLSearchParams(location.search).get('backend') ?? '').trim().toLowerCase();
  return ['webgpu', 'cpu'].includes(v) ? v : 'auto';
}

/** #backend: which backend runs and why (the engine's detail, or `reason` after a failure). */
function showBackend(reason = null) {
  const el = byId('backend');
  const kind = app.engine.backend();
  let text;
  if (kind === 'webgpu') {
    text = `WebGPU — ${app.engine.detail()}`;
  } else if (reason) {
    text = `CPU (wasm) — ${reason}`;
  } else if (app.engine.requested() === 'cpu') {
    text = 'CPU (wasm) — requested with ?backend=cpu';
  } else {
    text = `CPU (wasm) — ${app.engine.detail()}`;
    if (app.engine.software_adapter() && app.engine.requested() === 'auto') text += ' (?backend=webgpu uses it anyway)';
  }
  el.textContent = text;
  el.className = `backend ${kind === 'webgpu' ? 'is-gpu' : 'is-cpu'}`;
  el.title = text;
}

async function start() {
  setState('starting');
  capturePanics();
  initErrors();
  legend = new Legend((id, on) => app.view?.apply((v) => v.set_class_visible(id, on), 'class visibility'));
  slices = new SliceViews((err, ctx) => showError(err, ctx));
  region = new RegionTool(slices, { getVolume: () => app.volume, canEdit: () => !app.busy });
  wireControls();
  refreshControls();
  window.addEventListener('unhandledrejection', (e) => showError(e.reason, 'unexpected'));
  window.addEventListener('error', (e) => {
    // Benign browser notice, not an error of the page.
    if (/ResizeObserver loop/.test(String(e.message))) return;
    showError(e.error ?? e.message, 'unexpected');
  });

  // The wasm module (dynamic import, so that a missing build gives a readable message).
  let pm;
  try {
    pm = await import('./pkg/printmesh.js');
    await pm.default();
  } catch (err) {
    showError(namedError(err?.name === 'RuntimeError' ? 'RuntimeError' : 'LoadError',
      `The printmesh wasm module could not be loaded (${err?.message ?? err}). Build it with www/build.sh.`));
    byId('backend').textContent = 'not loaded';
    setState('error');
    return;
  }
  app.pm = pm;
  try {
    byId('app-version').textContent = `v${pm.version()}`;
    app.limits = pm.limits();
    const organs = Array.from(pm.organs());
    if (organs.length) fillOrganSelects(organs);
  } catch (err) {
    showError(err, 'module info');
  }

  const requested = requestedBackend();
  byId('backend').textContent = { auto: 'starting (choosing the backend)…', webgpu: 'starting (WebGPU requested)…', cpu: 'starting (CPU requested)…' }[requested];
  try {
    app.engine = await pm.create_engine(requested);
    showBackend();
  } catch (err) {
    app.engine = null;
    byId('backend').textContent = 'unavailable';
    byId('backend').className = 'backend is-error';
    showError(err, 'starting the compute engine');
  }

  app.view = new View3D(pm, (err, ctx) => showError(err, ctx));
  app.view.onRetired = () => refreshControls();
  await app.view.create();

  app.busy = false;
  refreshControls();
  setState(app.engine ? 'ready' : 'error');
}

start();

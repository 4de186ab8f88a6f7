// printmesh page: the entry module. Loads the wasm module (www/pkg, built by www/build.sh),
// starts the compute worker and the 3D viewer, and wires the controls to the API of
// www/API.md. Everything runs in this browser; nothing is uploaded or fetched from elsewhere.
//
// Reading scans, reconstructing and exporting run in the compute worker (www/worker.js,
// through www/compute.js), so the page repaints, orbits the shown mesh and can cancel while
// they run. The page instantiates the same wasm module too, for what it shows: the scan and
// the reconstruction come back as transfer objects and are kept here as wasm objects, so the
// slice views, the region drawn on them and the 3D view keep their synchronous calls (asking
// the worker for every slice image would make them asynchronous, and leave nothing to show
// while it is busy or after a Cancel terminated it). That costs a second copy of the scan,
// the worker's, which the worker needs for the next reconstruction anyway; the reconstruction
// lives here only (the worker frees its copy once sent).
import { byId, setState, nextPaint, fmtBytes } from './ui/dom.js';
import { showError, clearError, initErrors, namedError } from './ui/errors.js';
import { capturePanics } from './panics.js';
import { Compute } from './compute.js';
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
  pm: null, // the wasm module, on the page
  compute: null, // the compute worker (Compute)
  engine: null, // its engine: { backend, requested, detail, adapter, softwareAdapter }
  fallback: null, // why the page went on with the CPU after WebGPU failed, or null
  view: null, // View3D
  volume: null,
  volumeId: 0, // the page's id for `volume` (the worker holds a scan under its id)
  scanFiles: null, // the File objects the shown scan was read from (the series picker reads them again)
  rec: null,
  marked: null, // what a reconstruction that found no organ marked (a MarkedScan), while shown
  stats: null,
  weights: null, // { name, bytes } or null (shipped model)
  stage: 0,
  busy: true,
  running: false, // a reconstruction runs (Cancel is enabled)
  limits: { max_voxels: 0, max_file_bytes: 0 },
  models: {}, // shipped model name → { source: "network" | "cache", bytes, ms }: this page's last fetch of it
};

// What the tests (and a curious user in the console) can see.
window.printmeshApp = {
  get stats() { return app.stats; },
  get backend() { return app.engine?.backend ?? null; },
  get backendDetail() { return app.engine?.detail ?? null; },
  get requestedBackend() { return app.engine?.requested ?? null; },
  get softwareAdapter() { return app.engine?.softwareAdapter ?? null; },
  get graphicsApi() { return app.view?.graphicsApi ?? null; },
  get volume() { return app.volume; },
  get reconstruction() { return app.rec; },
  get marked() { return app.marked; },
  get viewer() { return app.view?.viewer ?? null; },
  get engine() { return app.engine; },
  get worker() { return app.compute?.worker ?? null; },
  get stage() { return app.stage; },
  get state() { return document.body.dataset.state; },
  get models() { return { ...app.models }; },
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
  for (const id of ['volume-file', 'series-select', 'phantom-select', 'phantom-seed', 'load-phantom', 'organ-select', 'weights-file']) {
    setDisabled(id, busy);
  }
  setDisabled('weights-clear', busy || !app.weights);
  setDisabled('reconstruct', busy || !app.engine || !app.volume);
  setDisabled('cancel', !app.running);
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
  refreshSide();
  document.body.classList.toggle('busy', busy);
  document.body.setAttribute('aria-busy', busy ? 'true' : 'false');
}

/**
 * The side picker shows for an organ of a pair (the hippocampus) and stands aside while a
 * region is given: the region already says where to look.
 */
function refreshSide() {
  byId('side-field').hidden = !sideApplies().paired;
  setDisabled('side-select', app.busy || !sideApplies().applies);
}

/** Whether the organ chosen is one of a pair, and whether a side applies (no region given). */
function sideApplies() {
  const paired = (app.pairedOrgans ?? []).includes(byId('organ-select').value);
  return { paired, applies: paired && !byId('roi').value.trim() };
}

/** The side asked for: "left", "right", or null (either; none for an unpaired organ or with a region). */
function chosenSide() {
  return sideApplies().applies ? byId('side-select').value || null : null;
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
    if (err?.name === 'Cancelled') {
      // Stopped by the user: not an error; what was shown before stays.
      clearError();
      setState(restingState());
    } else {
      showError(err, context);
      setState('error');
    }
    return false;
  } finally {
    app.busy = false;
    refreshControls();
  }
}

// ---------------------------------------------------------------- volume

// Ids of the scans read: the worker holds the last one under its id.
let scansRead = 0;

/** Reads a scan in the worker (`op` with `args`) and shows it. */
async function readScan(op, args) {
  const id = ++scansRead;
  const transfer = await app.compute.call(op, { id, ...args });
  app.compute.scanId = id;
  setVolume(app.pm.volume_from_transfer(transfer), id);
}

function setVolume(vol, id) {
  const old = app.volume;
  app.volume = vol;
  app.volumeId = id;
  byId('volume-name').textContent = vol.name();
  const info = byId('volume-info');
  info.textContent = vol.describe();
  info.title = vol.has_truth() ? `${vol.name()} — a phantom with exact labels (Dice is reported)` : vol.name();
  showSeries(vol);
  const organ = vol.organ();
  if (organ) selectOrgan(organ);
  // The scan itself on the slice views (the region is drawn on it), until it is reconstructed.
  slices.setVolume(vol);
  dropMarks();
  region.volumeChanged();
  if (old && old !== vol) old.free?.();
}

// A DICOM file set of several series (a scout beside the volume, several sequences of one
// study): the picker lists them all, the one read selected; others are read on choice.
function showSeries(vol) {
  const series = vol.series();
  const field = byId('series-field');
  field.hidden = series.length < 2;
  const sel = byId('series-select');
  sel.replaceChildren(...series.map((s) => {
    const option = document.createElement('option');
    option.value = s.uid;
    option.textContent = s.label;
    option.title = s.uid ? `Series Instance UID ${s.uid}` : 'no Series Instance UID';
    return option;
  }));
  if (series.length) sel.value = vol.series_uid() ?? '';
}

async function chooseSeries() {
  const sel = byId('series-select');
  const uid = sel.value;
  const label = sel.selectedOptions[0]?.textContent ?? uid;
  const ok = await runAction('loading', () => readScan('openFiles', { files: app.scanFiles, series: uid }), `series ${label}`);
  // Not read: the picker shows the series still loaded.
  if (!ok && app.volume) sel.value = app.volume.series_uid() ?? '';
}

function selectOrgan(organ) {
  const sel = byId('organ-select');
  if ([...sel.options].some((o) => o.value === organ)) sel.value = organ;
  refreshSide();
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
    await readScan('openFiles', { files });
    // Kept (File objects: references, not copies) for the series picker.
    app.scanFiles = files;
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
    await readScan('phantom', { organ, seed });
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
    app.running = true;
    refreshControls();
    try {
      let rec;
      try {
        rec = await reconstructOnce(organ);
      } catch (err) {
        if (!retryOnCpu(err)) throw err;
        // The WebGPU device failed (lost: driver reset, GPU process crash, destroyed; or out of
        // memory): it cannot be started again in this page, so go on with the CPU backend (a
        // fresh worker) rather than leave the user stuck, and say so (#backend, a note above
        // the steps, the console).
        app.fallback = `WebGPU failed (${err.name}: ${String(err.message).split('\n')[0]})`;
        console.warn(`printmesh: ${app.fallback}; reconstructing again on the CPU backend`);
        progress.finish(false);
        await app.compute.start('cpu');
        progress.start();
        progress.note(`${app.fallback}: reconstructing again on the CPU backend.`);
        rec = await reconstructOnce(organ);
      }
      const wall = progress.finish(true);
      const stats = JSON.parse(rec.stats_json());
      progress.showTimings(stats, wall);
      // The CLI's `warning:` lines: where the scan does not look like the training data.
      for (const w of stats.warnings ?? []) progress.note(`Warning: ${w}.`);
      await nextPaint();
      await adoptReconstruction(rec, stats);
      return 'done';
    } catch (err) {
      if (err?.name === 'Cancelled') progress.cancel();
      else progress.finish(false);
      // Why the scan may not suit the model (e.g. beside "the heart was not found").
      for (const w of err?.warnings ?? []) progress.note(`Warning: ${w}.`);
      if (err?.marks) showMarks(err);
      throw err;
    } finally {
      app.running = false;
    }
  }, `reconstructing ${organ}`);
}

/**
 * The organ was not found: the slice views show what the network marked instead, over the
 * scan, at the slices that hold most of it, and the message says so (the overlay checkbox
 * hides them).
 */
function showMarks(err) {
  try {
    const marked = app.volume.with_marks(err.marks);
    slices.setReconstruction(marked);
    // The middle slices may miss a small marked region: show the slices that hold most of it.
    const busiest = marked.busiest_slices();
    if (busiest) slices.goTo(Array.from(busiest));
    dropMarks();
    app.marked = marked;
    err.message += ' The slice views show what the network marked instead, in magenta.';
  } catch (e) {
    console.warn('the marks of the failed reconstruction cannot be shown:', e);
  }
}

/** Frees the marks of a failed reconstruction once the slice views show something else. */
function dropMarks() {
  app.marked?.free();
  app.marked = null;
}

/**
 * Whether a failed reconstruction should run again on the CPU: a device failure
 * (`BackendError`: lost device, out of memory, a failed read-back) or a wasm trap
 * (`RuntimeError`: burn's WebGPU runtime panics on some device errors) while on WebGPU.
 */
function retryOnCpu(err) {
  return app.engine?.backend === 'webgpu' && ['BackendError', 'RuntimeError'].includes(err?.name);
}

/** Reconstructs the shown scan in the worker; resolves to the page's Reconstruction of it. */
async function reconstructOnce(organ) {
  if (app.compute.scanId !== app.volumeId) {
    // A fresh worker (after Cancel, a panic, the switch to the CPU) has no scan yet.
    await app.compute.call('putVolume', { id: app.volumeId, volume: app.volume.to_transfer() }, { move: true });
    app.compute.scanId = app.volumeId;
  }
  const args = {
    id: app.volumeId,
    organ,
    weights: app.weights?.bytes ?? null,
    untangle: byId('untangle').checked,
    fit: byId('fit').checked,
    roi: byId('roi').value.trim() || null,
    side: chosenSide(),
  };
  const onProgress = (step, model) => {
    progress.step(step, model);
    if (model?.done) app.models[model.name] = { source: model.source, bytes: model.total, ms: model.ms };
  };
  const transfer = await app.compute.call('reconstruct', args, { onProgress });
  return app.pm.reconstruction_from_transfer(transfer, app.volume);
}

/** Cancel: stops the worker's reconstruction at once; the page keeps what it showed. */
function cancel() {
  if (app.running) app.compute.cancel();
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

  // In short tasks with a frame between them, so the page keeps repainting: the tables, the
  // slices (drawn in the next frame), then the 3D view; the old reconstruction is freed once
  // nothing shows it.
  legend.build(stats.classes);
  showMetrics(stats);
  await nextPaint();
  slices.setReconstruction(rec);
  dropMarks();
  await nextPaint();

  // Not caught here: a failure to show the mesh is this action's error.
  if (app.view.available) {
    byId('viewer-empty').hidden = true;
    await app.view.show(rec, app.stage, pushDisplaySettings);
  }
  if (old && old !== rec) old.free?.();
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
    const mesh = app.rec.stage_transfer(app.stage);
    const files = await app.compute.call('exportMesh', { mesh, format }, { move: true });
    await downloadAll(exportBase(), files, format);
  }, `exporting ${format.toUpperCase()}`);
}

async function exportSegmentation() {
  await runAction(null, async () => {
    const labels = app.rec.segmentation_transfer();
    const bytes = await app.compute.call('exportSegmentation', { labels }, { move: true });
    const base = baseName(app.stats?.scan?.name ?? app.volume?.name());
    await downloadAll(`${base}_seg`, [['', bytes]], 'nii.gz');
  }, 'exporting the segmentation');
}

// ---------------------------------------------------------------- start

function wireControls() {
  byId('load-phantom').addEventListener('click', loadPhantom);
  byId('series-select').addEventListener('change', chooseSeries);
  byId('organ-select').addEventListener('change', refreshSide);
  byId('weights-clear').addEventListener('click', clearWeights);
  byId('reconstruct').addEventListener('click', reconstruct);
  byId('cancel').addEventListener('click', cancel);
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

/** #backend: which backend runs and why (the worker's engine, or why it went on with the CPU). */
function showBackend() {
  const el = byId('backend');
  const e = app.engine;
  let text;
  if (e.backend === 'webgpu') {
    text = `WebGPU — ${e.detail}`;
  } else if (app.fallback) {
    text = `CPU (wasm) — ${app.fallback}: running on the CPU now`;
  } else if (e.requested === 'cpu') {
    text = 'CPU (wasm) — requested with ?backend=cpu';
  } else {
    text = `CPU (wasm) — ${e.detail}`;
    if (e.softwareAdapter && e.requested === 'auto') text += ' (?backend=webgpu uses it anyway)';
  }
  el.textContent = text;
  el.className = `backend ${e.backend === 'webgpu' ? 'is-gpu' : 'is-cpu'}`;
  el.title = text;
}

async function start() {
  setState('starting');
  capturePanics();
  initErrors();
  legend = new Legend((id, on) => app.view?.apply((v) => v.set_class_visible(id, on), 'class visibility'));
  slices = new SliceViews((err, ctx) => showError(err, ctx));
  region = new RegionTool(slices, { getVolume: () => app.volume, canEdit: () => !app.busy, onChange: refreshSide });
  wireControls();
  refreshControls();
  window.addEventListener('unhandledrejection', (e) => showError(e.reason, 'unexpected'));
  window.addEventListener('error', (e) => {
    // Benign browser notice, not an error of the page.
    if (/ResizeObserver loop/.test(String(e.message))) return;
    showError(e.error ?? e.message, 'unexpected');
  });

  // The wasm module (dynamic import, so that a missing build gives a readable message),
  // compiled once for the page and the compute worker.
  let pm;
  let module;
  try {
    pm = await import('./pkg/printmesh.js');
    module = await WebAssembly.compileStreaming(fetch(new URL('./pkg/printmesh_bg.wasm', import.meta.url)));
    await pm.default({ module_or_path: module });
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
    app.pairedOrgans = Array.from(pm.paired_organs());
    refreshSide();
  } catch (err) {
    showError(err, 'module info');
  }

  const requested = requestedBackend();
  byId('backend').textContent = { auto: 'starting (choosing the backend)…', webgpu: 'starting (WebGPU requested)…', cpu: 'starting (CPU requested)…' }[requested];
  app.compute = new Compute(module, requested, (engine) => {
    app.engine = engine;
    showBackend();
    refreshControls();
  });
  try {
    await app.compute.start();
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

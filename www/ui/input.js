// Getting files into the page: the file pickers and drag & drop anywhere on the page.
// Files are read locally (File.arrayBuffer); nothing is ever uploaded.
import { byId } from './dom.js';
import { namedError } from './errors.js';

export function isWeightsFile(name) {
  return name.toLowerCase().endsWith('.safetensors');
}

/** Reads a File into a Uint8Array, refusing files above `maxBytes` before reading them. */
export async function readFileBytes(file, maxBytes) {
  if (maxBytes && file.size > maxBytes) {
    throw namedError(
      'InputTooLarge',
      `${file.name} is ${(file.size / 1e6).toFixed(1)} MB; the page accepts files up to ${(maxBytes / 1e6).toFixed(0)} MB.`,
    );
  }
  const buf = await file.arrayBuffer();
  return new Uint8Array(buf);
}

/**
 * Wires #volume-file, #weights-file and page-wide drag & drop.
 * handlers: { onVolumeFiles(files), onWeightsFile(file), canAccept() }; a scan may come as
 * several files (a MetaImage .mhd and its data file), so volumes arrive as an array.
 */
export function initInput({ onVolumeFiles, onWeightsFile, canAccept }) {
  const volumeInput = byId('volume-file');
  const folderInput = byId('volume-folder');
  const weightsInput = byId('weights-file');
  const overlay = byId('drop-overlay');

  volumeInput.addEventListener('change', () => {
    const files = Array.from(volumeInput.files ?? []);
    // Reset so that choosing the same file again fires `change` again.
    volumeInput.value = '';
    if (files.length) onVolumeFiles(files);
  });
  folderInput.addEventListener('change', () => {
    // A chosen folder (a DICOM series): every file in it and its subfolders.
    const files = Array.from(folderInput.files ?? []).filter((f) => !isHidden(f.name));
    folderInput.value = '';
    if (files.length) onVolumeFiles(files);
  });
  weightsInput.addEventListener('change', () => {
    const f = weightsInput.files?.[0];
    if (f) onWeightsFile(f);
  });

  // Drag & drop anywhere: a counter copes with dragenter/dragleave pairs of child elements.
  let depth = 0;
  const hasFiles = (e) => Array.from(e.dataTransfer?.types ?? []).includes('Files');
  const hide = () => {
    depth = 0;
    overlay.hidden = true;
    document.body.classList.remove('dragging');
  };
  document.addEventListener('dragenter', (e) => {
    if (!hasFiles(e)) return;
    e.preventDefault();
    depth += 1;
    overlay.hidden = false;
    document.body.classList.add('dragging');
  });
  document.addEventListener('dragover', (e) => {
    if (!hasFiles(e)) return;
    e.preventDefault(); // allows the drop (and stops the browser opening the file)
    e.dataTransfer.dropEffect = canAccept() ? 'copy' : 'none';
  });
  document.addEventListener('dragleave', (e) => {
    if (!hasFiles(e)) return;
    depth = Math.max(0, depth - 1);
    if (depth === 0 || e.relatedTarget === null) hide();
  });
  document.addEventListener('drop', (e) => {
    if (!hasFiles(e)) return;
    e.preventDefault();
    hide();
    if (!canAccept()) return;
    // A weights file and a scan may be dropped together: the weights are taken first. A
    // dropped folder (a DICOM series) gives the files inside it; the entries must be taken
    // before this handler returns, the files may be read later.
    const entries = Array.from(e.dataTransfer.items ?? [])
      .map((item) => item.webkitGetAsEntry?.())
      .filter(Boolean);
    const dropped = Array.from(e.dataTransfer.files ?? []);
    const listed = entries.some((entry) => entry.isDirectory) ? filesOfEntries(entries) : Promise.resolve(dropped);
    listed.then((files) => {
      const weights = files.find((f) => isWeightsFile(f.name));
      const scan = files.filter((f) => !isWeightsFile(f.name) && !isHidden(f.name));
      const done = weights ? onWeightsFile(weights) : null;
      if (scan.length) Promise.resolve(done).then(() => onVolumeFiles(scan));
    });
  });
  window.addEventListener('blur', hide);
}

/** Files the OS keeps beside a series (.DS_Store, Thumbs.db) are not part of it. */
function isHidden(name) {
  return name.startsWith('.') || name === 'Thumbs.db';
}

/** Every file under the dropped entries (folders walked recursively), as File objects. */
async function filesOfEntries(entries) {
  const files = [];
  const walk = async (entry) => {
    if (entry.isFile) {
      files.push(await new Promise((resolve, reject) => entry.file(resolve, reject)));
    } else if (entry.isDirectory) {
      const reader = entry.createReader();
      // readEntries returns the children in batches until an empty one.
      for (;;) {
        const batch = await new Promise((resolve, reject) => reader.readEntries(resolve, reject));
        if (!batch.length) break;
        for (const child of batch) await walk(child);
      }
    }
  };
  for (const entry of entries) await walk(entry);
  return files;
}

/** Clears the weights picker (back to the shipped model). */
export function clearWeightsInput() {
  byId('weights-file').value = '';
}

// Downloads: bytes → Blob → object URL → a temporary <a download>; the URL is revoked after.

const MIME = {
  glb: 'model/gltf-binary',
  obj: 'text/plain',
  ply: 'application/octet-stream',
  stl: 'model/stl',
  vtk: 'application/octet-stream',
  'nii.gz': 'application/gzip',
};

export function downloadBytes(fileName, bytes, ext) {
  const blob = new Blob([bytes], { type: MIME[ext] ?? 'application/octet-stream' });
  const url = URL.createObjectURL(blob);
  const a = document.createElement('a');
  a.href = url;
  a.download = fileName;
  a.rel = 'noopener';
  a.style.display = 'none';
  document.body.append(a);
  a.click();
  a.remove();
  // Give the browser time to start the download before the URL goes away.
  setTimeout(() => URL.revokeObjectURL(url), 4000);
}

/** "heart_1000.nii.gz" → "heart_1000"; keeps file-system-safe characters only. */
export function baseName(name) {
  let b = String(name || 'scan').split(/[\\/]/).pop();
  b = b.replace(/\.(nii\.gz|nii|nrrd|nhdr|mha|mhd|gz)$/i, '');
  b = b.replace(/[^A-Za-z0-9._-]+/g, '_').replace(/^[._]+/, '');
  return b || 'scan';
}

/** Downloads [suffix, bytes] pairs as <base><suffix>.<ext>, a little apart (several STL). */
export async function downloadAll(base, files, ext) {
  const names = [];
  for (const [i, entry] of files.entries()) {
    const [suffix, bytes] = entry;
    const name = `${base}${suffix ?? ''}.${ext}`;
    if (i > 0) await new Promise((r) => setTimeout(r, 150));
    downloadBytes(name, bytes, ext);
    names.push(name);
  }
  return names;
}

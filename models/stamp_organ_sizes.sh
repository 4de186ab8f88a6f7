#!/usr/bin/env bash
# Records the organ sizes seen in training (preprocessing.organ_size_mm: the smallest and largest
# side of the labels' world box, over the training cases) in the weights files of models trained
# before `printmesh train` recorded them (the lungs; and the hippocampus model since replaced). Only the header's metadata changes:
# the tensors' bytes stay as they are. The sizes are those `train` computes
# (LoadedCase::organ_size_mm, rounded to 0.01 mm), here from the same phantoms (seeds 0-59 of
# the configs' 64, the last 4 being validation), written by `printmesh phantom` and measured with
# nibabel; checked by reproducing the heart model's recorded [110.08, 135.15] from its phantoms.
# Usage: models/stamp_organ_sizes.sh [organ ...]   (default: lungs; the hippocampus model trained
# since records its own)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --locked --bin printmesh
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for organ in "${@:-lungs}"; do
  for o in $organ; do
    ./target/debug/printmesh phantom --organ "$o" --seed 0 --count 60 -o "$work/$o" >/dev/null
    python3 - "$work/$o/$o" 60 "models/$o.safetensors" <<'PY'
import json, struct, sys
import nibabel as nib, numpy as np

prefix, count, path = sys.argv[1], int(sys.argv[2]), sys.argv[3]

def size(f):
    # The labelled voxels' index box (centres, as VoxelBox::of_labels) through the affine.
    img = nib.load(f)
    idx = np.argwhere(np.asarray(img.dataobj) > 0)
    lo, hi = idx.min(0), idx.max(0)
    corners = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])])
    w = nib.affines.apply_affine(img.affine, corners)
    return round((w.max(0) - w.min(0)).max() * 100) / 100

sizes = [size(f"{prefix}_{i}_label.nii.gz") for i in range(count)]
raw = open(path, "rb").read()
n = struct.unpack("<Q", raw[:8])[0]
header = json.loads(raw[8:8 + n])
meta = json.loads(header["__metadata__"]["printmesh"])
meta["preprocessing"]["organ_size_mm"] = [min(sizes), max(sizes)]
header["__metadata__"]["printmesh"] = json.dumps(meta, separators=(",", ":"))
text = json.dumps(header, separators=(",", ":")).encode()
text += b" " * (-len(text) % 8)  # the data section stays 8-byte aligned
tmp = path + ".tmp"
with open(tmp, "wb") as f:
    f.write(struct.pack("<Q", len(text)) + text + raw[8 + n:])
import os
os.replace(tmp, path)
print(f"{path}: organ_size_mm {[min(sizes), max(sizes)]} over {count} training phantoms")
PY
  done
done

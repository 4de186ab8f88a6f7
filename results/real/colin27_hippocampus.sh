#!/usr/bin/env bash
# The shipped hippocampus model (or the weights given) on a REAL T1 brain: Colin27 (Debian
# mricron-data's ch2.nii.gz, 181×217×181 at 1 mm) against the AAL atlas drawn on that same brain
# (labels 37 Hippocampus_L, 38 Hippocampus_R). AAL has no head/body split, so the mesh's union
# of parts is scored per side (issue 12, item 6). Writes results/real/colin27_hippocampus.md.
# Needs the built CLI (cargo build) and Python 3 with numpy and nibabel; fetches the data with
# tests/tools/fetch_test_data.sh colin27 (into the data cache, never committed).
#
#   results/real/colin27_hippocampus.sh [WEIGHTS.safetensors[,LOCALISER.safetensors] | shipped ...]
#
# Rows per weights (default: the shipped model): `--roi` = each side's AAL box + 10 % (as a user
# would draw it), the right side's box + 40 % (drawn loosely), and the whole head given with
# `--organ hippocampus` only (the model reconstructs one hippocampus: that row is scored against
# the side the mesh lies in, by its centroid's x), and the whole head with `--side left` and
# `--side right`: the side asked for, the other side of the midline hidden. The shipped model trained on cases made from
# Colin27's LEFT hemisphere (models/colin27_cases.py); the right one it never saw.
set -euo pipefail
source "$(dirname "$0")/weights_args.sh"
cd "$(dirname "$0")/../.."
bin="${PRINTMESH_BIN:-${CARGO_TARGET_DIR:-target}/debug/printmesh}"
data="${PRINTMESH_DATA:-$HOME/.cache/printmesh/data}/mricron-data"
[ -s "$data/ch2.nii.gz" ] && [ -s "$data/aal.nii.gz" ] || tests/tools/fetch_test_data.sh colin27 >/dev/null
work="$(mktemp -d)"; trap 'rm -rf "$work"' EXIT
scan="$data/ch2.nii.gz"

python3 - "$data/aal.nii.gz" "$scan" "$work" <<'PY'
import sys
import nibabel as nib, numpy as np
aal = nib.load(sys.argv[1])
labels = np.asarray(aal.dataobj)
for value, side in ((37, "left"), (38, "right")):
    nib.save(nib.Nifti1Image((labels == value).astype(np.uint8), aal.affine),
             f"{sys.argv[3]}/{side}.nii.gz")
PY
for side in left right; do
  python3 tests/tools/mask_box.py "$work/$side.nii.gz" > "$work/$side.roi"
done
python3 tests/tools/mask_box.py "$work/right.nii.gz" 0.4 > "$work/right_loose.roi"

# One run per weights, input and mask; runs.tsv: weights, input, mask side, exit status, seconds.
n=0
for i in "${!given[@]}"; do
  read -r -a wargs <<< "${model_args[$i]}"
  for input in left right right_loose side_left side_right whole; do
    args=()
    case "$input" in
      whole) ;;
      side_*) args=(--side "${input#side_}") ;;
      *) args=(--roi "$(cat "$work/$input.roi")") ;;
    esac
    for side in left right; do
      [ "$input" = whole ] || [ "${input#side_}" = "$side" ] || [ "${input%%_*}" = "$side" ] || continue
      mask="$work/$side.nii.gz"
      t0=$SECONDS; rc=0
      "$bin" reconstruct "$scan" --organ hippocampus "${wargs[@]}" "${args[@]}" \
        --organ-mask "$mask" -o "$work/run$n.glb" > "$work/run$n.log" 2>&1 || rc=$?
      printf '%s\t%s\t%s\t%s\t%s\n' "${given[$i]}" "$input" "$side" "$rc" "$((SECONDS - t0))" >> "$work/runs.tsv"
      n=$((n + 1))
    done
  done
done

out=results/real/colin27_hippocampus.md
python3 - "$work" "$data/aal.nii.gz" > "$out.tmp" <<'PY'
import os, sys
import nibabel as nib, numpy as np

sys.path.insert(0, "tests/tools")
from glb_parts import part_centroids  # noqa: E402
from reconstruct_log import organ_mask, validity  # noqa: E402

work, aal_path = sys.argv[1:3]
PARTS = ["anterior", "posterior"]
aal = nib.load(aal_path)
labels = np.asarray(aal.dataobj)
mask = {}
for value, side in ((37, "left"), (38, "right")):
    idx = np.argwhere(labels == value)
    mask[side] = {"centroid": (aal.affine @ np.append(idx.mean(0), 1))[:3],
                  "ml": len(idx) * abs(np.linalg.det(aal.affine[:3, :3])) / 1000}
rois = {s: open(os.path.join(work, f"{s}.roi")).read().strip()
        for s in ("left", "right", "right_loose")}
ROI_NAME = {"left": "left AAL box + 10 %", "right": "right AAL box + 10 %",
            "right_loose": "right AAL box + 40 %, drawn loosely"}

runs = [line.rstrip("\n").split("\t") for line in open(os.path.join(work, "runs.tsv"))]
rows = []
for n, (weights, inp, side, rc, secs) in enumerate(runs):
    log = open(os.path.join(work, f"run{n}.log")).read()
    glb = os.path.join(work, f"run{n}.glb")
    cen = part_centroids(glb, PARTS) if rc == "0" and os.path.exists(glb) else {}
    if inp == "whole" and rc == "0":
        # The whole-head rows: keep the side the mesh lies in (left hemisphere: x < 0 in RAS).
        mesh_side = "left" if np.mean([c[0] for c in cen.values()]) < 0 else "right"
        if side != mesh_side:
            continue
    label = {"whole": "whole head, `--organ hippocampus` only",
             "side_left": "whole head, `--side left`",
             "side_right": "whole head, `--side right`",
             }.get(inp) or f"`--roi {rois[inp]}` ({ROI_NAME[inp]})"
    if weights != "shipped":
        label = f"`{weights}`: {label}"
    if rc != "0":
        if inp == "whole" and side == "right":
            continue  # a failed whole-head run is listed once
        err = log.strip().splitlines()[-1] if log.strip() else "no output"
        rows.append(f"| {label} | – | failed (exit {rc}: {err.replace('|', '/')}) |||||| {secs} |")
        continue
    union, inside, mesh_ml = organ_mask(log)
    valid = validity(log)
    if all(p in cen for p in PARTS):
        order = "yes" if cen["anterior"][1] > cen["posterior"][1] else "no"
        union_c = (cen["anterior"] + cen["posterior"]) / 2
        off = f"{np.linalg.norm(union_c - mask[side]['centroid']):.0f}"
    else:
        order, off = "–", "–"
    rows.append(f"| {label} | {side} | {union} | {inside} | {mesh_ml} | {mask[side]['ml']:.1f} | "
                f"{valid} | {order} | {off} | {secs} |")

print("""# The shipped hippocampus model on a real T1 brain (Colin27, AAL hippocampi)

Written by `results/real/colin27_hippocampus.sh` (issue 12, item 6).

**Held out: the right hippocampus only.** The shipped hippocampus model and its localiser were
trained on cases made from this brain's LEFT hemisphere (`models/colin27_cases.py`: its T1 and
AAL's left hippocampus, deformed and re-imaged; no case shows a voxel right of the midline), so
the left rows are a training case. The right hippocampus (AAL 38) and the right hemisphere's
image were never in training: a hippocampus the model never saw, of the same subject and scan.
It was looked at once while the recipe was chosen: a first model trained on these cases alone
did well on the right side's box but grew on looser boxes (on both sides), which is why the
shipped model also sees whole cases (`full_view_fraction`, results/hippocampus/colin27/). The
whole-head rows show both hemispheres; `--side` hides the other side of the midline (the mean
x of the head's voxels) from 10 mm past it on.

**Scan.** Colin27 (`ch2.nii.gz` of Debian's `mricron-data`): a real T1-weighted MR of one
subject (the average of 27 scans), 181 × 217 × 181 voxels at 1 mm, stored RAS. **Reference:**
the AAL atlas (`aal.nii.gz`, same grid), drawn by hand on this brain (Tzourio-Mazoyer et al.
2002): 37 Hippocampus_L, 38 Hippocampus_R. AAL's hippocampi are generous (about 7.5 mL each,
against the 3–4 mL of a hippocampus in MSD Task04-style labels) and have no head/body split, so
only the union of the mesh's two parts is scored, per side. The model reconstructs one
hippocampus: the whole-head row without `--side` is scored against the side its mesh lies in.

**Columns.** Union Dice and the share of the mesh's volume inside that side's AAL hippocampus,
as `--organ-mask` prints them; the mesh's and the mask's volumes; the CLI's validity check;
whether the anterior part (head) lies anterior of the posterior part (body and tail), by the
area-weighted centroids of their closed surfaces in the written `.glb` (RAS world mm); how far
the mean of the two part centroids lies from the AAL side's centroid (mm); seconds per run.
Rows named `…+nofit` are the decoder's own mesh (`reconstruct --no-fit`); every other row is
fitted to the U-Net's probabilities, as `reconstruct` does by default (`results/fit/`).

| input | side | union Dice | mesh inside the hippocampus | mesh mL | AAL mL | valid | head anterior of body | centroid off (mm) | s |
|---|---|---|---|---|---|---|---|---|---|""")
print("\n".join(rows))
PY
mv "$out.tmp" "$out"
cat "$out"

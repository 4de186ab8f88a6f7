# Sourced by results/real/{colin27,mni152}_hippocampus.sh: runs the hippocampus model(s) named
# by the script's arguments (weights_args.sh) on a real T1 brain and writes a table scored
# against AAL's hippocampi (37 Hippocampus_L, 38 Hippocampus_R) on the scan's grid. AAL has no
# head/body split, so the union of the mesh's two parts is scored, per side. The caller sets:
#   scan    the T1 (NIfTI);  labels  AAL on the scan's grid (NIfTI);  out  the table (.md);
#   loose   the sides whose box is also given drawn loosely (AAL box + 40 %);
#   intro   the table's heading and prose (Markdown), written before the table;
#   and may define after_rows, a function whose output follows the table (it may use $work).
# Rows per weights: `--roi` = each side's AAL box + 10 % (as a user would draw it), the loose
# boxes, the whole head given with `--organ hippocampus` only (the model reconstructs one
# hippocampus: that row is scored against the side the mesh lies in, by its centroid's x), and
# the whole head with `--side left` and `--side right` (the other side of the midline hidden).
bin="${PRINTMESH_BIN:-${CARGO_TARGET_DIR:-target}/debug/printmesh}"
work="$(mktemp -d)"; trap 'rm -rf "$work"' EXIT

python3 - "$labels" "$work" <<'PY'
import sys
import nibabel as nib, numpy as np
aal = nib.load(sys.argv[1])
labels = np.asarray(aal.dataobj)
for value, side in ((37, "left"), (38, "right")):
    nib.save(nib.Nifti1Image((labels == value).astype(np.uint8), aal.affine),
             f"{sys.argv[2]}/{side}.nii.gz")
PY
inputs=(left right)
for side in left right; do
  python3 tests/tools/mask_box.py "$work/$side.nii.gz" > "$work/$side.roi"
done
for side in $loose; do
  python3 tests/tools/mask_box.py "$work/$side.nii.gz" 0.4 > "$work/${side}_loose.roi"
  inputs+=("${side}_loose")
done
inputs+=(side_left side_right whole)

# One run per weights, input and mask; runs.tsv: weights, input, mask side, exit status, seconds.
n=0
for i in "${!given[@]}"; do
  read -r -a wargs <<< "${model_args[$i]}"
  for input in "${inputs[@]}"; do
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

python3 - "$work" "$labels" > "$work/rows.md" <<'PY'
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
rois = {f[:-4]: open(os.path.join(work, f)).read().strip()
        for f in os.listdir(work) if f.endswith(".roi")}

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
    if inp in ("whole", "side_left", "side_right"):
        label = {"whole": "whole head, `--organ hippocampus` only",
                 "side_left": "whole head, `--side left`",
                 "side_right": "whole head, `--side right`"}[inp]
    else:
        box_side, _, loose = inp.partition("_")
        drawn = "40 %, drawn loosely" if loose else "10 %"
        label = f"`--roi {rois[inp]}` ({box_side} AAL box + {drawn})"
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
print("\n".join(rows))
PY

{
  printf '%s\n\n' "$intro"
  cat <<'MD'
**Columns.** Union Dice and the share of the mesh's volume inside that side's AAL hippocampus,
as `--organ-mask` prints them; the mesh's and the mask's volumes; the CLI's validity check;
whether the anterior part (head) lies anterior of the posterior part (body and tail), by the
area-weighted centroids of their closed surfaces in the written `.glb` (RAS world mm); how far
the mean of the two part centroids lies from the AAL side's centroid (mm); seconds per run.
Rows named `…+nofit` are the decoder's own mesh (`reconstruct --no-fit`); every other row is
fitted to the U-Net's probabilities, as `reconstruct` does by default (`results/fit/`).

| input | side | union Dice | mesh inside the hippocampus | mesh mL | AAL mL | valid | head anterior of body | centroid off (mm) | s |
|---|---|---|---|---|---|---|---|---|---|
MD
  cat "$work/rows.md"
  if declare -F after_rows > /dev/null; then after_rows; fi
} > "$out.tmp"
mv "$out.tmp" "$out"
cat "$out"

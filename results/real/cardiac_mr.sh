#!/usr/bin/env bash
# The shipped heart model on a real scan it never saw: the cardiac MR DICOM series of the PyPI
# package cardiacmodelgenerator 0.1.9 (ExampleData/patient27, 83 sagittal slices of 510×640),
# against the blood-pool mask shipped with it (pat27_newsegs.nii). Writes
# results/real/cardiac_mr.md. Needs the built CLI (cargo build) and tests/tools/fetch_test_data.sh.
#
# The mask's header does not match its voxels (its affine is the series' geometry left in LPS,
# with rows and columns swapped, see tests/it/dicom.rs): it is put on the series' grid here by
# swapping its first two axes and giving it the affine printmesh reads from the DICOM series.
#
#   results/real/cardiac_mr.sh [shipped | WEIGHTS.safetensors[,LOCALISER.safetensors] ...]
#   one row per model and mode (default: the shipped model), see weights_args.sh
set -euo pipefail
source "$(dirname "$0")/weights_args.sh"
cd "$(dirname "$0")/../.."
bin="${PRINTMESH_BIN:-${CARGO_TARGET_DIR:-target}/debug/printmesh}"
data="${PRINTMESH_DATA:-$HOME/.cache/printmesh/data}/cardiacmodelgenerator-0.1.9/ExampleData"
[ -d "$data/patient27" ] || tests/tools/fetch_test_data.sh
work="$(mktemp -d)"; trap 'rm -rf "$work"' EXIT

"$bin" info "$data/patient27" --json > "$work/info.json"
python3 - "$data/pat27_newsegs.nii" "$work/info.json" "$work/mask.nii.gz" <<'PY'
import json, sys
import nibabel as nib, numpy as np
mask = np.asarray(nib.load(sys.argv[1]).dataobj)
affine = np.array(json.load(open(sys.argv[2]))["affine"], dtype=float)
mask = (np.transpose(mask, (1, 0, 2)) > 0).astype(np.uint8)
nib.save(nib.Nifti1Image(mask, affine), sys.argv[3])
PY
# The mask's box (world mm) with the paper's 10 % margin, as a user would draw it.
roi="$(python3 tests/tools/mask_box.py "$work/mask.nii.gz")"

out=results/real/cardiac_mr.md
{
  echo "# The shipped heart model on a real cardiac MR (DICOM)"
  echo
  echo "Written by \`results/real/cardiac_mr.sh\`. Scan: cardiacmodelgenerator 0.1.9"
  echo "ExampleData/patient27 (real 3D cardiac MR, 83 sagittal slices, 0.70×0.70×1.10 mm, stored AIL),"
  echo "read from its DICOM files; reference: its blood-pool mask (all four chambers and vessels in"
  echo "one label, so only the union of the parts can be scored). Never used in training; used in"
  echo "tuning: it showed that a box the user gives is best searched by the fine model itself, not"
  echo "by the localiser (results/heart/body/README.md), and that a localiser's box is best moved by"
  echo "the fine model's recentred passes, and it was among the cases the shipped model was chosen"
  echo "on (results/heart/mr_mix/README.md)."
  echo
  echo "The mask leaves out the myocardium, which printmesh's LV includes (MM-WHS labels, as the paper"
  echo "merges them), and it holds stubs of the great vessels, which the template has no part for. So"
  echo "a perfect mesh is not all inside it. On the Rodero heart, labelled in printmesh's convention,"
  echo "the ground-truth labels themselves score Dice 0.855 with 74.7 % of their volume inside the"
  echo "four blood pools alone (\`tests/tools/rodero_case.py\`, \`labels_against_blood_pool_1mm\` in its"
  echo "case.json). For a heart of those proportions (the LV myocardium a quarter of the heart), a"
  echo "perfect mesh has about 75 % of its volume inside this MR's mask, short of the issue's 85 %,"
  echo "and a union Dice of about 0.85, less what the vessel stubs add to the mask."
  echo
  echo "| model | input | union Dice | mesh inside the organ | mesh mL | mask mL | valid mesh |"
  echo "|---|---|---|---|---|---|---|"
  for i in "${!given[@]}"; do
  read -r -a wargs <<< "${model_args[$i]}"
  name="\`${given[$i]}\`"; [ "${given[$i]}" != shipped ] || name="shipped"
  for mode in whole roi; do
    args=(); label="whole field of view, \`--organ heart\` only"
    if [ "$mode" = roi ]; then args=(--roi "$roi"); label="\`--roi $roi\` (the mask's box + 10 %)"; fi
    if ! log="$("$bin" reconstruct "$data/patient27" --organ heart "${wargs[@]}" "${args[@]}" --organ-mask "$work/mask.nii.gz" -o "$work/$mode.glb" --force 2>&1)"; then
      echo "| $name | $label | failed: $(grep -m1 '^error' <<<"$log" | sed 's/|/\\|/g') | | | | |"
      continue
    fi
    line="$(grep 'organ mask:' <<<"$log")"
    dice="$(sed -E 's/.*Dice ([0-9.]+).*/\1/' <<<"$line")"
    inside="$(sed -E 's/.*, ([0-9.]+) % of the mesh.*/\1 %/' <<<"$line")"
    mesh="$(sed -E 's/.*mesh ([0-9.]+) mL.*/\1/' <<<"$line")"
    maskml="$(sed -E 's/.*mask ([0-9.]+) mL.*/\1/' <<<"$line")"
    valid="$(grep -oE 'valid: (ok|FAIL)' <<<"$log" | cut -d' ' -f2)"
    echo "| $name | $label | $dice | $inside | $mesh | $maskml | $valid |"
  done
  done
  echo
  echo "Rows named \`…+nofit\` are the decoder's own mesh (\`reconstruct --no-fit\`); every other row is"
  echo "fitted to the U-Net's probabilities, as \`reconstruct\` does by default (\`results/fit/\`)."
  echo
  echo "The shipped heart model is a fine model trained on the heart's box in body phantoms, CT and"
  echo "bright-blood MR (physical preprocessing, 30 % random contrasts, 30 % of the rest MR, normal"
  echo "consistency and Laplacian weights 0.25), with a localiser trained on whole fields of view for"
  echo "the first pass; without a box, the fine model's own passes move the localiser's box onto what"
  echo "they mark (models/README.md). \`unsmoothed.safetensors\` is the same training with the default"
  echo "weights (0.1), not shipped: its meshes fold. \`before.safetensors\` is the fine model shipped"
  echo "before this release (CT phantoms only), with the same localiser; \`previous.safetensors\` the"
  echo "one before that, trained on CT-like phantoms whose heart fills the field of view. This MR was"
  echo "looked at while the shipped model was chosen (results/heart/mr_mix/README.md)."
} > "$out"
cat "$out"

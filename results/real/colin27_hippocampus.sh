#!/usr/bin/env bash
# The shipped hippocampus model (or the weights given) on a REAL T1 brain: Colin27 (Debian
# mricron-data's ch2.nii.gz, 181×217×181 at 1 mm) against the AAL atlas drawn on that same brain
# (issue 12, item 6). Writes results/real/colin27_hippocampus.md. Needs the built CLI (cargo
# build) and Python 3 with numpy and nibabel; fetches the data with
# tests/tools/fetch_test_data.sh colin27 (into the data cache, never committed).
#
#   results/real/colin27_hippocampus.sh [WEIGHTS.safetensors[,LOCALISER.safetensors] | shipped ...]
#
# The rows are hippocampus_on_brain.sh's; the right side's box is also given drawn loosely. The
# shipped model trained on cases made from Colin27's LEFT hemisphere (models/colin27_cases.py);
# the right one it never saw.
set -euo pipefail
source "$(dirname "$0")/weights_args.sh"
cd "$(dirname "$0")/../.."
data="${PRINTMESH_DATA:-$HOME/.cache/printmesh/data}/mricron-data"
[ -s "$data/ch2.nii.gz" ] && [ -s "$data/aal.nii.gz" ] || tests/tools/fetch_test_data.sh colin27 >/dev/null
scan="$data/ch2.nii.gz"
labels="$data/aal.nii.gz"
out=results/real/colin27_hippocampus.md
loose=right
intro="$(cat <<'MD'
# The shipped hippocampus model on a real T1 brain (Colin27, AAL hippocampi)

Written by `results/real/colin27_hippocampus.sh` (issue 12, item 6). Another brain, never
used in training or tuning: `mni152_hippocampus.md`.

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
MD
)"
source results/real/hippocampus_on_brain.sh

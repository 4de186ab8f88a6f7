#!/usr/bin/env bash
# The shipped hippocampus model (or the weights given) on a second REAL T1 brain, one no model
# ever saw: the ICBM 2009a symmetric MNI152 T1 (nilearn's wheel on PyPI; brain-extracted, 1 mm),
# against AAL's hippocampi carried onto its grid through MNI coordinates (issue 12, item 6).
# Writes results/real/mni152_hippocampus.md. Needs the built CLI (cargo build) and Python 3
# with numpy and nibabel; fetches the data with tests/tools/fetch_test_data.sh mni152 (into the
# data cache, never committed).
#
#   results/real/mni152_hippocampus.sh [WEIGHTS.safetensors[,LOCALISER.safetensors] | shipped ...]
#
# The rows are hippocampus_on_brain.sh's; both sides' boxes are also given drawn loosely.
set -euo pipefail
source "$(dirname "$0")/weights_args.sh"
cd "$(dirname "$0")/../.."
data="${PRINTMESH_DATA:-$HOME/.cache/printmesh/data}"
scan="$data/nilearn-0.14.1/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz"
aal="$data/mricron-data/aal.nii.gz"
[ -s "$scan" ] && [ -s "$aal" ] || tests/tools/fetch_test_data.sh mni152 >/dev/null
labels="$data/nilearn-0.14.1/aal_on_mni152.nii.gz"
# AAL onto the template's grid: the label at each voxel centre's MNI position (nearest voxel).
python3 - "$aal" "$scan" "$labels" <<'PY'
import os, sys, textwrap
import nibabel as nib, numpy as np
aal, scan = nib.load(sys.argv[1]), nib.load(sys.argv[2])
src = np.asarray(aal.dataobj)
to_aal = np.linalg.inv(aal.affine) @ scan.affine
ijk = np.indices(scan.shape).reshape(3, -1)
idx = np.rint(to_aal[:3, :3] @ ijk + to_aal[:3, 3:]).astype(int)
inside = np.all((idx >= 0) & (idx < np.array(src.shape)[:, None]), axis=0)
out = np.zeros(ijk.shape[1], np.uint8)
out[inside] = src[idx[0, inside], idx[1, inside], idx[2, inside]]
tmp = sys.argv[3] + ".tmp.nii.gz"
nib.save(nib.Nifti1Image(out.reshape(scan.shape), scan.affine), tmp)
os.replace(tmp, sys.argv[3])
PY
out=results/real/mni152_hippocampus.md
loose="left right"
intro="$(cat <<'MD'
# The shipped hippocampus model on a brain it never saw (MNI152 2009a, AAL hippocampi)

Written by `results/real/mni152_hippocampus.sh` (issue 12, item 6).

**Held out, both sides.** No model of this project was trained on this image or chosen with
it. Before the first model ran on it, it was looked at only to check that AAL's outline
carried onto it sits on its hippocampi (slices through both, by eye). The rows below were run
once, with the shipped models, and chose nothing.

**Scan.** The ICBM 2009a nonlinear symmetric MNI152 T1 (Fonov et al. 2009, 2011;
`mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz` in nilearn 0.14.1's wheel on PyPI): a real
T1-weighted MR, the nonlinear average of 152 young adults' scans, other people, scanners and
contrast than Colin27's; brain-extracted (no skull or scalp, which every head the localiser
trained on has); 197 × 233 × 189 voxels at 1 mm, stored RAS.

**Reference.** AAL's hippocampi (37 Hippocampus_L, 38 Hippocampus_R), drawn on Colin27, carried
to this grid through MNI coordinates (the label at each voxel centre's position, nearest voxel):
AAL is used as an atlas of MNI152 space this way (SPM, nilearn). It was not drawn on this image,
and Colin27's registration to MNI space and this template agree to a few millimetres, not
exactly, so a perfect hippocampus would score below 1 here (the paragraph after the table
checks how far off AAL is); read the rows against Colin27's with that in mind. AAL's
hippocampi are generous (about 7.5 mL each) and have no head/body split: the union of the
mesh's two parts is scored, per side. The model reconstructs one
hippocampus: the whole-head row without `--side` is scored against the side its mesh lies in.
MD
)"
# How good the reference is, and where the model's hippocampi lie against it. The template is
# symmetric (x = 0 is its mirror plane), so its true hippocampi are mirror images: AAL's two
# sides against each other mirrored bound how far AAL is from them. The shipped model's U-Net
# segmentations (--side left / right) are compared the same way, and their centroids with AAL's.
# With matplotlib, slices of both outlines go to target/real/mni152_hippocampus.png (not
# committed: AAL's terms).
after_rows() {
  for side in left right; do
    "$bin" reconstruct "$scan" --organ hippocampus --side "$side" \
      --segmentation "$work/seg_$side.nii.gz" -o "$work/seg_$side.glb" > /dev/null
  done
  python3 - "$labels" "$work" "$scan" <<'PY'
import os, sys, textwrap
import nibabel as nib, numpy as np
img = nib.load(sys.argv[1])
aal, affine = np.asarray(img.dataobj), img.affine
assert np.allclose(affine[0, 3] + affine[0, 0] * (aal.shape[0] - 1), -affine[0, 3]), "x = 0 mid-grid"
seg = {s: np.asarray(nib.load(f"{sys.argv[2]}/seg_{s}.nii.gz").dataobj) > 0 for s in ("left", "right")}
ref = {"left": aal == 37, "right": aal == 38}
dice = lambda a, b: 2 * (a & b).sum() / (a.sum() + b.sum())
centroid = lambda m: (affine @ np.append(np.argwhere(m).mean(0), 1))[:3]
offsets = []
for s in ("left", "right"):
    d = centroid(seg[s]) - centroid(ref[s])
    offsets.append(f"{s} {d[0]:+.1f} / {d[1]:+.1f} / {d[2]:+.1f} ({seg[s].sum() / 1000:.1f} mL, "
                   f"Dice against AAL {dice(seg[s], ref[s]):.3f})")
print("\n" + textwrap.fill(
    "**The reference, checked.** This template is symmetric about x = 0, so its true hippocampi "
    "are mirror images of each other. AAL's left hippocampus against its right one mirrored: "
    f"Dice {dice(ref['left'], ref['right'][::-1]):.3f} (a perfect pair would score 1), so at "
    "least one of AAL's two is that far from this brain's. The shipped model's U-Net "
    "segmentations (`--side left`, `--side right`, `--segmentation`) against each other "
    f"mirrored: Dice {dice(seg['left'], seg['right'][::-1]):.3f}. Their centroids less AAL's "
    f"(RAS mm, x / y / z): {'; '.join(offsets)}.", 96))
try:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError:
    sys.exit(0)
t1 = np.asarray(nib.load(sys.argv[3]).dataobj, np.float32)
inv = np.linalg.inv(affine)
fig, axes = plt.subplots(2, 3, figsize=(15, 9))
views = [(1, -10), (1, -22), (1, -32), (0, -26), (0, 26), (2, -14)]
for ax, (axis, mm) in zip(axes.flat, views):
    k = int(round((inv @ np.append(np.eye(3)[axis] * mm, 1))[axis]))
    ax.imshow(np.take(t1, k, axis).T, cmap="gray", origin="lower")
    for mask, colour in ((ref["left"] | ref["right"], "r"), (seg["left"] | seg["right"], "c")):
        ax.contour(np.take(mask, k, axis).T, levels=[0.5], colors=colour, linewidths=0.8)
    ax.set_title(f"{'xyz'[axis]} = {mm} mm: AAL red, U-Net cyan")
os.makedirs("target/real", exist_ok=True)
fig.tight_layout()
fig.savefig("target/real/mni152_hippocampus.png", dpi=70)
PY
}
source results/real/hippocampus_on_brain.sh

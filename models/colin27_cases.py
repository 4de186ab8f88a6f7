#!/usr/bin/env python3
"""Training cases from a real brain: Colin27's LEFT hippocampus, deformed and re-imaged.

Issue 12, item 5 asks for real shapes as extra label maps with random smooth deformations, and
appearance randomisation in the spirit of SynthSeg (Billot et al. 2023). The one labelled real
brain the project has is Colin27 (Debian mricron-data: `ch2.nii.gz`, a T1 at 1 mm, and the AAL
atlas drawn on it, `aal.nii.gz`; see ../shared/DATA.md). Its RIGHT hippocampus (AAL 38) is kept
out: no case shows any voxel right of the midline, so `results/real/colin27_hippocampus.sh`
can score the right side as a hippocampus the model never saw (same subject and scanner, other
hemisphere: say so wherever it is reported).

Label map (on Colin27's grid). AAL labels whole lobes (its regions hold the white matter too),
so tissue comes from the T1 itself, lightly smoothed, and AAL only names the deep structures:
  hippocampus (AAL 37) split in two by a plane across its long axis (the first principal axis
  of its voxels) at 38 % of its length from the anterior end, as MSD Task04 splits head from
  body: 1 anterior, 2 posterior (the training labels); and, as appearance classes only: amygdala
  (41), deep grey matter (71-78), cerebellum (91-116); inside the brain: CSF / grey / white
  matter by T1 (below 55, 55-97, above 97); outside the brain: dark (bone, CSF), mid (muscle,
  skin) and bright (fat, marrow) by T1, and air.

A case (deterministic from its index):
  - the field: the left hippocampus's box plus 20-32 mm on each side, cut at the midline
    (x <= 2 mm), so the right hemisphere never shows;
  - a random rotation (up to 12 degrees), scale (0.92-1.08 per axis) and a smooth random
    displacement (control points 16 mm apart, sigma 2.5 mm, cubic interpolation);
  - mirrored left-right in half of the cases, so right-looking hippocampi are seen too;
  - the image: half of the cases keep Colin27's own T1 intensities (a random gamma), the other
    half draw a mean (25-225) and a spread (0-15) per appearance class, as SynthSeg does; then
    a smooth multiplicative bias field (up to +-20 %), a partial-volume blur and noise;
  - the voxel size: 1 mm, or in 40 % of the cases one axis at 1.5-3 mm (thick slices, blurred
    along that axis first).

With `--heads`, whole heads for a localiser instead: the field is the head's box (cut at random
to anywhere between the two medial temporal lobes with 10 mm around them and the whole head with
air around it), the voxels 1-2 mm (one axis up to 4 mm in 40 % of the cases), and the head is
made symmetric: every point right of the midline shows its mirror image in the left hemisphere,
so both hippocampi are Colin27's left one (both labelled) and the real right hemisphere is never
shown here either.

Writes MSD Task04's layout (imagesTr/hippocampus_NNN.nii.gz, labelsTr/...), read by
`"layout": {"kind": "msd_hippocampus"}`. Needs numpy, scipy and nibabel.

    models/colin27_cases.py [--heads] OUT_DIR [COUNT]
"""

import os
import sys

import nibabel as nib
import numpy as np
from scipy import ndimage as nd

DATA = os.path.join(os.environ.get("PRINTMESH_DATA", os.path.expanduser("~/.cache/printmesh/data")),
                    "mricron-data")
HEAD_CUT = 0.38  # anterior share of the hippocampus's length (MSD: head ~ a third)

# Appearance classes.
AIR, OUT_DARK, OUT_MID, OUT_BRIGHT, CSF, GM, WM, AMYGDALA, DEEP_GM, CEREBELLUM, HIP_A, HIP_P = range(12)
N_CLASSES = 12


def label_map():
    t1_img = nib.load(os.path.join(DATA, "ch2.nii.gz"))
    t1 = np.asarray(t1_img.dataobj, np.float32)
    aal = np.asarray(nib.load(os.path.join(DATA, "aal.nii.gz")).dataobj)
    smooth = nd.gaussian_filter(t1, 0.5)
    brain = nd.binary_fill_holes(nd.binary_closing(aal > 0, iterations=3))
    head = nd.binary_fill_holes(nd.binary_closing(t1 > 15, iterations=2))
    cls = np.full(t1.shape, AIR, np.uint8)
    cls[head] = OUT_MID
    cls[head & (smooth < 40)] = OUT_DARK
    cls[head & (smooth > 90)] = OUT_BRIGHT
    cls[brain] = WM
    cls[brain & (smooth <= 97)] = GM
    cls[brain & (smooth < 55)] = CSF
    grey = brain & (smooth >= 55)
    cls[grey & (aal >= 71) & (aal <= 78)] = DEEP_GM
    cls[grey & (aal >= 91) & (smooth <= 97)] = CEREBELLUM
    cls[(aal == 41) | (aal == 42)] = AMYGDALA
    # The left hippocampus, split across its long axis.
    idx = np.argwhere(aal == 37).astype(float)
    world = idx @ t1_img.affine[:3, :3].T + t1_img.affine[:3, 3]
    centre = world.mean(0)
    axis = np.linalg.svd(world - centre, full_matrices=False)[2][0]
    if axis[1] < 0:
        axis = -axis  # towards anterior (+y in RAS)
    along = (world - centre) @ axis
    cut = along.max() - HEAD_CUT * (along.max() - along.min())
    hip = np.zeros(t1.shape, bool)
    hip[tuple(idx.astype(int).T)] = True
    cls[hip] = HIP_P
    sel = tuple(idx[along >= cut].astype(int).T)
    cls[sel] = HIP_A
    cls[aal == 38] = GM  # the right hippocampus is never shown; grey matter if it were
    box = (world.min(0), world.max(0))
    return t1, cls, t1_img.affine, box


def smooth_displacement(rng, shape, spacing_mm, step_mm=16.0, sigma_mm=2.5):
    """A displacement field (mm, 3 components) on `shape`: Gaussian values on a lattice
    `step_mm` apart, interpolated cubically."""
    coarse = [max(2, int(np.ceil(n * spacing_mm[a] / step_mm)) + 1) for a, n in enumerate(shape)]
    out = []
    for _ in range(3):
        c = rng.normal(0.0, sigma_mm, coarse).astype(np.float32)
        zoom = [shape[a] / coarse[a] for a in range(3)]
        out.append(nd.zoom(c, zoom, order=3, mode="nearest")[: shape[0], : shape[1], : shape[2]])
    return np.stack(out)


def rotation(rng, max_deg):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    a = np.radians(rng.uniform(-max_deg, max_deg))
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k


def make_case(i, t1, cls, affine, box, head_box=None):
    """Case `i`: around the left hippocampus (`box`), or with `head_box` a whole symmetric head."""
    rng = np.random.default_rng((2000 if head_box else 1000) + i)
    if head_box is None:
        lo = np.array(box[0]) - rng.uniform(20, 32, 3)
        hi = np.array(box[1]) + rng.uniform(20, 32, 3)
        hi[0] = min(hi[0], 2.0)  # never past the midline: the right hemisphere stays unseen
        step, thick_range = 1.0, (1.5, 3.0)
    else:
        # Between both medial temporal lobes + 10 mm and the whole head + 10 mm of air.
        inner_lo = np.array([-box[1][0], box[0][1], box[0][2]]) - 10.0
        inner_hi = np.array([-box[0][0], box[1][1], box[1][2]]) + 10.0
        outer_lo, outer_hi = np.array(head_box[0]) - 10.0, np.array(head_box[1]) + 10.0
        lo = outer_lo + rng.uniform(0, 1, 3) * (np.minimum(inner_lo, outer_lo + 1) - outer_lo)
        hi = outer_hi - rng.uniform(0, 1, 3) * (outer_hi - np.maximum(inner_hi, outer_hi - 1))
        step, thick_range = rng.uniform(1.0, 2.0), (2.0, 4.0)
    spacing = np.full(3, step)  # thick slices are made at the end
    thick = rng.uniform() < 0.4
    thick_axis, thickness = int(rng.integers(3)), rng.uniform(*thick_range)
    shape = np.maximum(np.round((hi - lo) / spacing).astype(int) + 1, 2)
    mirror = head_box is None and rng.uniform() < 0.5

    # Output voxel -> output world (mirrored cases live in the right hemisphere's place).
    grid = np.stack(np.meshgrid(*[np.arange(n, dtype=np.float32) for n in shape], indexing="ij"))
    out_world = grid * spacing[:, None, None, None].astype(np.float32) + lo[:, None, None, None].astype(np.float32)
    # Output world -> source world: about the hippocampus's centre (the head's: the midline),
    # rotation + scale + warp.
    centre = 0.5 * (np.array(box[0]) + np.array(box[1]))
    if head_box is not None:
        centre[0] = 0.0
    m = rotation(rng, 12.0) @ np.diag(rng.uniform(0.92, 1.08, 3))
    rel = out_world - centre[:, None, None, None]
    src = np.einsum("ij,j...->i...", m, rel) + centre[:, None, None, None]
    src += smooth_displacement(rng, tuple(shape), spacing)
    if head_box is not None:
        src[0] = -np.abs(src[0])  # the symmetric head: right of the midline is the left's mirror
    inv = np.linalg.inv(affine)
    vox = np.einsum("ij,j...->i...", inv[:3, :3], src) + inv[:3, 3][:, None, None, None]

    labels = nd.map_coordinates(cls, vox, order=0, mode="constant", cval=AIR)
    if rng.uniform() < 0.5:
        img = nd.map_coordinates(t1, vox, order=1, mode="constant", cval=0.0)
        img = 255.0 * (np.clip(img, 0, None) / 130.0) ** rng.uniform(0.7, 1.4)
        mode = "T1"
    else:
        means = rng.uniform(25, 225, N_CLASSES)
        spreads = rng.uniform(0, 15, N_CLASSES)
        means[AIR] = rng.uniform(0, 30)
        img = means[labels] + rng.normal(size=labels.shape) * spreads[labels]
        # Partial volume: the appearance was drawn on labels, blur it by about a millimetre.
        img = nd.gaussian_filter(img, rng.uniform(0.5, 1.0) / spacing)
        mode = "random"
    if thick:
        # A thick slice integrates its thickness: blur along the axis, then keep one sample
        # every `thickness` mm (linear between the samples; labels: the nearest).
        a, k = thick_axis, thickness / spacing[thick_axis]
        img = nd.gaussian_filter1d(img, 0.42 * k, axis=a)
        pos = np.arange(0.0, shape[a] - 1, k)
        take = lambda v, order: nd.map_coordinates(
            v, np.stack(np.meshgrid(*[pos if b == a else np.arange(shape[b], dtype=float)
                                       for b in range(3)], indexing="ij")), order=order)
        img, labels = take(img, 1), take(labels, 0)
        spacing[a] = thickness
        shape = np.array(labels.shape)
    bias = np.exp(smooth_displacement(rng, tuple(shape), spacing, 40.0, 0.1)[0])
    img = img * bias + rng.normal(size=img.shape) * rng.uniform(1, 8)

    if mirror:
        # Mirror about x = 0: voxel i at lo + i s maps to -(lo + i s); reversing the axis keeps
        # the affine's column positive.
        img, labels = img[::-1], labels[::-1]
        lo = lo.copy()
        lo[0] = -(lo[0] + (shape[0] - 1) * spacing[0])
    aff = np.diag(np.append(spacing, 1.0))
    aff[:3, 3] = lo
    target = np.where(labels == HIP_A, 1, np.where(labels == HIP_P, 2, 0)).astype(np.uint8)
    return img.astype(np.float32), target, aff, mode, mirror, spacing


def main():
    args = sys.argv[1:]
    heads = bool(args) and args[0] == "--heads"
    args = args[1:] if heads else args
    if len(args) not in (1, 2):
        sys.exit(__doc__)
    out = args[0]
    count = int(args[1]) if len(args) == 2 else 64
    os.makedirs(os.path.join(out, "imagesTr"), exist_ok=True)
    os.makedirs(os.path.join(out, "labelsTr"), exist_ok=True)
    t1, cls, affine, box = label_map()
    head_box = None
    if heads:
        idx = np.argwhere(cls != AIR)
        head_box = (nib.affines.apply_affine(affine, idx.min(0)), nib.affines.apply_affine(affine, idx.max(0)))
    for i in range(count):
        img, lab, aff, mode, mirror, spacing = make_case(i, t1, cls, affine, box, head_box)
        name = f"hippocampus_{i:03d}.nii.gz"
        nib.save(nib.Nifti1Image(img, aff), os.path.join(out, "imagesTr", name))
        nib.save(nib.Nifti1Image(lab, aff), os.path.join(out, "labelsTr", name))
        ml = [(lab == v).sum() * np.prod(spacing) / 1000 for v in (1, 2)]
        print(f"{name}: {lab.shape} at {spacing.round(2).tolist()} mm, {mode}, "
              f"{'mirrored' if mirror else 'left'}, anterior {ml[0]:.1f} mL, posterior {ml[1]:.1f} mL")


if __name__ == "__main__":
    main()

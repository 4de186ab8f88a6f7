"""The world box (RAS mm) of a mask's non-zero voxel centres, grown by 10 % of its extent on
every side (the paper's crop margin; MARGIN, a fraction, instead when given), printed as
printmesh's --roi wants it: x0,y0,z0,x1,y1,z1. A user would draw this box around the organ.
Usage: python3 tests/tools/mask_box.py MASK.nii.gz [MARGIN]
"""
import sys

import nibabel as nib
import numpy as np

img = nib.load(sys.argv[1])
idx = np.argwhere(np.asarray(img.dataobj) > 0)
lo, hi = idx.min(0), idx.max(0)
corners = np.array([[a, b, c, 1] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])])
w = (img.affine @ corners.T).T[:, :3]
lo, hi = w.min(0), w.max(0)
m = (float(sys.argv[2]) if len(sys.argv) > 2 else 0.1) * (hi - lo)
print(",".join(f"{v:.1f}" for v in list(lo - m) + list(hi + m)))

#!/usr/bin/env python3
"""nibabel's reading of a NIfTI file, for tests/it/dicom.rs.

  nifti_dump.py FILE OUT
    writes get_fdata() as float32, x fastest (Fortran order, as printmesh's Volume), to OUT
    and prints JSON: shape, affine (rows), dtype, scl slope / inter, aff2axcodes.
"""

import json
import sys

import nibabel as nib
import numpy as np


def main():
    path, out = sys.argv[1:3]
    img = nib.load(path)
    data = np.asarray(img.get_fdata(), dtype=np.float32)
    if data.ndim == 4 and data.shape[3] == 1:
        data = data[..., 0]
    data.ravel(order="F").tofile(out)
    json.dump(
        {
            "shape": [int(n) for n in data.shape],
            "affine": img.affine.tolist(),
            "dtype": np.dtype(img.header.get_data_dtype()).name,
            "slope": float(img.dataobj.slope),
            "inter": float(img.dataobj.inter),
            "axcodes": "".join(nib.aff2axcodes(img.affine)),
        },
        sys.stdout,
    )


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Independent readings of scan files for tests/volume_readers.rs, printed as JSON.

The Rust tests compare printmesh's readers with what these libraries say:
  datadir                      nibabel's bundled test-data folder
  nifti FILE [--frame N] [--index i,j,k]...
                               nibabel: shape, img.affine, qform, dtype, aff2axcodes, sum /
                               weighted sum / min / max of get_fdata() and chosen voxels
  axcodes JSON                 nibabel.aff2axcodes of each 4x4 affine in a JSON list
  fixtures DIR                 NIfTI files written by nibabel (datatypes, endianness, qform-only,
                               no xform, scaling, NIfTI-2, extensions), then patched raw fields
  sitk FILE [--index i,j,k]... SimpleITK: its (LPS) geometry turned into a RAS affine, voxels
  sitk-write FILE JSON         SimpleITK writes a float32 volume v = i + 10 j + 100 k with the
                               size / spacing / origin / direction (row-major) given
  pynrrd FILE [--index i,j,k]...
                               pynrrd: header geometry and voxels (index order i, j, k)

Voxel statistics are over the selected frame (the last axis of a 4D image), in float64.
"""

import json
import os
import struct
import sys

import numpy as np


def weighted_sum(vol):
    i, j, k = np.indices(vol.shape[:3])
    weights = ((i + 3 * j + 7 * k) % 17 + 1).astype(np.float64)
    return float(np.sum(vol.astype(np.float64) * weights))


def stats(vol, indices):
    """Sums and extremes of the finite voxels (JSON has no NaN), and the chosen voxels."""
    vol = np.asarray(vol, dtype=np.float64)
    finite = np.where(np.isfinite(vol), vol, 0.0)
    return {
        "sum": float(finite.sum()),
        "wsum": weighted_sum(finite),
        "min": float(np.min(vol, where=np.isfinite(vol), initial=np.inf)),
        "max": float(np.max(vol, where=np.isfinite(vol), initial=-np.inf)),
        "values": [[i, j, k, float(vol[i, j, k]) if np.isfinite(vol[i, j, k]) else None] for (i, j, k) in indices],
    }


def parse_args(args):
    frame, indices, rest = None, [], []
    it = iter(args)
    for a in it:
        if a == "--frame":
            frame = int(next(it))
        elif a == "--index":
            indices.append(tuple(int(v) for v in next(it).split(",")))
        else:
            rest.append(a)
    return frame, indices, rest


def nifti(args):
    import nibabel as nib

    frame, indices, (path,) = parse_args(args)
    img = nib.load(path)
    data = img.get_fdata()
    if frame is not None:
        data = data[..., frame]
    elif data.ndim == 4 and data.shape[3] == 1:
        data = data[..., 0]
    hdr = img.header
    out = {
        "shape": [int(n) for n in img.shape],
        "affine": img.affine.tolist(),
        "qform": hdr.get_qform().tolist(),
        "qform_code": int(hdr["qform_code"]),
        "sform_code": int(hdr["sform_code"]),
        "dtype": np.dtype(hdr.get_data_dtype()).name,
        "axcodes": "".join(nib.aff2axcodes(img.affine)),
        "slope": float(img.dataobj.slope),
        "inter": float(img.dataobj.inter),
    }
    bad = ~np.isfinite(data[..., 0] if data.ndim == 4 else data)
    out["nonfinite"] = int(bad.sum())
    flat = np.flatnonzero(bad.ravel(order="F"))
    out["first_nonfinite"] = [int(v) for v in np.unravel_index(flat[0], bad.shape, order="F")] if flat.size else None
    out.update(stats(data, indices))
    return out


def axcodes(args):
    import nibabel as nib

    out = []
    for a in json.loads(args[0]):
        a = np.array(a, dtype=np.float64).reshape(4, 4)
        out.append({"code": "".join(nib.aff2axcodes(a)), "ambiguous": near_tie(a)})
    return out


def near_tie(affine, eps=1e-9):
    """Whether io_orientation's answer hangs on rounding: a column of the orthogonalised axes
    with two (almost) equal largest components, or columns whose processing order is decided
    by an (almost) tie and changes the answer."""
    import itertools

    rzs = affine[:3, :3]
    rs = rzs / np.sqrt(np.sum(rzs * rzs, axis=0))
    p, _, qs = np.linalg.svd(rs)
    r = p @ qs
    tops = np.sort(np.abs(r), axis=0)
    if np.any(tops[2] - tops[1] < eps):
        return True
    keys = np.abs(r).max(axis=0)
    answers = set()
    for order in itertools.permutations(range(3)):
        if any(keys[b] > keys[a] + eps for n, a in enumerate(order) for b in order[n + 1:]):
            continue
        m, picks = r.copy(), [None] * 3
        for c in order:
            out = int(np.argmax(np.abs(m[:, c])))
            picks[c] = (out, m[out, c] > 0)
            m[out, :] = 0
        answers.add(tuple(picks))
    return len(answers) > 1


def patch(path, offset, fmt, value):
    """Overwrite one header field of an uncompressed file in place."""
    with open(path, "r+b") as f:
        f.seek(offset)
        f.write(struct.pack(fmt, value))


def fixtures(args):
    import nibabel as nib

    (folder,) = args
    rng = np.random.default_rng(7)
    shape = (5, 4, 3)
    c, s = np.cos(0.3), np.sin(0.3)
    oblique = np.array([[1.5 * c, -2 * s, 0, 10], [1.5 * s, 2 * c, 0, -20], [0, 0, 2.5, 30], [0, 0, 0, 1]])
    files = []

    def save(img, name):
        path = os.path.join(folder, name)
        nib.save(img, path)
        files.append(path)
        return path

    ranges = {
        "uint8": (0, 255), "int8": (-128, 127), "int16": (-32768, 32767), "uint16": (0, 65535),
        "int32": (-2**31, 2**31 - 1), "uint32": (0, 2**32 - 1),
        "int64": (-2**40, 2**40), "uint64": (0, 2**40),
    }
    for name, (lo, hi) in ranges.items():
        data = rng.integers(lo, hi, size=shape, endpoint=True).astype(name)
        save(nib.Nifti1Image(data, oblique, dtype=name), f"dt_{name}.nii")
    for name in ("float32", "float64"):
        data = (rng.standard_normal(shape) * 1000).astype(name)
        save(nib.Nifti1Image(data, oblique, dtype=name), f"dt_{name}.nii")

    big = nib.Nifti1Header(endianness=">")
    data = rng.integers(-(2**31), 2**31 - 1, size=shape).astype(np.int32)
    save(nib.Nifti1Image(data, oblique, header=big), "big_endian_int32.nii.gz")
    data = (rng.standard_normal(shape) * 10).astype(np.float64)
    big2 = nib.Nifti2Header(endianness=">")
    big2.set_data_dtype(np.float64)
    save(nib.Nifti2Image(data, oblique, header=big2), "nifti2_big_float64.nii")
    save(nib.Nifti2Image(data.astype(np.float32), oblique), "nifti2_float32.nii.gz")

    # qform only, with a mirroring rotation (qfac = -1).
    mirror = oblique @ np.diag([1, 1, -1, 1])
    img = nib.Nifti1Image(rng.integers(0, 100, size=shape).astype(np.int16), None)
    img.header.set_qform(mirror, code=1)
    img.header.set_sform(None, code=0)
    save(img, "qform_only.nii")

    # No sform, no qform: nibabel's Analyze-style base affine.
    img = nib.Nifti1Image(rng.integers(0, 100, size=shape).astype(np.uint8), None)
    img.header.set_zooms((2.0, 3.0, 4.0))
    img.header.set_qform(None, code=0)
    img.header.set_sform(None, code=0)
    save(img, "no_xform.nii")

    # A sheared sform (the qform cannot represent it).
    shear = oblique.copy()
    shear[0, 1] += 0.7
    save(nib.Nifti1Image(rng.integers(0, 100, size=shape).astype(np.int16), shear), "sheared_sform.nii")

    # Raw scl_slope / scl_inter patched in after saving: scaled, slope 0 (= unscaled).
    for name, slope, inter in (("scaled", 0.25, -12.5), ("slope_zero", 0.0, 5.0), ("slope_nan", float("nan"), 3.0)):
        img = nib.Nifti1Image(rng.integers(-500, 500, size=shape).astype(np.int16), oblique)
        path = save(img, f"{name}.nii")
        patch(path, 112, "<f", slope)
        patch(path, 116, "<f", inter)

    # An extension pushes vox_offset past 352.
    img = nib.Nifti1Image(rng.integers(0, 1000, size=shape).astype(np.uint16), oblique)
    img.header.extensions.append(nib.nifti1.Nifti1Extension("comment", b"printmesh test extension " * 5))
    save(img, "extension.nii")

    # 4D series.
    data = rng.integers(0, 1000, size=shape + (3,)).astype(np.int16)
    save(nib.Nifti1Image(data, oblique), "series4d.nii.gz")
    return files


def sitk_affine(img):
    d = np.array(img.GetDirection()).reshape(3, 3)
    m = d @ np.diag(img.GetSpacing())
    lps = np.eye(4)
    lps[:3, :3] = m
    lps[:3, 3] = img.GetOrigin()
    return (np.diag([-1.0, -1.0, 1.0, 1.0]) @ lps).tolist()


def sitk(args):
    import SimpleITK as sitk

    _, indices, (path,) = parse_args(args)
    img = sitk.ReadImage(path)
    vol = sitk.GetArrayFromImage(img).transpose(2, 1, 0)  # numpy (k, j, i) -> (i, j, k)
    out = {
        "size": list(img.GetSize()),
        "spacing": list(img.GetSpacing()),
        "origin": list(img.GetOrigin()),
        "direction": list(img.GetDirection()),
        "affine": sitk_affine(img),
        "pixel_type": img.GetPixelIDTypeAsString(),
    }
    out.update(stats(vol, indices))
    return out


def sitk_write(args):
    import SimpleITK as sitk

    path, spec = args
    spec = json.loads(spec)
    nx, ny, nz = spec["size"]
    k, j, i = np.indices((nz, ny, nx))
    img = sitk.GetImageFromArray((i + 10 * j + 100 * k).astype(np.float32))
    img.SetSpacing(spec["spacing"])
    img.SetOrigin(spec["origin"])
    img.SetDirection(spec["direction"])
    sitk.WriteImage(img, path, useCompression=spec.get("compress", False))
    return {"written": path, "affine": sitk_affine(img)}


def pynrrd(args):
    import nrrd

    _, indices, (path,) = parse_args(args)
    data, header = nrrd.read(path)
    out = {
        "shape": list(data.shape),
        "space": header.get("space"),
        "space directions": None if header.get("space directions") is None else np.asarray(header["space directions"], dtype=float).tolist(),
        "space origin": None if header.get("space origin") is None else np.asarray(header["space origin"], dtype=float).tolist(),
        "dtype": data.dtype.name,
    }
    if data.ndim == 3:
        out.update(stats(data, indices))
    return out


def main():
    cmd, args = sys.argv[1], sys.argv[2:]
    if cmd == "datadir":
        import nibabel

        out = {"datadir": os.path.join(os.path.dirname(nibabel.__file__), "tests", "data"), "nibabel": nibabel.__version__}
    else:
        out = {
            "nifti": nifti,
            "axcodes": axcodes,
            "fixtures": fixtures,
            "sitk": sitk,
            "sitk-write": sitk_write,
            "pynrrd": pynrrd,
        }[cmd](args)
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()

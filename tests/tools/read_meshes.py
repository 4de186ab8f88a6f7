#!/usr/bin/env python3
"""Reads printmesh exports back with independent readers and prints what they saw as JSON.

Usage:
  python3 tests/tools/read_meshes.py [--obj F] [--ply F] [--vtk F] [--stl PART=F ...]

Readers: meshio reads the OBJ and the STLs; trimesh splits the OBJ into its `g` groups, reads the
PLY (meshio 5.3's binary PLY reader mis-reads a per-face property that follows the index list)
and checks each per-part STL for watertightness and volume; VTK's own vtkPolyDataReader reads the
legacy VTK file (meshio reads no POLYDATA). Needs `pip install meshio trimesh vtk`.
"""

import argparse
import json
import sys

try:
    import meshio
    import numpy as np
    import trimesh
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonCore import vtkVersion
    from vtkmodules.vtkIOLegacy import vtkPolyDataReader
except ImportError as e:  # the Rust test turns this exit code into an install hint
    print(f"missing Python package {e.name!r}: run `pip install meshio trimesh vtk`", file=sys.stderr)
    sys.exit(3)


def triangles(mesh):
    """All triangle cells of a meshio mesh, in file order."""
    others = [c.type for c in mesh.cells if c.type != "triangle"]
    if others:
        raise SystemExit(f"unexpected non-triangle cells: {others}")
    blocks = [c.data for c in mesh.cells]
    return np.concatenate(blocks) if blocks else np.zeros((0, 3), int)


def read_obj(path):
    mesh = meshio.read(path, file_format="obj")
    out = {
        "num_vertices": int(len(mesh.points)),
        "num_faces": int(len(triangles(mesh))),
        "points": np.asarray(mesh.points, dtype=np.float64).tolist(),
        "faces": triangles(mesh).astype(int).tolist(),
    }
    # split_groups: one geometry per `g`; process=False keeps trimesh from merging or dropping faces.
    scene = trimesh.load(path, file_type="obj", force="scene", split_groups=True, group_material=False,
                         process=False, maintain_order=True)
    out["groups"] = {name: int(len(g.faces)) for name, g in scene.geometry.items()}
    return out


def read_ply(path):
    mesh = trimesh.load(path, file_type="ply", force="mesh", process=False, maintain_order=True)
    faces = mesh.metadata["_ply_raw"]["face"]["data"]
    out = {
        "num_vertices": int(len(mesh.vertices)),
        "num_faces": int(len(mesh.faces)),
        "points": np.asarray(mesh.vertices, dtype=np.float64).tolist(),
        "faces": np.asarray(mesh.faces).astype(int).tolist(),
        "class_ids": np.asarray(faces["class_id"]).reshape(-1).astype(int).tolist(),
    }
    with open(path, "rb") as f:
        header = f.read().split(b"end_header\n", 1)[0].decode("ascii")
    out["comments"] = [line[len("comment "):] for line in header.splitlines() if line.startswith("comment ")]
    out["format"] = next(line for line in header.splitlines() if line.startswith("format "))
    return out


def read_vtk(path):
    reader = vtkPolyDataReader()
    errors = []
    reader.AddObserver("ErrorEvent", lambda obj, event: errors.append(event))
    reader.SetFileName(path)
    reader.Update()
    if errors or not reader.IsFilePolyData():
        raise SystemExit(f"vtkPolyDataReader failed on {path}")
    poly = reader.GetOutput()
    offsets = vtk_to_numpy(poly.GetPolys().GetOffsetsArray())
    connectivity = vtk_to_numpy(poly.GetPolys().GetConnectivityArray())
    if len(offsets) > 1 and not np.all(np.diff(offsets) == 3):
        raise SystemExit("VTK polygons are not all triangles")
    labels = poly.GetCellData().GetArray("class_id")
    if labels is None:
        raise SystemExit("no class_id cell data in the VTK file")
    points = poly.GetPoints()
    return {
        "num_vertices": int(poly.GetNumberOfPoints()),
        "num_faces": int(poly.GetNumberOfCells()),
        "points": vtk_to_numpy(points.GetData()).astype(np.float64).tolist() if points else [],
        "faces": connectivity.reshape(-1, 3).astype(int).tolist(),
        "class_ids": vtk_to_numpy(labels).reshape(-1).astype(int).tolist(),
        "class_id_type": labels.GetDataTypeAsString(),
    }


def read_stl(path):
    mesh = trimesh.load(path, file_type="stl", force="mesh")  # merges the repeated corners
    return {
        "num_vertices": int(len(mesh.vertices)),
        "num_faces": int(len(mesh.faces)),
        "is_watertight": bool(mesh.is_watertight),
        "is_winding_consistent": bool(mesh.is_winding_consistent),
        "volume": float(mesh.volume),
        "meshio_num_faces": int(len(triangles(meshio.read(path, file_format="stl")))),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--obj")
    parser.add_argument("--ply")
    parser.add_argument("--vtk")
    parser.add_argument("--stl", action="append", default=[], metavar="PART=FILE")
    args = parser.parse_args()
    result = {"meshio": meshio.__version__, "trimesh": trimesh.__version__, "vtk_version": vtkVersion.GetVTKVersion()}
    if args.obj:
        result["obj"] = read_obj(args.obj)
    if args.ply:
        result["ply"] = read_ply(args.ply)
    if args.vtk:
        result["vtk"] = read_vtk(args.vtk)
    stl = {}
    for item in args.stl:
        part, sep, path = item.partition("=")
        if not sep:
            parser.error(f"--stl wants PART=FILE, got {item!r}")
        stl[part] = read_stl(path)
    result["stl"] = stl
    json.dump(result, sys.stdout)
    print()


if __name__ == "__main__":
    main()

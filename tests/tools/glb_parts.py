"""Per-part geometry of a printmesh GLB, read independently of printmesh (numpy only): each
part's closed surface is its own faces plus the walls it shares (a wall node's `extras.parts`
names its two parts). Imported by the results scripts (results/real/*.sh).
"""
import json
import struct

import numpy as np


def part_centroids(path, parts):
    """Area-weighted centroid (world mm, RAS) of each of `parts`' closed surfaces in the GLB at
    `path`; parts with no faces are left out."""
    data = open(path, "rb").read()
    jlen = struct.unpack("<I", data[12:16])[0]
    gltf = json.loads(data[20:20 + jlen])
    binary = data[20 + jlen + 8:]

    def accessor(i):
        a = gltf["accessors"][i]
        view = gltf["bufferViews"][a["bufferView"]]
        dtype = {5126: np.float32, 5125: np.uint32}[a["componentType"]]
        width = {"VEC3": 3, "SCALAR": 1}[a["type"]]
        start = view.get("byteOffset", 0) + a.get("byteOffset", 0)
        return np.frombuffer(binary, dtype, a["count"] * width, start).reshape(-1, width)

    faces = {p: [] for p in parts}
    positions = None
    for node in gltf["nodes"]:
        extras = node.get("extras", {})
        prim = gltf["meshes"][node["mesh"]]["primitives"][0]
        positions = accessor(prim["attributes"]["POSITION"]).astype(float)
        tri = accessor(prim["indices"]).reshape(-1, 3)
        for p in (extras.get("parts") or [node["name"]]):
            if p in faces:
                faces[p].append(tri)
    out = {}
    for p, tris in faces.items():
        if tris:
            t = np.concatenate(tris)
            a, b, c = (positions[t[:, k]] for k in range(3))
            area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
            out[p] = ((a + b + c) / 3 * area[:, None]).sum(0) / area.sum()
    return out

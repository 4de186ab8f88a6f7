#!/usr/bin/env python3
"""Independent numpy reference for printmesh's losses (src/loss), written from the
PyTorch3D / PyTorch definitions (batch of one mesh):

- chamfer_distance(x, y, point_reduction="mean"): mean_i min_j |x_i-y_j|^2 + mean_j min_i |.|^2
- mesh_edge_loss(target_length=0): mean over unique edges of squared length
- edge uniformity: population std of edge lengths
- mesh_normal_consistency: for every edge, every pair of its incident faces (k faces -> k(k-1)/2
  pairs), n0 = (v1-v0) x (a-v0), n1 = -(v1-v0) x (b-v0) with a, b the faces' vertices opposite
  the edge; mean of 1 - cosine_similarity(n0, n1) (eps 1e-6 on each norm)
- mesh_laplacian_smoothing(method="uniform"): mean over vertices of |mean(neighbours) - v|
  (isolated vertex: |v|)
- cross_entropy (mean), soft Dice 1 - 2 sum(p g) / (sum p + sum g + 1e-6), mean over classes

Writes inputs and expected outputs to losses.json next to this file. Run: python3 losses.py
"""
import itertools
import json
import os

import numpy as np

rng = np.random.default_rng(20261213)
EPS_COS = 1e-6
EPS_DICE = 1e-6


def unique_edges(faces):
    edges = set()
    for f in faces:
        for k in range(3):
            a, b = int(f[k]), int(f[(k + 1) % 3])
            edges.add((min(a, b), max(a, b)))
    return sorted(edges)


def edge_loss(v, faces):
    e = np.array(unique_edges(faces))
    d = v[e[:, 0]] - v[e[:, 1]]
    return float(np.mean(np.sum(d * d, axis=1)))


def edge_uniformity(v, faces):
    e = np.array(unique_edges(faces))
    lengths = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    return float(np.std(lengths))  # numpy's default ddof=0: population std


def normal_consistency(v, faces):
    incident = {}
    for f in faces:
        for k in range(3):
            a, b = int(f[k]), int(f[(k + 1) % 3])
            opposite = int(f[(k + 2) % 3])
            incident.setdefault((min(a, b), max(a, b)), []).append(opposite)
    terms = []
    for (i, j), opp in incident.items():
        for a, b in itertools.combinations(opp, 2):
            e = v[j] - v[i]
            n0 = np.cross(e, v[a] - v[i])
            n1 = -np.cross(e, v[b] - v[i])
            cos = np.dot(n0, n1) / (max(np.linalg.norm(n0), EPS_COS) * max(np.linalg.norm(n1), EPS_COS))
            terms.append(1.0 - cos)
    return float(np.mean(terms)), len(terms)


def laplacian(v, faces):
    nbrs = [set() for _ in range(len(v))]
    for a, b in unique_edges(faces):
        nbrs[a].add(b)
        nbrs[b].add(a)
    total = 0.0
    for i in range(len(v)):
        if nbrs[i]:
            centroid = np.mean(v[sorted(nbrs[i])], axis=0)
        else:
            centroid = np.zeros(3)  # PyTorch3D: L row is just -I for deg 0
        total += np.linalg.norm(centroid - v[i])
    return float(total / len(v))


def chamfer(x, y):
    d = np.sum((x[:, None, :] - y[None, :, :]) ** 2, axis=2)
    return float(d.min(axis=1).mean() + d.min(axis=0).mean())


def softmax(z, axis):
    z = z - z.max(axis=axis, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=axis, keepdims=True)


def cross_entropy(logits, labels):
    """logits [B, C, X], labels [B, X]."""
    z = logits - logits.max(axis=1, keepdims=True)
    logp = z - np.log(np.exp(z).sum(axis=1, keepdims=True))
    b, _, x = logits.shape
    picked = logp[np.arange(b)[:, None], labels, np.arange(x)[None, :]]
    return float(-picked.mean())


def soft_dice(p, g, include_background):
    """p, g [B, C, X]."""
    inter = (p * g).sum(axis=(0, 2))
    sizes = p.sum(axis=(0, 2)) + g.sum(axis=(0, 2))
    dice = 1.0 - 2.0 * inter / (sizes + EPS_DICE)
    return float(dice[0 if include_background else 1:].mean())


def jitter(v, s=0.15):
    return v + rng.normal(scale=s, size=v.shape)


meshes = []
# Two tetrahedra glued along the face (0,1,2), kept once: edges 01, 12, 20 have 3 faces each.
tets_v = jitter(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.2, 0.2, -1], [0.2, 0.2, 1]], float))
tets_f = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3], [0, 1, 4], [1, 2, 4], [2, 0, 4]]
meshes.append(("two_tets", tets_v, tets_f))
# Octahedron (closed manifold).
oct_v = jitter(np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float))
oct_f = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
meshes.append(("octahedron", oct_v, oct_f))
# Open fan of 4 triangles (boundary edges) plus an isolated vertex 5.
fan_v = jitter(np.array([[0, 0, 0.3], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [2, 2, 2]], float))
fan_f = [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]]
meshes.append(("fan_isolated", fan_v, fan_f))

out = {"meshes": [], "chamfer": [], "per_class": {}, "sampling": {}, "voxel": {}}
for name, v, f in meshes:
    nc, pairs = normal_consistency(v, f)
    out["meshes"].append({
        "name": name,
        "verts": v.tolist(),
        "faces": f,
        "num_edges": len(unique_edges(f)),
        "num_face_pairs": pairs,
        "edge_length": edge_loss(v, f),
        "edge_uniformity": edge_uniformity(v, f),
        "normal_consistency": nc,
        "laplacian": laplacian(v, f),
    })

for n, m in [(40, 55), (7, 3), (1, 1)]:
    x = rng.normal(size=(n, 3))
    y = rng.normal(size=(m, 3)) + 0.3
    out["chamfer"].append({"pred": x.tolist(), "target": y.tolist(), "value": chamfer(x, y)})

pairs = [(rng.normal(size=(n, 3)), rng.normal(size=(m, 3))) for n, m in [(20, 30), (12, 9), (25, 25)]]
out["per_class"] = {
    "pairs": [{"pred": x.tolist(), "target": y.tolist()} for x, y in pairs],
    "value": float(np.mean([chamfer(x, y) for x, y in pairs])),
}

# Differentiable sampling on the octahedron: random faces and barycentric weights.
k = 16
faces = rng.integers(0, len(oct_f), size=k)
u, w = rng.random(k), rng.random(k)
bary = np.stack([1 - np.sqrt(u), np.sqrt(u) * (1 - w), np.sqrt(u) * w], axis=1)
tri = np.array(oct_f)[faces]
points = np.einsum("pk,pkd->pd", bary, oct_v[tri])
out["sampling"] = {"mesh": 1, "faces": faces.tolist(), "barycentric": bary.tolist(), "points": points.tolist()}

# Voxel losses: one flattened volume [C, X] and a batch [B, C, D, H, W].
c, x = 4, 30
logits = rng.normal(scale=2.0, size=(c, x))
labels = rng.integers(0, c, size=x)
probs = softmax(logits, 0)
onehot = np.eye(c)[labels].T
out["voxel"]["flat"] = {
    "logits": logits.tolist(), "labels": labels.tolist(),
    "cross_entropy": cross_entropy(logits[None], labels[None]),
    "dice": soft_dice(probs[None], onehot[None], True),
    "dice_no_background": soft_dice(probs[None], onehot[None], False),
}
b, c, d, h, w = 2, 3, 2, 3, 2
logits5 = rng.normal(scale=2.0, size=(b, c, d, h, w))
labels4 = rng.integers(0, c, size=(b, d, h, w))
probs5 = softmax(logits5, 1)
onehot5 = np.moveaxis(np.eye(c)[labels4], -1, 1)
flat = lambda t: t.reshape(t.shape[0], t.shape[1], -1)
out["voxel"]["batch"] = {
    "logits": logits5.tolist(), "labels": labels4.tolist(),
    "cross_entropy": cross_entropy(flat(logits5), labels4.reshape(b, -1)),
    "dice": soft_dice(flat(probs5), flat(onehot5), True),
    "dice_no_background": soft_dice(flat(probs5), flat(onehot5), False),
}

path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "losses.json")
with open(path, "w") as fh:
    json.dump(out, fh, indent=1)
print("wrote", path)
for m in out["meshes"]:
    print(m["name"], m["num_edges"], m["num_face_pairs"], m["edge_length"], m["edge_uniformity"], m["normal_consistency"], m["laplacian"])

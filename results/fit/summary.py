#!/usr/bin/env python3
"""One table per evaluation folder: mean Chamfer (x1e-3) and normal consistency per class, and
mean Dice, for the decoder's mesh, the fitted mesh and the voxel baseline; then the topology
counts. Usage: python3 results/fit/summary.py results/fit/<set> [...]"""
import csv, sys
from collections import defaultdict

METHODS = [("printmesh", "decoder"), ("printmesh + fit", "fit"), ("voxel (trilinear U-Net probabilities)", "voxel")]

def mean(xs):
    return sum(xs) / len(xs) if xs else float("nan")

for folder in sys.argv[1:]:
    cd, nc, kinds = defaultdict(list), defaultdict(list), {}
    for r in csv.DictReader(open(f"{folder}/classes.csv")):
        cd[r["method"], r["class"]].append(float(r["chamfer"]) * 1e3)
        nc[r["method"], r["class"]].append(float(r["normal_consistency"]))
        kinds[r["class"]] = r["kind"]
    cases = list(csv.DictReader(open(f"{folder}/cases.csv")))
    print(f"\n### {folder} ({len({c['case'] for c in cases})} cases)\n")
    print("| class | kind | " + " | ".join(f"{s} CD / NC" for _, s in METHODS) + " |")
    print("|---|---|" + "---|" * len(METHODS))
    wins = 0
    for c, k in kinds.items():
        cells = [f"{mean(cd[m, c]):.2f} / {mean(nc[m, c]):.3f}" for m, _ in METHODS]
        wins += mean(cd[METHODS[1][0], c]) <= mean(cd[METHODS[2][0], c])
        print(f"| {c} | {k} | " + " | ".join(cells) + " |")
    print(f"\nfit at or below the voxel baseline's Chamfer on {wins} of {len(kinds)} classes\n")
    print("| method | mean Dice | cases with self-intersections | gaps | intersection % | floaters | seconds |")
    print("|---|---|---|---|---|---|---|")
    for m, s in METHODS:
        rows = [r for r in cases if r["method"] == m]
        dice = mean([mean([float(v) for key, v in r.items() if key.startswith("dice_")]) for r in rows])
        folded = sum(int(r["self_intersections"]) > 0 for r in rows)
        print(f"| {s} | {dice:.3f} | {folded}/{len(rows)} | {mean([float(r['gaps']) for r in rows]):.2f} | "
              f"{mean([float(r['intersection_percent']) for r in rows]):.4f} | "
              f"{mean([float(r['floaters']) for r in rows]):.2f} | {mean([float(r['seconds']) for r in rows]):.2f} |")

#!/usr/bin/env python3
"""Per method of an eval folder's cases.csv: cases found (of COUNT), and the mean over all
COUNT cases of each case's mean part Dice, a case not found counting 0.

    python3 results/heart/mr_mix/summary.py COUNT FOLDER...
"""
import csv
import sys
from collections import defaultdict

count = int(sys.argv[1])
for folder in sys.argv[2:]:
    per = defaultdict(list)
    for row in csv.DictReader(open(f"{folder}/cases.csv")):
        dice = [float(row[k]) for k in row if k.startswith("dice_")]
        per[row["method"]].append(sum(dice) / len(dice))
    for method, cases in per.items():
        good = sum(d > 0.7 for d in cases)
        print(f"{folder}\t{method}\tfound {len(cases)}/{count}\tmean Dice (0 if not found) "
              f"{sum(cases) / count:.3f}\tcases over 0.7: {good}")

#!/usr/bin/env bash
# Trains the heart baselines of results/heart/tables.md with the shipped model's budget and
# copies their weights here: independent spheres (no shared walls) and no wall supervision.
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo build --locked --bin printmesh
for run in independent no_walls; do
  ./target/debug/printmesh train --config "results/heart/$run.train.json"
  cp "target/train/heart_$run/model.safetensors" "results/heart/$run.safetensors"
done

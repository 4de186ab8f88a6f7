#!/usr/bin/env bash
# Trains the heart baselines of results/heart/tables.md with the shipped model's budget and
# copies their weights here: independent spheres (no shared walls), no wall supervision, and
# the data-based template (phantom 0's labels meshed and decimated to 340 vertices).
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo build --locked --bin printmesh
for run in independent no_walls data_template; do
  ./target/debug/printmesh train --config "results/heart/$run.train.json" --force
  cp "target/train/heart_$run/model.safetensors" "results/heart/$run.safetensors"
done

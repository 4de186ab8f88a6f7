#!/usr/bin/env bash
# Trains the shipped default models (CPU, burn's flex backend) and copies each run's weights
# next to its config: models/<organ>.safetensors. Usage: models/train.sh [organ ...]
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --locked --bin printmesh
for organ in "${@:-heart heart_localiser hippocampus lungs}"; do
  for o in $organ; do
    ./target/debug/printmesh train --config "models/$o.json" --force
    cp "target/train/$o/model.safetensors" "models/$o.safetensors.tmp"
    mv "models/$o.safetensors.tmp" "models/$o.safetensors"
  done
done

#!/usr/bin/env bash
# Trains the shipped default models (CPU, burn's flex backend) and copies each run's weights
# next to its config: models/<organ>.safetensors. Usage: models/train.sh [organ ...]
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --locked --bin printmesh
for organ in "${@:-heart heart_localiser hippocampus hippocampus_localiser lungs}"; do
  for o in $organ; do
    # The hippocampus pair also trains on cases made from Colin27 (a real T1 and its AAL
    # labels; Python 3 with numpy, scipy and nibabel): made once, in target/.
    case "$o" in hippocampus*) tests/tools/fetch_test_data.sh colin27 >/dev/null ;; esac
    case "$o" in
      hippocampus) [ -d target/colin27_cases ] ||
        python3 models/colin27_cases.py target/colin27_cases 64 ;;
      hippocampus_localiser) [ -d target/colin27_heads ] ||
        python3 models/colin27_cases.py --heads target/colin27_heads 64 ;;
    esac
    ./target/debug/printmesh train --config "models/$o.json" --force
    cp "target/train/$o/model.safetensors" "models/$o.safetensors.tmp"
    mv "models/$o.safetensors.tmp" "models/$o.safetensors"
  done
done

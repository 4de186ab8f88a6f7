#!/usr/bin/env bash
# The main command of the browser app: builds the wasm bundle (first time: ~15 min on 2 cores,
# then seconds) and serves the page on http://127.0.0.1:8080/ (PORT=... to change).
set -euo pipefail
cd "$(dirname "$0")/.."
www/build.sh
exec node www/serve.mjs --port "${PORT:-8080}"

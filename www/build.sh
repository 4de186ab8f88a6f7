#!/usr/bin/env bash
# Builds the browser bundle into www/pkg: the printmesh crate for wasm32 (cargo), then its JS
# bindings (wasm-bindgen --target web: www/pkg/printmesh.js + printmesh_bg.wasm).
#   www/build.sh          dist: the size profile, opt-level "s", fat LTO, stripped (what the
#                         page and the tests use; slow to build)
#   www/build.sh release  the release profile: faster to build, larger (development)
# Installs, when missing, the wasm32 target and wasm-bindgen-cli 0.2.130 (the version
# Cargo.lock pins) into ~/.cache/printmesh/tools. No wasm-pack: with --no-opt --no-pack it only
# ran these two steps, and building it from source cost a fresh machine minutes. No wasm-opt
# either: Debian's wasm-opt breaks wasm-bindgen's output.
set -euo pipefail
cd "$(dirname "$0")/.."
TOOLS="${PRINTMESH_TOOLS:-$HOME/.cache/printmesh/tools}"
export PATH="$TOOLS/bin:$HOME/.cargo/bin:$PATH"

rustup target list --installed | grep -qx wasm32-unknown-unknown ||
  rustup target add wasm32-unknown-unknown
if ! wasm-bindgen --version 2>/dev/null | grep -q '0\.2\.130'; then
  echo "installing wasm-bindgen-cli 0.2.130 into $TOOLS (about 3 minutes, once)"
  cargo install --quiet --root "$TOOLS" wasm-bindgen-cli --version 0.2.130
fi

# dist (the default, what the page and the tests use): opt-level "s", fat LTO, stripped, so
# the wasm is under 5 MB gzip (tests/browser/e2e.mjs asserts it); release: a faster build for
# development (about 7 MB gzip: the size check of the e2e test fails on it).
case "${1:-dist}" in
  release|dist) profile="${1:-dist}" ;;
  *) echo "usage: www/build.sh [dist|release]" >&2; exit 2 ;;
esac
cargo build --locked --lib --target wasm32-unknown-unknown --profile "$profile"
target="${CARGO_TARGET_DIR:-target}"
wasm-bindgen --target web --out-dir www/pkg --out-name printmesh \
  "$target/wasm32-unknown-unknown/$profile/printmesh.wasm"
wasm=www/pkg/printmesh_bg.wasm
printf 'www/pkg: %s bytes raw, %s bytes gzip -9\n' "$(stat -c %s "$wasm")" "$(gzip -9c "$wasm" | wc -c)"
# The shipped models, which the wasm build does not embed: f16 copies of models/*.safetensors
# that the page fetches on first use (www/worker.js). Half the bytes; the accuracy cost is in
# www/README.md ("Size and speed").
node www/tools/f16.mjs www/models models/heart.safetensors models/heart_localiser.safetensors \
  models/hippocampus.safetensors models/hippocampus_localiser.safetensors models/lungs.safetensors

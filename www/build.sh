#!/usr/bin/env bash
# Builds the browser bundle into www/pkg: the printmesh crate for wasm32 through wasm-pack.
#   www/build.sh          release profile (what the tests use)
#   www/build.sh dist     size profile: opt-level "s", fat LTO, stripped (slow to build)
# Installs, when missing, the wasm32 target, wasm-bindgen-cli 0.2.130 (the version Cargo.lock
# pins) and wasm-pack 0.15.1 into ~/.cache/printmesh/tools. wasm-pack runs with --no-opt:
# Debian's wasm-opt breaks wasm-bindgen's output (../shared/TOOLCHAIN.md).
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
if ! wasm-pack --version 2>/dev/null | grep -q '0\.15\.1'; then
  echo "installing wasm-pack 0.15.1 into $TOOLS (about 3 minutes, once)"
  cargo install --quiet --root "$TOOLS" wasm-pack --version 0.15.1
fi

case "${1:-release}" in
  release) profile=(--release) ;;
  dist) profile=(--profile dist) ;;
  *) echo "usage: www/build.sh [release|dist]" >&2; exit 2 ;;
esac
wasm-pack --log-level warn build --target web --no-opt --no-pack --out-dir www/pkg \
  --out-name printmesh "${profile[@]}"
wasm=www/pkg/printmesh_bg.wasm
printf 'www/pkg: %s bytes raw, %s bytes gzip -9\n' "$(stat -c %s "$wasm")" "$(gzip -9c "$wasm" | wc -c)"

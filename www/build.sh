#!/usr/bin/env bash
# Builds the browser bundle into www/pkg: the printmesh crate for wasm32 (cargo), then its JS
# bindings (wasm-bindgen --target web: www/pkg/printmesh.js + printmesh_bg.wasm).
#   www/build.sh          release profile (what the tests use)
#   www/build.sh dist     size profile: opt-level "s", fat LTO, stripped (slow to build)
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

case "${1:-release}" in
  release|dist) profile="${1:-release}" ;;
  *) echo "usage: www/build.sh [release|dist]" >&2; exit 2 ;;
esac
cargo build --locked --lib --target wasm32-unknown-unknown --profile "$profile"
target="${CARGO_TARGET_DIR:-target}"
wasm-bindgen --target web --out-dir www/pkg --out-name printmesh \
  "$target/wasm32-unknown-unknown/$profile/printmesh.wasm"
wasm=www/pkg/printmesh_bg.wasm
printf 'www/pkg: %s bytes raw, %s bytes gzip -9\n' "$(stat -c %s "$wasm")" "$(gzip -9c "$wasm" | wc -c)"

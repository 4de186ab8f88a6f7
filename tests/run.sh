#!/usr/bin/env bash
# Runs every test of printmesh on a machine that has only Rust (rustup), Python 3 with pip
# and Node.js with npm: installs the checkers the tests call, builds the library for wasm32
# as well as natively, then runs the native test suite.
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n== %s (%s)\n' "$1" "$(date +%T)"; }

step "toolchain"
rustup target add wasm32-unknown-unknown

step "independent checkers: Khronos glTF validator (npm), meshio + trimesh (PyPI)"
npm ci --no-audit --no-fund --loglevel=error
python3 -m pip install --quiet --disable-pip-version-check -r tests/requirements.txt

step "wasm32 build of the library"
cargo build --locked --lib --target wasm32-unknown-unknown

step "native tests"
cargo test --locked

step "done"

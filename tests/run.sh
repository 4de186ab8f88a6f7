#!/usr/bin/env bash
# Runs every test of printmesh on a machine that has only Rust (rustup), Python 3 with pip
# and Node.js with npm: installs the checkers the tests call, builds the library for wasm32
# as well as natively, then runs the native test suite.
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n== %s (%s)\n' "$1" "$(date +%T)"; }

step "toolchain"
rustup target add wasm32-unknown-unknown

step "independent checkers: Khronos glTF validator (npm); meshio, trimesh, vtk, nibabel, pynrrd, SimpleITK (PyPI); nifti_tool (Debian nifti-bin)"
npm ci --no-audit --no-fund --loglevel=error
python3 -m pip install --quiet --disable-pip-version-check -r tests/requirements.txt
if ! command -v nifti_tool >/dev/null; then
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -qq && $sudo apt-get install -y -qq nifti-bin >/dev/null
fi

step "wasm32 build of the library"
cargo build --locked --lib --profile wasm-check --target wasm32-unknown-unknown

step "native tests"
cargo test --locked

step "done"

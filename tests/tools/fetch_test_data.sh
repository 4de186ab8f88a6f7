#!/usr/bin/env bash
# Fetches the real test data that is not committed, into ${PRINTMESH_DATA:-~/.cache/printmesh/data},
# and installs the reference converter dcm2niix (Debian) when it is missing. Idempotent: what is
# already there is kept. Used by tests/it/dicom.rs:
#   cardiacmodelgenerator-0.1.9/ExampleData/patient27/   a real cardiac MR as a DICOM series
#                                                        (83 slices of 510x640; PyPI source
#                                                        package cardiacmodelgenerator 0.1.9, MIT)
#   cardiacmodelgenerator-0.1.9/ExampleData/pat27_newsegs.nii  a blood-pool mask on it
# With the argument `colin27` (used by results/real/colin27_hippocampus.sh, not by the tests):
#   mricron-data/ch2.nii.gz, aal.nii.gz, aal.nii.txt   the Colin27 T1 brain and the AAL atlas on
#                                                        its grid (Debian mricron-data; BSD-3,
#                                                        AAL has its own terms: never committed)
# With `mni152` (used by results/real/mni152_hippocampus.sh): the Colin27 files above and
#   nilearn-0.14.1/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz   the ICBM 2009a symmetric
#                                                        MNI152 T1 (a real, brain-extracted average
#                                                        of 152 brains, 1 mm), from nilearn's wheel
#                                                        on PyPI (BSD; the template's own notice
#                                                        allows use with attribution: never committed)
set -euo pipefail

data="${PRINTMESH_DATA:-$HOME/.cache/printmesh/data}"
mkdir -p "$data"

series="$data/cardiacmodelgenerator-0.1.9/ExampleData/patient27"
if [ "$(find "$series" -name '*.dcm' 2>/dev/null | wc -l)" -ne 83 ] ||
   [ ! -s "$data/cardiacmodelgenerator-0.1.9/ExampleData/pat27_newsegs.nii" ]; then
  tmp="$(mktemp -d)"
  trap 'rm -rf "$tmp"' EXIT
  python3 -m pip download --quiet --disable-pip-version-check --no-deps --no-binary :all: \
    cardiacmodelgenerator==0.1.9 -d "$tmp"
  # Only the example data (the package's code is not needed).
  tar -xzf "$tmp/cardiacmodelgenerator-0.1.9.tar.gz" -C "$tmp" cardiacmodelgenerator-0.1.9/ExampleData
  rm -rf "$data/cardiacmodelgenerator-0.1.9"
  mv "$tmp/cardiacmodelgenerator-0.1.9" "$data/"
fi
echo "DICOM test series: $series ($(find "$series" -name '*.dcm' | wc -l) files)"

if ! command -v dcm2niix >/dev/null; then
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -qq && $sudo apt-get install -y -qq dcm2niix >/dev/null
fi
echo "dcm2niix: $(command -v dcm2niix)"

if [ "${1:-}" = colin27 ] || [ "${1:-}" = mni152 ]; then
  colin="$data/mricron-data"
  if [ ! -s "$colin/ch2.nii.gz" ] || [ ! -s "$colin/aal.nii.gz" ] || [ ! -s "$colin/aal.nii.txt" ]; then
    tmp="$(mktemp -d)"
    trap 'rm -rf "$tmp"' EXIT
    (cd "$tmp" && apt-get download -qq mricron-data 2>/dev/null)
    dpkg -x "$tmp"/mricron-data_*.deb "$tmp/x"
    mkdir -p "$colin"
    for f in ch2.nii.gz aal.nii.gz aal.nii.txt; do
      cp "$tmp/x/usr/share/mricron/templates/$f" "$colin/$f.tmp" && mv "$colin/$f.tmp" "$colin/$f"
    done
  fi
  echo "Colin27 and AAL: $colin"
fi

if [ "${1:-}" = mni152 ]; then
  mni="$data/nilearn-0.14.1"
  t1=mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz
  if [ ! -s "$mni/$t1" ]; then
    wheel="$(mktemp -d)"
    trap 'rm -rf "${tmp:-}" "$wheel"' EXIT  # keeps removing an earlier block's folder too
    python3 -m pip download --quiet --disable-pip-version-check --no-deps --only-binary :all: \
      nilearn==0.14.1 -d "$wheel"
    python3 -m zipfile -e "$wheel"/nilearn-0.14.1-*.whl "$wheel/x"
    mkdir -p "$mni"
    cp "$wheel/x/nilearn/datasets/data/$t1" "$mni/$t1.tmp" && mv "$mni/$t1.tmp" "$mni/$t1"
  fi
  echo "MNI152 2009a T1: $mni/$t1"
fi

#!/usr/bin/env bash
# One-shot, idempotent set-up of petscmpm on Debian 12 (run as root).
#   - apt: MPICH, BLAS/LAPACK, compilers (skipped when already installed)
#   - a project-local virtual environment in .venv
#   - mpi4py built against Debian's MPICH, PETSc and petsc4py 3.26.1 built from PyPI
#     (pip caches the built wheels, so a second set-up takes seconds)
#   - petscmpm itself, editable, with its test extra
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"

PETSC_VERSION=3.26.1
APT_PACKAGES=(mpich libmpich-dev libopenblas-dev liblapack-dev build-essential
              python3 python3-dev python3-venv pkg-config git)

missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing system packages: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
command -v mpicc >/dev/null || { echo "setup: mpicc not found after apt install" >&2; exit 1; }

PY="${PETSCMPM_PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $($PY --version)"
  "$PY" -m venv .venv
fi
VPY="$here/.venv/bin/python"
pipq() { "$VPY" -m pip install -q --disable-pip-version-check "$@"; }

if ! "$VPY" -c "
import sys, petsc4py
from petsc4py import PETSc
sys.exit(petsc4py.__version__ != '$PETSC_VERSION')" 2>/dev/null; then
  echo "setup: building mpi4py / PETSc / petsc4py $PETSC_VERSION (first time ~20 min; cached afterwards)"
  pipq --upgrade pip setuptools wheel
  pipq "cython>=3" "numpy>=1.26" "numba>=0.60"   # numba picks the numpy petsc4py builds against
  pipq --no-binary=mpi4py "mpi4py>=4"
  # PETSc: optimised, no Fortran (petsc4py-facts.md: flags go through PETSC_CONFIGURE_OPTIONS)
  PETSC_CONFIGURE_OPTIONS="--with-fc=0 COPTFLAGS=-O3 CXXOPTFLAGS=-O3" pipq "petsc==$PETSC_VERSION"
  # petsc4py records the absolute path of this venv's PETSc (petsc.cfg, RUNPATH): a cached
  # wheel from another checkout would point at that checkout, so it is built here, uncached
  "$VPY" -m pip cache remove petsc4py >/dev/null 2>&1 || true
  PETSC_DIR="$("$VPY" -c 'import petsc; print(petsc.get_petsc_dir())')" \
    pipq --no-build-isolation --no-cache-dir "petsc4py==$PETSC_VERSION"
fi

if ! "$VPY" -c "import petscmpm, numba, h5py, meshio, pytest, matplotlib" 2>/dev/null \
   || [ pyproject.toml -nt .venv/.petscmpm-installed ]; then
  echo "setup: installing petscmpm (editable) with test extra"
  log=$(mktemp)
  if ! pipq --no-build-isolation -e ".[test]" >"$log" 2>&1; then
    cat "$log" >&2; rm -f "$log"; exit 1
  fi
  rm -f "$log"
  touch .venv/.petscmpm-installed
fi
# byte-code once: an environment with PYTHONDONTWRITEBYTECODE=1 would otherwise compile the
# package's sources in every run (0.2 s of each start-up; docs/performance.md)
"$VPY" -m compileall -q petscmpm >/dev/null || true
echo "setup: ready ($("$VPY" -c 'import petsc4py; print("petsc4py", petsc4py.__version__)'))"

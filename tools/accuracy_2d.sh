#!/bin/bash
# The 2D interpolator study of docs/accuracy.md: every 2D case x every shape x 1/4/9 points
# per cell (ppc 1, 2, 3 per direction), 2 ranks.  About 40 minutes on the 2-core machine.
set -e
cd "$(dirname "$0")/.."
study=".venv/bin/python -m petscmpm.study"
all=linear,ugimp,cpgimp,cpgimp_stretch,cpdi1,cpdi2,ddmp,bspline2,bspline3
grid_only=linear,ugimp,cpgimp,cpgimp_stretch,ddmp,bspline2,bspline3
$study -options_file options/mms_ring.opts --h 0.05,0.025,0.0125,0.00625 --shapes $all \
  --ppc 1,2,3 --ranks 2 --set mms_amplitude=1e-4 --out docs/accuracy/ring_A1e-4
$study -options_file options/mms_vortex.opts --h 0.125,0.0625,0.03125 --shapes cpdi1,cpdi2 \
  --ppc 1,2,3 --ranks 2 --set mpm_cpdi_reach=4 --out docs/accuracy/vortex_A1
$study -options_file options/mms_vortex.opts --h 0.125,0.0625,0.03125 --shapes $grid_only \
  --ppc 1,2,3 --ranks 2 --out docs/accuracy/vortex_A1_grid
$study -options_file options/mms_vibration_2d.opts --h 0.125,0.0625,0.03125,0.015625 \
  --shapes $all --ppc 1,2,3 --ranks 2 --set mms_amplitude=0.1 --out docs/accuracy/vib2d_A0.1
$study -options_file options/mms_ring.opts --h 0.05,0.025,0.0125,0.00625 --shapes $all \
  --ppc 1,2,3 --ranks 2 --set mms_amplitude=0.1 --out docs/accuracy/ring_A0.1
# linear hats (linear, DDMP) blow up on the ring with USL (small-mass nodes at the polar
# rims); the same study with MUSL
$study -options_file options/mms_ring.opts --h 0.05,0.025,0.0125,0.00625 --shapes linear,ddmp \
  --ppc 1,2,3 --ranks 2 --set mms_amplitude=1e-4 --set mpm_scheme=musl \
  --out docs/accuracy/ring_A1e-4_musl

#!/usr/bin/env bash
# Regenerate the README's figures and tables: build the FMUs, run the paper scenario through
# them (the main job) and the stability-band sweep on Dask, then copy the figures into
# harness/figures/ (the README links them from there).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
attractor-dob build
attractor-dob run paper --out out/paper
rm -rf out/band
attractor-dob sweep harness/sweeps/stability_band.toml --out out/band --workers 2
mkdir -p harness/figures
cp out/paper/{metrics,disturbance,attractor,angles}.png harness/figures/
for f in out/band/*.png; do cp "$f" "harness/figures/band_$(basename "$f")"; done

#!/usr/bin/env bash
# Regenerate the README's figures: the paper scenario on the reference engine, then copy the
# figures into harness/figures/ (the README links them from there).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
attractor-dob run paper --engine reference --out out/paper-reference
mkdir -p harness/figures
cp out/paper-reference/{metrics,disturbance,attractor,angles}.png harness/figures/

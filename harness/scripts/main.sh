#!/usr/bin/env bash
# The main job: set up, build every FMU and the SSP into dist/, co-simulate the paper's
# scenario and write the report under out/paper/ (or the folder given as $1).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
OUT="${1:-out/paper}"
attractor-dob build
attractor-dob run paper --out "$OUT"
echo "report: $OUT/report.md"

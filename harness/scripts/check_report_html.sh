#!/usr/bin/env bash
# Render a run's report.html in headless Chromium (Debian's package) and take a screenshot:
#   bash harness/scripts/check_report_html.sh [out/paper/report.html] [SCREENSHOT.png]
# First checks that the file is self-contained (every <img> an embedded PNG, no external
# resource: harness.report.document.html_image_problems), then installs chromium with apt-get when it
# is missing (as root), renders the page once with a fresh profile, no network services and
# no GPU, and writes the screenshot (default: report_screenshot.png beside the report).
# Exits 1 when the file is not self-contained or Chromium wrote no screenshot.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
HTML="$(realpath "${1:-out/paper/report.html}")"
SHOT="$(realpath -m "${2:-$(dirname "$HTML")/report_screenshot.png}")"
[ -f "$HTML" ] || { echo "error: $HTML: no such file (run \`attractor-dob run paper --out out/paper\` first)" >&2; exit 1; }

python - "$HTML" <<'EOF'
import sys
from pathlib import Path
from harness.report.document import html_image_problems
n, problems = html_image_problems(Path(sys.argv[1]).read_text())
for p in problems:
    print(f"FAIL {p}")
print(f"{'ok  ' if not problems else 'FAIL'} {n} images, {'all embedded PNGs' if not problems else f'{len(problems)} problem(s)'}")
sys.exit(1 if problems or n == 0 else 0)
EOF

CHROMIUM="$(command -v chromium || true)"
if [ -z "$CHROMIUM" ]; then
  if [ "$(id -u)" != 0 ]; then
    echo "error: chromium is not installed; as root: apt-get install -y chromium" >&2
    exit 1
  fi
  echo "installing Debian's chromium (apt-get install -y chromium)..."
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium >/dev/null
  CHROMIUM="$(command -v chromium)"
fi

PROFILE="$(mktemp -d)"
trap 'rm -rf "$PROFILE"' EXIT
rm -f "$SHOT"
sandbox=()
[ "$(id -u)" = 0 ] && sandbox=(--no-sandbox)   # Chromium refuses to run as root with its sandbox
timeout 120 "$CHROMIUM" --headless "${sandbox[@]}" --disable-gpu --disable-background-networking \
  --disable-component-update --disable-sync --no-first-run --user-data-dir="$PROFILE" \
  --hide-scrollbars --window-size=1280,"${REPORT_SCREENSHOT_HEIGHT:-2400}" \
  --screenshot="$SHOT" "file://$HTML" >/dev/null 2>"$PROFILE/chromium.log" || true
if [ ! -s "$SHOT" ]; then
  echo "FAIL chromium wrote no screenshot; its log:" >&2
  tail -20 "$PROFILE/chromium.log" >&2
  exit 1
fi
echo "ok   screenshot $SHOT ($(stat -c %s "$SHOT") bytes)"

#!/usr/bin/env bash
# Create (once) the project's virtual environment in .venv and install the project into it,
# editable, with every extra. Sourced by main.sh and test.sh; safe to run again.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
PY="${PYTHON:-python3}"
VENV="${ATTRACTOR_DOB_VENV:-$ROOT/.venv}"
if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
stamp="$VENV/.installed-$(sha1sum "$ROOT/pyproject.toml" | cut -c1-12)"
if [ ! -f "$stamp" ]; then
  # pip's own chatter (setuptools' notice on editable installs, index warnings) goes to a log,
  # shown only when the install fails
  echo "env.sh: installing the project into $VENV (pip install -e .[all]; log: $VENV/pip-install.log)" >&2
  if ! { "$VENV/bin/python" -m pip install -q --upgrade pip \
         && "$VENV/bin/python" -m pip install -q -e "$ROOT[all]"; } >"$VENV/pip-install.log" 2>&1; then
    tail -40 "$VENV/pip-install.log" >&2
    echo "env.sh: pip install failed (full log: $VENV/pip-install.log)" >&2
    exit 1
  fi
  # ecospy's wheel ships its ecos CLI without the executable bit: set it (the tests cope either way)
  "$VENV/bin/python" - <<'PY' || true
import importlib.util, os, stat
spec = importlib.util.find_spec("ecospy")
for d in (spec.submodule_search_locations if spec else []):
    for name in ("ecos", "proxyfmu"):
        p = os.path.join(d, "binaries", name)
        if os.path.isfile(p):
            os.chmod(p, os.stat(p).st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
PY
  touch "$stamp"
fi
# adob_apt_install WHAT PKG...: apt-get install the Debian packages PKG that are missing, only when running
# as root and never fatal (without them the build makes linux64-only FMUs and the tests that need them skip,
# each saying why); one line when it installs, apt's and dpkg's output in $VENV/apt-install.log, shown
# only when the install fails. ATTRACTOR_DOB_NO_APT=1 leaves apt alone. This file installs what the build
# uses (MinGW-w64: the native FMUs' binaries/win64); test.sh what only the tests use.
adob_apt_install() {
  local what="$1" pkg missing="" log="$VENV/apt-install.log"
  shift
  [ "$(id -u)" = 0 ] && [ -z "${ATTRACTOR_DOB_NO_APT:-}" ] && command -v apt-get >/dev/null 2>&1 \
    && command -v dpkg >/dev/null 2>&1 || return 0
  for pkg in "$@"; do
    case "$(dpkg -s "$pkg" 2>/dev/null || true)" in
      *"Status: install ok installed"*) ;;
      *) missing="$missing $pkg" ;;
    esac
  done
  [ -n "$missing" ] || return 0
  echo "env.sh: apt-get install$missing ($what; log: $log)" >&2
  if ! { DEBIAN_FRONTEND=noninteractive apt-get update -q \
         && DEBIAN_FRONTEND=noninteractive apt-get install -y -q -o DPkg::Lock::Timeout=120 \
              --no-install-recommends $missing; } </dev/null >>"$log" 2>&1; then
    tail -20 "$log" >&2
    echo "env.sh: warning: could not install$missing (full log: $log); what needs it will skip or say so" >&2
  fi
  return 0
}
adob_apt_install "the build's win64 binaries" gcc-mingw-w64-x86-64
export PATH="$VENV/bin:$PATH"
cd "$ROOT"

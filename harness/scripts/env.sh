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
# Debian packages of the interop tests: libtbb12 (ecospy's ecos CLI and libecosc.so), gcc-mingw-w64-x86-64
# (the native FMUs' binaries/win64 and the win64 C hosts) and wine64 (runs them in the tests). Installed
# only when running as root, only when missing, never fatal: without them the tests that need
# them skip and say why. ATTRACTOR_DOB_NO_APT=1 leaves apt alone.
if [ "$(id -u)" = 0 ] && [ -z "${ATTRACTOR_DOB_NO_APT:-}" ] \
   && command -v apt-get >/dev/null 2>&1 && command -v dpkg >/dev/null 2>&1; then
  _adob_missing=""
  for _adob_pkg in libtbb12 gcc-mingw-w64-x86-64 wine64; do
    case "$(dpkg -s "$_adob_pkg" 2>/dev/null || true)" in
      *"Status: install ok installed"*) ;;
      *) _adob_missing="$_adob_missing $_adob_pkg" ;;
    esac
  done
  if [ -n "$_adob_missing" ]; then
    echo "env.sh: apt-get install -y$_adob_missing" >&2
    if ! { DEBIAN_FRONTEND=noninteractive apt-get update -qq \
           && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -o DPkg::Lock::Timeout=120 \
                --no-install-recommends $_adob_missing; } </dev/null >&2; then
      echo "env.sh: warning: could not install$_adob_missing; the tests that need it will skip" >&2
    fi
  fi
  unset _adob_missing _adob_pkg
fi
export PATH="$VENV/bin:$PATH"
cd "$ROOT"

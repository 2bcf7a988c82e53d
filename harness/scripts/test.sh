#!/usr/bin/env bash
# Set up and run the whole test suite (builds the FMUs first, so dist/ is never stale).
# Extra arguments go to pytest.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
adob_apt_install "the interop tests: ecos, Wine" libtbb12 wine64   # test-only Debian packages
attractor-dob build
python -m pytest -ra "$@"

#!/usr/bin/env bash
# Set up and run the whole test suite (builds the FMUs first, so dist/ is never stale).
# Extra arguments go to pytest.
#
#   bash harness/scripts/test.sh --quick [PYTEST ARGS]
# runs the quick subset for a change instead: units that need no built FMU (the core, the kernel's
# agreement with the specification, the report, embedding, cross-check, scenario parsing, the
# reference loop, the sweep spec, the repo's docs and code-shape checks), without the tests marked
# fmu, cosim, interop, dask or slow; it compiles only the two extensions (about 90 s of CPU).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
if [ "${1:-}" = "--quick" ]; then
  shift
  python -m harness.build.extensions >/dev/null   # the kernel and the master loop, when their sources changed
  python -m pytest -ra -q -m "not fmu and not cosim and not interop and not dask and not slow" \
    tests/core tests/kernel/test_config.py tests/kernel/test_state_format.py tests/kernel/test_compiled_kernel.py \
    tests/kernel/test_predict_series.py tests/harness/report tests/harness/embedding tests/harness/crosscheck \
    tests/harness/scenario/test_runspec.py tests/harness/scenario/test_limits.py \
    tests/harness/scenario/test_disturbance_inputs.py tests/harness/engine/test_reference_loop.py \
    tests/sweep/test_spec.py tests/repo/test_docs.py tests/repo/test_code_shape.py "$@"
  exit
fi
attractor-dob build
python -m pytest -ra "$@"

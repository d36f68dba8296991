#!/usr/bin/env bash
# Create .venv (if missing) and install the project with its test and external-host extras
# (libcosim, Ecos). Idempotent; quick when everything is installed already.
# In CI (CI=true, or SPACEROBOT_REQUIRE_ALL=1 as .ci/run sets it) everything is required: the
# external extra failing to install fails the set-up. Locally it is optional (its tests skip,
# and the test summary says so).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
REQUIRE_ALL=0
case "${CI:-}" in true|1|yes) REQUIRE_ALL=1 ;; esac
[ "${SPACEROBOT_REQUIRE_ALL:-0}" = 1 ] && REQUIRE_ALL=1
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
    .venv/bin/python -m pip install --quiet --upgrade pip
fi
if ! .venv/bin/python -m pip install --quiet -e ".[test,external]"; then
    if [ "$REQUIRE_ALL" = 1 ]; then
        echo "error: the external-host extra (libcosimpy, ecospy, tbb) could not be installed, and CI requires it" >&2
        exit 1
    fi
    echo "note: the external-host extra (libcosimpy, ecospy) could not be installed here; installing without it (its tests skip)" >&2
    .venv/bin/python -m pip install --quiet -e ".[test]"
fi

#!/usr/bin/env bash
# Create .venv (if missing) and install the project with its test extras. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e ".[test]"
# Optional: libcosim (an external master) for tests/test_external_hosts.py, which skips without it.
if ! .venv/bin/python -m pip install --quiet -e ".[test,external]"; then
    echo "note: libcosimpy could not be installed here; the libcosim tests will be skipped" >&2
fi

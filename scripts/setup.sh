#!/usr/bin/env bash
# Create .venv (if missing) and install the project with its test and external-host extras
# (libcosim, Ecos). Idempotent; quick when everything is installed already.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
    .venv/bin/python -m pip install --quiet --upgrade pip
fi
if ! .venv/bin/python -m pip install --quiet -e ".[test,external]"; then
    # the external hosts are optional: their tests skip without them
    echo "note: the external-host extra (libcosimpy, ecospy) could not be installed here; installing without it" >&2
    .venv/bin/python -m pip install --quiet -e ".[test]"
fi

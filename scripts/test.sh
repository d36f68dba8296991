#!/usr/bin/env bash
# The whole test suite on a fresh machine: set-up, then pytest (the FMUs are built by the
# tests themselves, into a temporary folder). Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/python -m pytest "$@"

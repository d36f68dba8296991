#!/usr/bin/env bash
# The paper's scenario end to end on a fresh machine: set-up, FMU build, both co-simulations
# (DSC-wAFA and DSC-woAFA), figures and report in out/paper/. Extra arguments go to
# `spacerobot compare` (e.g. --family practical, --stop-time 5). The FMU build is skipped when
# build/ was built from the same inputs (a rerun says `build/: 5 FMUs and 4 SSPs up to date`).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/spacerobot compare --family paper "$@"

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
# --retries/--timeout and a second, verbose attempt: a package registry that drops a download
# once (a fresh venv fetches ~300 MB) must not fail the set-up, and a real failure shows why
pip_install() { .venv/bin/python -m pip install --retries 10 --timeout 60 "$@"; }
if ! pip_install --quiet -e ".[test,external]" && ! pip_install -e ".[test,external]"; then
    if [ "$REQUIRE_ALL" = 1 ]; then
        echo "error: the external-host extra (libcosimpy, ecospy, tbb) could not be installed, and CI requires it" >&2
        exit 1
    fi
    echo "note: the external-host extra (libcosimpy, ecospy) could not be installed here; installing without it (its tests skip)" >&2
    pip_install --quiet -e ".[test]"
fi

# The native FMUs' Windows binaries and their tests under Wine (docs/hosts.md): the mingw-w64
# cross compiler and wine64 (Debian packages; wine64 lives in /usr/lib/wine). Installed where
# apt-get and root are available (about a minute); elsewhere a note (CI: an error), and the
# build makes no Windows binaries, their tests skip.
win_missing=()
command -v x86_64-w64-mingw32-gcc >/dev/null 2>&1 || win_missing+=(gcc-mingw-w64-x86-64)
command -v wine64 >/dev/null 2>&1 || command -v wine >/dev/null 2>&1 || [ -x /usr/lib/wine/wine64 ] \
    || win_missing+=(wine64)
if [ ${#win_missing[@]} -gt 0 ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
        && apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
            "${win_missing[@]}" >/dev/null; then
        echo "note: installed ${win_missing[*]} (the native FMUs' Windows binaries, tested under Wine)" >&2
    elif [ "$REQUIRE_ALL" = 1 ]; then
        echo "error: missing ${win_missing[*]} (Windows binaries and their Wine tests), which CI requires; not root, no apt-get, or apt-get failed" >&2
        exit 1
    else
        echo "note: ${win_missing[*]} not installed (not root, or no apt-get): the native FMUs get no Windows binaries and their tests skip" >&2
    fi
fi

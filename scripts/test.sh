#!/usr/bin/env bash
# Set up and run pathguide's whole test suite (unit, chi-square, reference-image and CLI tests,
# then the Python package's pytest suite, distributed rendering on a local Ray cluster included, in a
# virtual environment under target/pyenv).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-debian.sh --tests
cargo test --workspace "$@"

# The Python package: build and install it (release build, as `pip install .` does) into a venv
# kept under target/ (reused when rerun), then run its tests. The CLI just built by cargo test
# lets the tests compare statistics and metrics with the command line's.
venv=target/pyenv
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c 'import sys' >/dev/null 2>&1; then
    rm -rf "$venv"
    python3 -m venv "$venv"
fi
# ray: python/tests/test_distributed.py starts a two-node Ray cluster on this machine.
"$venv/bin/python" -m pip install --quiet pytest numpy ray
"$venv/bin/python" -m pip install --quiet --force-reinstall --no-deps .
if [ -z "${PATHGUIDE_BIN:-}" ] && [ -x target/debug/pathguide ]; then
    export PATHGUIDE_BIN="$PWD/target/debug/pathguide"
fi
"$venv/bin/python" -m pytest python/tests -q

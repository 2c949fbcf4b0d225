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
# The distributed tests start a Ray cluster, which advertises the machine's reachable address
# and listens on every interface. Where this script may make a network namespace (as root, with
# iproute2), the tests run in one of their own that has only the loopback interface, so the
# cluster can reach no other host and none can reach it; the fixture then checks that every node
# is on 127.0.0.1. Elsewhere they run as they are.
netns=""
if [ "$(id -u)" = 0 ] && command -v ip >/dev/null 2>&1; then
    netns="pathguide-test-$$"
    if ip netns add "$netns" 2>/dev/null && ip netns exec "$netns" ip link set lo up; then
        trap 'ip netns delete "$netns" 2>/dev/null || true' EXIT
    else
        ip netns delete "$netns" 2>/dev/null || true
        netns=""
    fi
fi
if [ -n "$netns" ]; then
    PATHGUIDE_LOOPBACK_ONLY=1 ip netns exec "$netns" "$venv/bin/python" -m pytest python/tests -q
else
    "$venv/bin/python" -m pytest python/tests -q
fi

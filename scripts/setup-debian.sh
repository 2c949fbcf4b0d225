#!/usr/bin/env bash
# Install what pathguide needs on Debian (bookworm or later), saying what it installs.
# Idempotent: does nothing when everything is present. With --tests, also what the test suite
# needs (Chromium, for the bench report's browser tests; Python 3 with venv and pip, for the
# Python package's tests).
set -euo pipefail

need=()
# Embree 3 (ray tracing kernel) and a C toolchain for linking.
dpkg -s libembree-dev >/dev/null 2>&1 || need+=(libembree-dev)
command -v cc >/dev/null 2>&1 || need+=(build-essential)
command -v pkg-config >/dev/null 2>&1 || need+=(pkg-config)
if [ "${1:-}" = "--tests" ]; then
    command -v chromium >/dev/null 2>&1 || need+=(chromium)
    # Python 3 with venv (Debian splits ensurepip into python3-venv) and pip.
    command -v python3 >/dev/null 2>&1 || need+=(python3)
    python3 -c 'import venv, ensurepip' >/dev/null 2>&1 || need+=(python3-venv)
    python3 -m pip --version >/dev/null 2>&1 || need+=(python3-pip)
fi

if [ ${#need[@]} -gt 0 ]; then
    echo "pathguide setup: installing Debian packages: ${need[*]}" >&2
    sudo_cmd=""
    if [ "$(id -u)" -ne 0 ]; then sudo_cmd="sudo"; fi
    $sudo_cmd apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq "${need[@]}" >/dev/null
fi

if ! command -v cargo >/dev/null 2>&1; then
    echo "pathguide setup: Rust (cargo, 1.80 or newer) is missing. Install it with rustup (https://rustup.rs) and run this again." >&2
    exit 1
fi

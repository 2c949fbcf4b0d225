#!/usr/bin/env bash
# Install what bench/mitsuba_speed.py needs for its Mitsuba 3 peer measurements:
#   - numpy and mitsuba==3.9.1 (pulls drjit) from PyPI, for the current python3;
#   - Debian's libllvm19, which Dr.Jit's LLVM backend (variant llvm_ad_rgb) loads at run time.
# Idempotent: each step is skipped when already satisfied. Run as root (apt-get).
# After it, run the benchmark with
#   export DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1
# (bench/mitsuba_speed.py sets it itself when the file exists and the variable is unset).
set -euo pipefail

PYTHON="${PYTHON:-python3}"
MITSUBA_VERSION="3.9.1"
LLVM_LIB="/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"

have_py_pkg() {  # $1 = import name, $2 = wanted version ('' = any)
    "$PYTHON" - "$1" "$2" <<'PY' >/dev/null 2>&1
import importlib, sys
m = importlib.import_module(sys.argv[1])
want = sys.argv[2]
sys.exit(0 if (not want or getattr(m, "__version__", "") == want) else 1)
PY
}

if have_py_pkg numpy ""; then
    echo "numpy: already installed"
else
    "$PYTHON" -m pip install --quiet numpy
fi

if have_py_pkg mitsuba "$MITSUBA_VERSION"; then
    echo "mitsuba $MITSUBA_VERSION: already installed"
else
    "$PYTHON" -m pip install --quiet "mitsuba==$MITSUBA_VERSION"
fi

if [ -e "$LLVM_LIB" ]; then
    echo "libllvm19: already installed ($LLVM_LIB)"
else
    if [ "$(id -u)" -ne 0 ]; then
        echo "libllvm19 missing and not root: run 'apt-get install -y libllvm19' as root" >&2
        exit 1
    fi
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y libllvm19 >/dev/null 2>&1 || { apt-get update >/dev/null && apt-get install -y libllvm19; }
    [ -e "$LLVM_LIB" ] || { echo "libllvm19 installed but $LLVM_LIB not found" >&2; exit 1; }
fi

# Check that both variants the benchmark uses can be selected.
DRJIT_LIBLLVM_PATH="${DRJIT_LIBLLVM_PATH:-$LLVM_LIB}" "$PYTHON" - <<'PY'
import mitsuba as mi
for v in ("scalar_rgb", "llvm_ad_rgb"):
    mi.set_variant(v)
print("mitsuba", mi.__version__, "variants ok: scalar_rgb, llvm_ad_rgb")
PY

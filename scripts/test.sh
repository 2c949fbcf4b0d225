#!/usr/bin/env bash
# Set up and run pathguide's whole test suite (unit, chi-square, reference-image and CLI tests).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-debian.sh --tests
cargo test --workspace "$@"

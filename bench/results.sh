#!/usr/bin/env bash
# The runs behind docs/RESULTS.md: every shared scene with path, vorba, product, guided and ppg at
# 60 s and 120 s of wall-clock time per render (training included), 2 threads, seed 0, one render
# after another. Run it on an otherwise idle machine (about 75 minutes). The HTML reports land in
# out/bench-60/index.html and out/bench-120/index.html; docs/RESULTS.md is regenerated from both
# results.json files (its hand-written "## Analysis" section is kept).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p pathguide
scenes=(scenes/cbox/scene.xml scenes/cbox-glossy/scene.xml scenes/living-room/scene.xml scenes/veach-mis/scene.xml
    scenes/caustic-glass/scene.xml scenes/rings/scene.xml scenes/lamp-room/scene.xml)
# Budgets in seconds: the arguments (e.g. `bench/results.sh 60`), else 60 and 120.
if [ $# -gt 0 ]; then budgets=("$@"); else budgets=(60 120); fi
for t in "${budgets[@]}"; do
    ./target/release/pathguide bench "${scenes[@]}" --integrators path,vorba,product,guided,ppg \
        --time "$t" --threads 2 --out "out/bench-$t" --quiet
done
dirs=()
for t in "${budgets[@]}"; do dirs+=("out/bench-$t"); done
./target/release/pathguide report "${dirs[@]}" --markdown docs/RESULTS.md

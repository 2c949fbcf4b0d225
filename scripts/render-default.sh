#!/usr/bin/env bash
# Set up, build and render the embedded default scene (scenes/glossy-box) to glossy-box.exr/.png.
# Extra arguments go to `pathguide render` (e.g. --integrator path --spp 256).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-debian.sh
cargo build --release -p pathguide --quiet
./target/release/pathguide render scenes/glossy-box/scene.xml -o glossy-box.exr "$@"
echo "wrote glossy-box.exr and glossy-box.png" >&2

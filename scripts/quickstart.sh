#!/usr/bin/env bash
# Set up (scripts/setup.sh), then fly the main job and print the tracking figures.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
mkdir -p out
.venv/bin/quad-fntsmc sim --scenario helix_disturbed --plot out/helix_disturbed.png

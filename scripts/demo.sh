#!/usr/bin/env bash
# Set up the venv (first run ~1 min) and run the main job on the built-in defaults:
# the paper's 90-degree motion, simulated with the RFE model; summary on the terminal,
# time histories and a plot under out/.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/env.sh
flexarm simulate --out out/paper_90.csv --plot out/paper_90.png

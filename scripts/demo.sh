#!/usr/bin/env bash
# Set up the venv (first run ~1 min) and run the main job on the built-in defaults (the paper's
# data and its 90-degree motion): simulate the flexible arm, then plan the compensated trajectory
# the paper's way and the full way. Summaries on the terminal; CSVs, JSON and figures under out/.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/env.sh
flexarm simulate --out out/paper_90.csv --plot out/paper_90.png
flexarm plan --preset paper --out out/plan_paper
flexarm plan --preset full --out out/plan_full
echo "next: . .venv/bin/activate (flexarm, planner, simulator on the PATH); flexarm --help"

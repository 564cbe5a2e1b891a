#!/usr/bin/env bash
# Set up the venv (first run ~1 min) and run every check: ruff, install checks, the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/env.sh requirements-dev.txt
ruff check .
python .ci/check_install.py --prefix "$VIRTUAL_ENV" --colcon
python -m pytest -q "$@"

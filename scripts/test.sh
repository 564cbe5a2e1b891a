#!/usr/bin/env bash
# Set up the venv (first run ~1 min) and run every check: ruff, install checks, the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/env.sh requirements-dev.txt
ruff check .
python .ci/check_install.py --prefix "$VIRTUAL_ENV" --colcon
# the tests import this checkout's flexarm_ros (not the installed copy env.sh compiled): its
# kernels are compiled here, once, before the suite (a warm cache makes this a 2 s check)
python -m flexarm_ros.cli compile
python -m pytest -q "$@"

# Sourced by the other scripts: create/refresh the project venv and the ROS environment.
# Usage: . scripts/env.sh [requirements file]
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${FLEXARM_VENV:-$ROOT/.venv}
REQ=${1:-$ROOT/requirements.txt}
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
# shellcheck disable=SC1091
. "$VENV/bin/activate"
python -m pip install -q --disable-pip-version-check -r "$REQ"
# non-editable: `pip install -e` would skip the data files (ament marker, lib/flexarm_ros launchers)
python -m pip install -q --disable-pip-version-check --no-deps --force-reinstall "$ROOT"
export AMENT_PREFIX_PATH="$VIRTUAL_ENV"          # the PyPI ROS wheels do not set it
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 1 ))}
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
export MPLBACKEND=Agg

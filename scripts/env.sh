# Sourced by the other scripts: create/refresh the project venv and the ROS environment.
# Usage: . scripts/env.sh [requirements file]
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${FLEXARM_VENV:-$ROOT/.venv}
REQ=${1:-$ROOT/requirements.txt}
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
if ! grep -q "flexarm_ros: ROS environment" "$VENV/bin/activate"; then
  # so that `. .venv/bin/activate` alone gives a shell where flexarm and the nodes run
  cat >> "$VENV/bin/activate" <<'ACTIVATE'
# flexarm_ros: ROS environment the PyPI wheels need (they set none)
export AMENT_PREFIX_PATH="$VIRTUAL_ENV"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
ACTIVATE
fi
# shellcheck disable=SC1091
. "$VENV/bin/activate"
python -m pip install -q --disable-pip-version-check -r "$REQ"
# non-editable: `pip install -e` would skip the data files (ament marker, lib/flexarm_ros launchers).
# Reinstalled only when the package's files changed: a reinstall gives every module a new mtime,
# which makes numba's cache of the compiled kernels stale (1-3 min to compile again).
stamp="$VENV/.flexarm_ros_source"
source_hash=$(cd "$ROOT" && python - <<'HASH'
import hashlib, pathlib
h = hashlib.sha256()
for top in ("flexarm_ros", "config", "launch", "resource", "scripts/ros", "setup.py", "setup.cfg", "package.xml"):
    for f in sorted(p for p in [pathlib.Path(top), *pathlib.Path(top).rglob("*")] if p.is_file()):
        if "__pycache__" not in f.parts:
            h.update(str(f).encode() + b"\0" + f.read_bytes())
print(h.hexdigest())
HASH
)
if [ "$(cat "$stamp" 2>/dev/null)" != "$source_hash" ]; then
  python -m pip install -q --disable-pip-version-check --no-deps --force-reinstall "$ROOT"
  echo "$source_hash" > "$stamp"
fi
export AMENT_PREFIX_PATH="$VIRTUAL_ENV"          # the PyPI ROS wheels do not set it
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 1 ))}
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
export MPLBACKEND=Agg
flexarm compile                                   # the kernels, once per install (1-3 min); then instant

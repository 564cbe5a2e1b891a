#!/usr/bin/env bash
# Record a run, replay it, and report it — the ROS side end to end, in a venv from PyPI wheels.
#   1. planner + simulator as processes (what `ros2 run flexarm_ros ...` starts): the simulator
#      executes the planner's latched trajectory; both record their bags under bags/
#   2. replay the planner's bag into a second simulator (the recorded plan drives it again)
#   3. `flexarm report` on the first simulator bag: figures + summary under <bag>/report/
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/env.sh
lib="$VIRTUAL_ENV/lib/flexarm_ros"
root=${BAG_ROOT:-bags/demo_$(date -u +%Y%m%dT%H%M%S)}
mkdir -p "$root"
wait_for() {  # wait_for FILE PATTERN SECONDS
  for _ in $(seq "$3"); do grep -q "$2" "$1" 2>/dev/null && return 0; sleep 1; done
  echo "timed out waiting for '$2' in $1" >&2; cat "$1" >&2; return 1
}
"$lib/simulator" --ros-args -p bag_dir:="$root/run" -p real_time_factor:=0.0 > "$root/simulator.log" 2>&1 &
sim=$!
"$lib/planner" --ros-args -p bag_dir:="$root/run" > "$root/planner.log" 2>&1 &
plan=$!
wait_for "$root/simulator.log" "trajectory 1 completed" 180
kill -INT $plan $sim; wait $plan $sim || true
echo "recorded: $(ls -d "$root"/run/*)"
"$lib/simulator" --ros-args -p bag_dir:="$root/replayed" -p real_time_factor:=0.0 > "$root/simulator2.log" 2>&1 &
sim=$!
"$lib/replay" --ros-args -p bag:="$(ls -d "$root"/run/planner_*)" -p rate:=4.0 > "$root/replay.log" 2>&1
wait_for "$root/simulator2.log" "trajectory 1 completed" 60
kill -INT $sim; wait $sim || true
grep "completed" "$root/simulator.log" "$root/simulator2.log" | sed 's/.*\]: //'
flexarm report "$(ls -d "$root"/run/simulator_*)"

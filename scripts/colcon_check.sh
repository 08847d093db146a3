#!/usr/bin/env bash
# Build train_rough_ros as a normal ROS 2 package with colcon in a scratch workspace, then
# check that it imports from the install space and that config/ was installed under share/.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
venv=${VENV:-$here/.venv}
case "$venv" in /*) ;; *) venv="$here/$venv" ;; esac
ws=$(mktemp -d)
trap 'rm -rf "$ws"' EXIT
pkg="$ws/src/train_rough_ros"
mkdir -p "$pkg"
# A copy of what the package ships (not the venv or old build folders of the checkout).
cp -r "$here"/{package.xml,setup.py,setup.cfg,resource,train_rough_ros,config,launch} "$pkg/"
find "$pkg" -name __pycache__ -prune -exec rm -rf {} +
export PATH="$venv/bin:$PATH"
(cd "$ws" && colcon build --event-handlers console_direct- >"$ws/build.log" 2>&1) || {
  tail -40 "$ws/build.log"; echo "colcon build failed"; exit 1; }
share="$ws/install/train_rough_ros/share/train_rough_ros"
test -f "$share/config/vehicles/manchester_coach.yaml" || { echo "config not installed"; exit 1; }
test -f "$share/package.xml" || { echo "package.xml not installed"; exit 1; }
test -x "$ws/install/train_rough_ros/lib/train_rough_ros/roughness_node" || {
  echo "roughness_node not installed under lib/train_rough_ros"; exit 1; }
# shellcheck disable=SC1091
set +u; source "$ws/install/setup.bash"; set -u
cd /tmp
python - "$ws" <<'PY'
import sys
import train_rough_ros
from train_rough_ros.paths import default_vehicle_path
ws = sys.argv[1]
assert train_rough_ros.__file__.startswith(ws + '/install/'), train_rough_ros.__file__
assert str(default_vehicle_path()).startswith(ws + '/install/'), default_vehicle_path()
print('colcon check: imports from', train_rough_ros.__file__)
print('colcon check: default vehicle', default_vehicle_path())
from train_rough_ros.model.track_file import track_path
assert str(track_path('ballasted')).startswith(ws + '/install/') and track_path('ballasted').is_file()
print('colcon check: track file', track_path('ballasted'))
PY
"$ws/install/train_rough_ros/lib/train_rough_ros/train-rough" model >/dev/null
"$ws/install/train_rough_ros/lib/train_rough_ros/train-rough" model --track ballasted >/dev/null
# The node from the install space with the installed parameter file (and DDS profile), for a
# few seconds, stopped with Ctrl-C.
node_log="$ws/node.log"
ROS_DOMAIN_ID=231 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST timeout -s INT 10 \
  "$ws/install/train_rough_ros/lib/train_rough_ros/roughness_node" \
  --ros-args --params-file "$share/config/node.yaml" >"$node_log" 2>&1 || true
grep -q "sensors on" "$node_log" || { cat "$node_log"; echo "node did not start"; exit 1; }
grep -q "$share/config/fastdds.xml" "$node_log" || {
  cat "$node_log"; echo "node did not use the installed DDS profile"; exit 1; }
if grep -q Traceback "$node_log"; then cat "$node_log"; echo "node traceback"; exit 1; fi
echo "colcon check: node ran from the install space with $share/config/node.yaml"
echo "colcon check: ok"

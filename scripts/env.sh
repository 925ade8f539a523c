# Source this file (bash) for a shell with the built workspace:  source scripts/env.sh
# It activates .venv (which holds ROS 2 Jazzy's core wheels unless a stock /opt/ros/jazzy was
# sourced before), makes .venv a ROS prefix and sources install/setup.bash when it exists
# (and .venv/ros2cli/install, composition_interfaces of `scripts/setup --ros2cli`).
_eha_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ ! -x "$_eha_root/.venv/bin/python" ]; then
  echo "eha: no .venv yet; run scripts/setup first" >&2
  return 1 2>/dev/null || exit 1
fi
export VIRTUAL_ENV="$_eha_root/.venv"
case ":$PATH:" in *":$VIRTUAL_ENV/bin:"*) ;; *) export PATH="$VIRTUAL_ENV/bin:$PATH" ;; esac
if [ "${ROS_DISTRO:-}" != jazzy ]; then
  # The venv is the ROS prefix (share/, lib/ of the ros-jazzy-* wheels).
  export ROS_DISTRO=jazzy ROS_VERSION=2 ROS_PYTHON_VERSION=3
  export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
  export EHA_ROS_FROM_WHEELS=1
fi
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# The graph runs on one machine (the actuator's PC); keep discovery on this host by default.
# With Fast DDS and nothing chosen: UDP on loopback, no shared memory (docs/nodes.md).
if [ "$RMW_IMPLEMENTATION" = rmw_fastrtps_cpp ] && [ -z "${ROS_AUTOMATIC_DISCOVERY_RANGE:-}" ] \
   && [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" ]; then
  export FASTRTPS_DEFAULT_PROFILES_FILE="$_eha_root/src/eha_common/config/fastdds_localhost.xml"
  export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
if [ -f "$VIRTUAL_ENV/ros2cli/install/local_setup.bash" ]; then
  # composition_interfaces, built by `scripts/setup --ros2cli` for launch_ros.
  # shellcheck disable=SC1091
  source "$VIRTUAL_ENV/ros2cli/install/local_setup.bash"
fi
if [ -f "$_eha_root/install/setup.bash" ]; then
  # shellcheck disable=SC1091
  source "$_eha_root/install/setup.bash"
fi
unset _eha_root

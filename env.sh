# Source me: activates .venv/ and the colcon workspace in install/.
_rths_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" && pwd)"
# shellcheck disable=SC1091
source "$_rths_root/.venv/bin/activate"
# colcon's setup scripts read unset variables
set +u
# shellcheck disable=SC1091
source "$_rths_root/install/local_setup.bash"
export PATH="$_rths_root/install/bin:$PATH"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
unset _rths_root

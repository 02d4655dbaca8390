# Source me from bash (or zsh):   source env.sh
#
# Gives this shell the workspace environment: the virtual environment .venv with the
# ROS 2 Jazzy PyPI wheels (.venv/local_setup.sh, written by `make setup`, plays the part
# of /opt/ros/jazzy/setup.bash) and the colcon install/ space (install/local_setup.*),
# so that `python -c 'import rclpy, sma_msgs.msg'` works and ament_index_python finds
# the sma_* packages. Run `make setup` first (it builds .venv and install/).

if [ -n "${BASH_VERSION:-}" ]; then
  _sma_root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
elif [ -n "${ZSH_VERSION:-}" ]; then
  # shellcheck disable=SC2296
  _sma_root="$(cd "$(dirname "${(%):-%x}")" && pwd)"
else
  _sma_root="$(pwd)"
fi

if [ ! -f "$_sma_root/.venv/local_setup.sh" ]; then
  echo "env.sh: $_sma_root/.venv is not set up; run 'make setup' in $_sma_root first" >&2
  unset _sma_root
  return 1 2>/dev/null || exit 1
fi

# ROS 2 Jazzy from the wheels (the /opt/ros/jazzy underlay).
. "$_sma_root/.venv/local_setup.sh"

# The workspace overlay built by colcon (absent before the first build).
if [ -f "$_sma_root/install/local_setup.bash" ] && [ -n "${BASH_VERSION:-}" ]; then
  . "$_sma_root/install/local_setup.bash"
elif [ -f "$_sma_root/install/local_setup.zsh" ] && [ -n "${ZSH_VERSION:-}" ]; then
  . "$_sma_root/install/local_setup.zsh"
elif [ -f "$_sma_root/install/local_setup.sh" ]; then
  COLCON_CURRENT_PREFIX="$_sma_root/install" . "$_sma_root/install/local_setup.sh"
fi

export SMA_WS="$_sma_root"
unset _sma_root

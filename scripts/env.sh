# Sourced by the scripts: the venv, loopback-only DDS discovery and a run-specific domain id.
# shellcheck shell=bash
TCOPC_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export PATH="$TCOPC_ROOT/.venv/bin:$PATH"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
unset ROS_LOCALHOST_ONLY
if [[ -z "${ROS_DOMAIN_ID:-}" ]]; then
  # 1..101, from this shell's PID: separate concurrent runs on one machine.
  export ROS_DOMAIN_ID=$(( ($$ % 101) + 1 ))
fi
export MPLBACKEND=Agg

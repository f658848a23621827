# Sourced by the scripts: the venv, loopback-only DDS discovery and a run-specific domain id.
# shellcheck shell=bash
TCOPC_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export PATH="$TCOPC_ROOT/.venv/bin:$PATH"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
unset ROS_LOCALHOST_ONLY
# Domain ids a run may take: TCOPC_DOMAIN_IDS=LO-HI (within 1..101) keeps concurrent suites apart.
tcopc_domain_range() {
  local lo=1 hi=101
  if [[ "${TCOPC_DOMAIN_IDS:-}" =~ ^([0-9]+)-([0-9]+)$ ]] && (( BASH_REMATCH[1] >= 1 &&
      BASH_REMATCH[1] <= BASH_REMATCH[2] && BASH_REMATCH[2] <= 101 )); then
    lo=${BASH_REMATCH[1]} hi=${BASH_REMATCH[2]}
  fi
  echo "$lo $hi"
}
if [[ -z "${ROS_DOMAIN_ID:-}" ]]; then
  # from this shell's PID: separate concurrent runs on one machine.
  read -r _lo _hi < <(tcopc_domain_range)
  export ROS_DOMAIN_ID=$(( _lo + ($$ % (_hi - _lo + 1)) ))
  unset _lo _hi
fi
export MPLBACKEND=Agg

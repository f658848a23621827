#!/usr/bin/env bash
# Shell orchestration of a TCoPC network run: the same options, output layout and clean shutdown
# as scripts/run_network.py, with each node started by `ros2 run tcopc_ros <exe>` when `ros2` is
# on PATH (a ROS 2 Jazzy install), otherwise by the executable where `ros2 run` finds it:
# <prefix>/lib/tcopc_ros/<exe> for a prefix on AMENT_PREFIX_PATH (a colcon install, or the venv).
#
#   scripts/run_network.sh --scenario paper-impulse --controller tcopc --duration 5 --out out/run1
#
# Options: --scenario NAME|FILE --controller tcopc|tdpa|tdpn|wave|none --q 1,1e-4,1 --duration S --rate HZ
#          --out DIR [--namespace /tcopc] [--rt-priority N] [--record-links] [--connect-timeout S]
#          [--stop-timeout S] [--set NODE.PARAM=VALUE ...] [--hosts single|netns]
#          [--only ROLE,...] [--external NAME,...] [--strict-graph] [--transport udp|shm]
#          [--no-fanout] [--quiet]
# Exit: 0 completed or diverged (reported), 1 a process failed / no connection, 2 bad
# configuration, 3 stopped for an intrusion (--strict-graph), 130 interrupted.
set -uo pipefail

usage() { sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; }

SCENARIO=paper-impulse CONTROLLER="" Q="" DURATION="" RATE="" OUT="" NS=/tcopc RT=10
RECORD_LINKS="" CONNECT_TIMEOUT=60 STOP_TIMEOUT=5 QUIET="" SETS=() HOSTS=single ONLY="" EXTERNAL=""
TRANSPORT=udp NO_FANOUT=""
# One-line errors in the package's form: "run_network.sh: error: FIELD: expected X, got Y".
die() { echo "run_network.sh: error: $1: expected $2, got $3" >&2; exit 2; }
need() { [[ $# -ge 2 && -n "$2" && "$2" != --* ]] || die "$1" "a value" "nothing"; }
while [[ $# -gt 0 ]]; do
  case "$1" in
    --scenario|--controller|--q|--duration|--rate|--out|--namespace|--rt-priority|\
    --connect-timeout|--stop-timeout|--set|--hosts|--only|--external|--transport) need "$@" ;;
  esac
  case "$1" in
    --scenario) SCENARIO="$2"; shift 2 ;;
    --controller) CONTROLLER="$2"; shift 2 ;;
    --q) Q="$2"; shift 2 ;;
    --duration) DURATION="$2"; shift 2 ;;
    --rate) RATE="$2"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    --namespace) NS="$2"; shift 2 ;;
    --rt-priority) RT="$2"; shift 2 ;;
    --record-links) RECORD_LINKS=1; shift ;;
    --connect-timeout) CONNECT_TIMEOUT="$2"; shift 2 ;;
    --stop-timeout) STOP_TIMEOUT="$2"; shift 2 ;;
    --set) SETS+=(--set "$2"); shift 2 ;;
    --hosts) HOSTS="$2"; shift 2 ;;
    --only) ONLY="$2"; shift 2 ;;
    --external) EXTERNAL="$2"; shift 2 ;;
    --transport) TRANSPORT="$2"; shift 2 ;;
    --strict-graph) SETS+=(--set hub.strict_graph=true); shift ;;
    --no-fanout) NO_FANOUT=1; shift ;;
    --quiet) QUIET=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) die "arguments" "the options listed by --help" "'$1'" ;;
  esac
done
[[ -n "$OUT" ]] || die --out "an output folder (required)" "nothing"
case "$CONTROLLER" in ""|tcopc|tdpa|tdpn|wave|none) ;; *)
  die --controller "one of tcopc, tdpa, tdpn, wave, none" "'$CONTROLLER'" ;;
esac
[[ "$RT" =~ ^[0-9]{1,2}$ ]] || die --rt-priority "an integer 0..99" "'$RT'"
[[ "$CONNECT_TIMEOUT" =~ ^[0-9]+(\.[0-9]+)?$ && ! "$CONNECT_TIMEOUT" =~ ^0+(\.0+)?$ ]] ||
  die --connect-timeout "a number of seconds > 0" "'$CONNECT_TIMEOUT'"
# whole seconds here: the stop loop counts 50 ms ticks in shell arithmetic
[[ "$STOP_TIMEOUT" =~ ^[0-9]+$ && "$STOP_TIMEOUT" -gt 0 ]] ||
  die --stop-timeout "a whole number of seconds > 0" "'$STOP_TIMEOUT'"
[[ "$NS" =~ ^(/[A-Za-z_][A-Za-z0-9_]*)+$ ]] ||
  die --namespace "an absolute ROS namespace such as /tcopc" "'$NS'"
case "$HOSTS" in single|netns) ;; *) die --hosts "one of single, netns" "'$HOSTS'" ;; esac
case "$TRANSPORT" in udp|shm) ;; *) die --transport "one of udp, shm" "'$TRANSPORT'" ;; esac
[[ "$HOSTS" == netns && "$TRANSPORT" == shm ]] &&
  die --transport "udp with --hosts netns (shared memory does not cross hosts)" "shm"
# --scenario, --q, --duration, --rate, --set and --out are checked by tcopc_ros.ros.params
# below (the same function as the Python runner), before anything is written or started.

# Loopback-only discovery and a run-specific domain id (unless the user gave one).
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
unset ROS_LOCALHOST_ONLY
if [[ -z "${ROS_DOMAIN_ID:-}" ]]; then
  DLO=1 DHI=101   # TCOPC_DOMAIN_IDS=LO-HI narrows the range (concurrent suites on one machine)
  if [[ "${TCOPC_DOMAIN_IDS:-}" =~ ^([0-9]+)-([0-9]+)$ ]] && (( BASH_REMATCH[1] >= 1 &&
      BASH_REMATCH[1] <= BASH_REMATCH[2] && BASH_REMATCH[2] <= 101 )); then
    DLO=${BASH_REMATCH[1]} DHI=${BASH_REMATCH[2]}
  fi
  export ROS_DOMAIN_ID=$(( DLO + RANDOM % (DHI - DLO + 1) ))
fi
export PYTHONUNBUFFERED=1 RCUTILS_COLORIZED_OUTPUT=0
export RMW_FASTRTPS_PUBLICATION_MODE="${RMW_FASTRTPS_PUBLICATION_MODE:-SYNCHRONOUS}"
# tiny matrices only: no (spinning) BLAS worker threads next to the real-time loops
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
# nodes stop when this script is gone, even if it was killed with SIGKILL
export TCOPC_EXIT_WITH_PARENT=1
PY="${TCOPC_PYTHON_RUN:-python3}"
command -v "$PY" >/dev/null || { echo "run_network.sh: error: python: expected '$PY' on PATH" >&2; exit 2; }
PREFIX_PY="$("$PY" -c 'import sys; print(sys.prefix)')"
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:-$PREFIX_PY}"
# emulated hosts need root and network namespaces: say so before anything is written
if [[ "$HOSTS" == netns ]]; then "$PY" -m tcopc_ros.ros.hosts check || exit 2; fi

# Parameter files and the run folder, by the same function the Python runner uses.
PARAM_ARGS=(--prog run_network.sh --scenario "$SCENARIO" --out "$OUT")
[[ -n "$CONTROLLER" ]] && PARAM_ARGS+=(--controller "$CONTROLLER")
[[ -n "$Q" ]] && PARAM_ARGS+=(--q "$Q")
[[ -n "$DURATION" ]] && PARAM_ARGS+=(--duration "$DURATION")
[[ -n "$RATE" ]] && PARAM_ARGS+=(--rate "$RATE")
[[ -n "$RECORD_LINKS" ]] && PARAM_ARGS+=(--record-links)
[[ ${#SETS[@]} -gt 0 ]] && PARAM_ARGS+=("${SETS[@]}")
[[ -n "$EXTERNAL" ]] && PARAM_ARGS+=(--external "$EXTERNAL")
[[ -n "$NO_FANOUT" ]] && PARAM_ARGS+=(--no-fanout)
PLAN="$("$PY" -m tcopc_ros.ros.params "${PARAM_ARGS[@]}")" || exit 2
OUT="$(cd "$OUT" && pwd)"

if [[ -z "${FASTDDS_DEFAULT_PROFILES_FILE:-}${FASTRTPS_DEFAULT_PROFILES_FILE:-}" && "${TCOPC_FASTDDS_PROFILE:-1}" != 0 ]]; then
  # the reception threads' priority follows --rt-priority (runner.rx_priority_for)
  PROFILE="$("$PY" -c 'import sys; from tcopc_ros.ros.runner import TRANSPORT_PROFILES as t, fastdds_profile as f; print(f(t[sys.argv[1]], int(sys.argv[2])) or "")' "$TRANSPORT" "$RT")"
  # Fast DDS 2.x (Jazzy) reads FASTRTPS_..., Fast DDS 3.x FASTDDS_...
  [[ -n "$PROFILE" ]] && export FASTRTPS_DEFAULT_PROFILES_FILE="$PROFILE" FASTDDS_DEFAULT_PROFILES_FILE="$PROFILE"
fi

resolve() {  # resolve EXE -> command words (ros2 run, or <prefix>/lib/tcopc_ros/EXE)
  local exe="$1" prefix
  if command -v ros2 >/dev/null 2>&1; then
    echo "ros2 run tcopc_ros $exe"; return 0
  fi
  local IFS=:
  for prefix in $AMENT_PREFIX_PATH; do
    if [[ -x "$prefix/lib/tcopc_ros/$exe" ]]; then echo "$prefix/lib/tcopc_ros/$exe"; return 0; fi
  done
  return 1
}

declare -a ORDER=() EXES=() PARAMS=() ALL=()
STEPS_DURATION=""
inlist() { [[ ",$2," == *",$1,"* ]]; }
while read -r exe node file; do
  if [[ "$exe" == duration ]]; then STEPS_DURATION="$node"; continue; fi
  ALL+=("$node")
  # --external: a node we do not start; --only: start just these here
  inlist "$node" "$EXTERNAL" && continue
  [[ -n "$ONLY" ]] && ! inlist "$node" "$ONLY" && continue
  ORDER+=("$node"); EXES+=("$exe"); PARAMS+=("$file")
done <<< "$PLAN"
for name in ${ONLY//,/ } ${EXTERNAL//,/ }; do
  inlist "$name" "$(IFS=,; echo "${ALL[*]}")" ||
    die "--only/--external" "process names of this run: $(IFS=,; echo "${ALL[*]}")" "'$name'"
done
HUB_HERE=""; inlist hub "$(IFS=,; echo "${ORDER[*]}")" && HUB_HERE=1

# --hosts netns: one network namespace per process (and one for this script's graph check)
declare -A HOSTNS=()
TOKEN=""
NETNS_RUN=()
if [[ "$HOSTS" == netns ]]; then
  "$PY" -m tcopc_ros.ros.hosts clean-stale || true
  HOSTS_OUT="$("$PY" -m tcopc_ros.ros.hosts create --roles "$(IFS=,; echo "${ORDER[*]}"),runner")" || exit 2
  while read -r role ns _addr; do
    if [[ "$role" == token ]]; then TOKEN="$ns"; else HOSTNS[$role]="$ns"; fi
  done <<< "$HOSTS_OUT"
  export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
  if [[ "${TCOPC_FASTDDS_PROFILE:-1}" != 0 ]]; then
    PROFILE="$("$PY" -c 'import sys; from tcopc_ros.ros.runner import fastdds_profile as f; print(f("fastdds_udp.xml", int(sys.argv[1])) or "")' "$RT")"
    [[ -n "$PROFILE" ]] && export FASTRTPS_DEFAULT_PROFILES_FILE="$PROFILE" FASTDDS_DEFAULT_PROFILES_FILE="$PROFILE"
  fi
  NETNS_RUN=(ip netns exec "${HOSTNS[runner]}")
fi
destroy_hosts() { [[ -n "$TOKEN" ]] && "$PY" -m tcopc_ros.ros.hosts destroy --token "$TOKEN"; TOKEN=""; }

# start order: recorder, relay, remote nodes, hub
declare -A PID=() CODE=() HOW=()
START_IDX=()
for i in "${!ORDER[@]}"; do [[ "${ORDER[$i]}" == recorder ]] && START_IDX+=("$i"); done
for i in "${!ORDER[@]}"; do [[ "${ORDER[$i]}" == delay_relay ]] && START_IDX+=("$i"); done
for i in "${!ORDER[@]}"; do [[ "${EXES[$i]}" == remote_node ]] && START_IDX+=("$i"); done
for i in "${!ORDER[@]}"; do [[ "${ORDER[$i]}" == hub ]] && START_IDX+=("$i"); done

INTERRUPTED=""
stop_one() {  # stop_one NODE: SIGINT, then SIGTERM, then SIGKILL after STOP_TIMEOUT each
  local node="$1" pid="${PID[$1]:-}" sig t
  [[ -z "$pid" || -n "${CODE[$node]:-}" ]] && return 0
  if ! kill -0 "$pid" 2>/dev/null; then
    wait "$pid"; CODE[$node]=$?; HOW[$node]=exited; return 0
  fi
  for sig in INT TERM KILL; do
    kill -s "$sig" "$pid" 2>/dev/null || true
    for ((t = 0; t < STOP_TIMEOUT * 20; t++)); do
      kill -0 "$pid" 2>/dev/null || break
      sleep 0.05
    done
    if ! kill -0 "$pid" 2>/dev/null; then
      wait "$pid"; CODE[$node]=$?; HOW[$node]="SIG$sig"; return 0
    fi
  done
  wait "$pid"; CODE[$node]=$?; HOW[$node]=SIGKILL
}
stop_all() {
  local n
  stop_one hub
  for i in "${!ORDER[@]}"; do [[ "${EXES[$i]}" == remote_node ]] && stop_one "${ORDER[$i]}"; done
  stop_one delay_relay
  stop_one recorder
}
on_signal() { INTERRUPTED=1; }
trap on_signal INT TERM
trap 'stop_all; destroy_hosts' EXIT

for i in "${START_IDX[@]}"; do
  node="${ORDER[$i]}" exe="${EXES[$i]}"
  if ! cmd="$(resolve "$exe")"; then
    echo "run_network.sh: error: $exe: expected an executable at <prefix>/lib/tcopc_ros/$exe for a prefix on AMENT_PREFIX_PATH ($AMENT_PREFIX_PATH) or ros2 on PATH, found none" >&2
    exit 2
  fi
  penv=()
  # same rule as runner.rt_priority_for: hub RT+2, relay RT+1, remote nodes RT, recorder RT-1
  if [[ "$RT" != 0 ]]; then
    prio=$RT
    [[ "$node" == hub ]] && prio=$(( RT + 2 ))
    [[ "$node" == delay_relay ]] && prio=$(( RT + 1 ))
    [[ "$node" == recorder ]] && prio=$(( RT - 1 ))
    (( prio > 99 )) && prio=99
    (( prio < 1 )) && prio=1
    penv=(env "TCOPC_RT_PRIORITY=$prio")
  fi
  [[ -n "${HOSTNS[$node]:-}" ]] && penv=(ip netns exec "${HOSTNS[$node]}" "${penv[@]}")
  # shellcheck disable=SC2086
  "${penv[@]}" $cmd --ros-args -r "__ns:=$NS" -r "__node:=$node" --params-file "${PARAMS[$i]}" \
    > "$OUT/logs/$node.log" 2>&1 < /dev/null &
  PID[$node]=$!
done

REASON=""
HUB_FINISHED=""
NODES_CSV="$(IFS=,; echo "${ALL[*]}")"
UNTIL=()
LIMIT=$(( ${STEPS_DURATION%.*} + 30 + ${CONNECT_TIMEOUT%.*} ))   # s: until the hub is done
[[ -z "$HUB_HERE" ]] && UNTIL=(--until-done "$LIMIT")
"${NETNS_RUN[@]}" "$PY" -m tcopc_ros.ros.graph --namespace "$NS" --nodes "$NODES_CSV" \
  --timeout "$CONNECT_TIMEOUT" "${UNTIL[@]}" > "$OUT/logs/graph.log" 2>&1 &
GPID=$!
while kill -0 "$GPID" 2>/dev/null && ! grep -q "graph: connected" "$OUT/logs/graph.log"; do
  [[ -n "$INTERRUPTED" ]] && { kill -INT "$GPID" 2>/dev/null; REASON=interrupted; break; }
  # the hub runs only after its own endpoint check: a hub that already ended with status 0 had
  # a connected network (a short run on a loaded machine can end before the graph check's node
  # has discovered everyone)
  if [[ -n "$HUB_HERE" ]] && ! kill -0 "${PID[hub]}" 2>/dev/null; then
    wait "${PID[hub]}"; CODE[hub]=$?; HOW[hub]=exited
    [[ "${CODE[hub]}" == 0 ]] && { HUB_FINISHED=1; kill -INT "$GPID" 2>/dev/null; break; }
  fi
  for node in "${ORDER[@]}"; do
    if ! kill -0 "${PID[$node]}" 2>/dev/null; then REASON="$node exited during start-up"; fi
  done
  [[ -n "$REASON" ]] && { kill -INT "$GPID" 2>/dev/null; break; }
  sleep 0.1
done
GRC=0
[[ -n "$HUB_FINISHED" ]] || grep -q "graph: connected" "$OUT/logs/graph.log" || { wait "$GPID"; GRC=$?; }
if [[ -z "$REASON" && $GRC -ne 0 ]]; then REASON="network did not connect: $(tail -n 1 "$OUT/logs/graph.log")"; fi

if [[ -z "$REASON" ]]; then
  echo "run_network.sh: network connected (${#ORDER[@]} processes, domain $ROS_DOMAIN_ID); running $SCENARIO for ${STEPS_DURATION} s"
  START=$SECONDS
  LAST=-1
  # until the hub is done: here, its process ends; elsewhere, the graph check reports it
  while if [[ -n "$HUB_HERE" ]]; then kill -0 "${PID[hub]}" 2>/dev/null; else kill -0 "$GPID" 2>/dev/null; fi; do
    [[ -n "$INTERRUPTED" ]] && { REASON=interrupted; break; }
    (( SECONDS - START > LIMIT )) && { REASON="hub did not finish in time"; break; }
    for node in "${ORDER[@]}"; do
      [[ "$node" == hub ]] && continue
      if ! kill -0 "${PID[$node]}" 2>/dev/null; then REASON="$node exited early"; break 2; fi
    done
    if [[ -z "$QUIET" && $(( SECONDS - START )) -ne $LAST && $(( (SECONDS - START) % 2 )) -eq 0 ]]; then
      LAST=$(( SECONDS - START ))
      echo "  running: ${LAST} s / ${STEPS_DURATION} s"
    fi
    sleep 0.2
  done
else
  echo "run_network.sh: $REASON" >&2
fi

stop_all
kill -INT "$GPID" 2>/dev/null; wait "$GPID" 2>/dev/null
trap 'destroy_hosts' EXIT
CODES=""
for node in "${ORDER[@]}"; do CODES+="${node}=${CODE[$node]:-1}:${HOW[$node]:-unknown},"; done
REPORT=(--out "$OUT" --codes "$CODES" --domain-id "$ROS_DOMAIN_ID" --namespace "$NS" --runner run_network.sh
        --started "$(IFS=,; echo "${ORDER[*]}")" --external "$EXTERNAL" --transport "$TRANSPORT")
[[ -n "$TOKEN" ]] && REPORT+=(--hosts-token "$TOKEN")
[[ -n "$REASON" && "$REASON" != interrupted ]] && REPORT+=(--reason "$REASON")
[[ -n "$INTERRUPTED" || "$REASON" == interrupted ]] && REPORT+=(--interrupted)
"$PY" -m tcopc_ros.ros.runner report "${REPORT[@]}"
RC=$?
destroy_hosts
trap - EXIT
exit $RC

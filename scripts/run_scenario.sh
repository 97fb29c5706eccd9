#!/usr/bin/env bash
# Run a scenario over ROS 2: the simulator and one OS process per agent, recorded to a bag.
#
#   scripts/run_scenario.sh [SCENARIO] [--bag DIR] [--mode realtime|lockstep] [--timeout S] [--params FILE]
#                           [--domain-id N] [--agents-per-process K] [--secure KEYSTORE]
#                           [--allow-operator NODE]... [--raw-operator] [--no-preload] [--foxglove [PORT]]
#                           [--namespace NS]
#
# SCENARIO     scenario YAML file, or a name: ward is config/scenarios/ward.yaml (or an installed
#              share/furniture_sim/config/scenarios/ward.yaml); default: ward, else three_beds
# --bag DIR    new rosbag2/MCAP directory (default: out/runs/<scenario>_<date>-<time>); the PNG of
#              the trajectories is written beside it as DIR.png, the logs into DIR.logs/
# --mode       realtime (default; 1/dt Hz of wall time) or lockstep (deterministic)
# --timeout S  wall seconds after the start at which the run is ended (default 300; 0: none)
# --params F   control-law parameter YAML for the simulator and every agent (default: config/params.yaml)
# --domain-id N  use this ROS_DOMAIN_ID (0..232; e.g. to watch with RViz or Foxglove) instead of a fresh one
# --agents-per-process K  run the agents in containers of K (agent_container: K nodes on one executor,
#              each deciding from its own subscriptions); default 1: one agent_node process per agent
# --secure KEYSTORE  run with DDS security (SROS2) enforced, the simulator in enclave /furniture/sim and
#              agent NAME in /furniture/NAME (scripts/make_keystore.py makes such a keystore); checked
#              first: where the middleware cannot do it (the PyPI wheels: docs/security.md), exit 2 with
#              one line saying why, before anything is written
# --allow-operator NODE  a fully qualified node (e.g. /teleop_twist_keyboard) that may steer the beds
#              (repeatable). Shared control (default): it publishes on /<name>/operator/cmd_vel, the bed's
#              agent aims where that twist leads and the law still avoids every neighbour and keeps the
#              margins (the agents' operators parameter). Reported as an operator (INFO), not as a
#              foreign publisher
# --raw-operator  the operators drive the beds directly on /<name>/cmd_vel instead: their commands
#              replace the agent's while they come and do not pass through the law (the simulator's
#              allow_teleop; no avoidance: for tests of the simulator, not for wards with people)
# --no-preload start every agent process the ordinary way (python -m ...agent_node) instead of forking
#              it from a preloaded server (furniture_dsm.ros.preload: the same processes, each up in
#              0.15 s of CPU instead of 1.5 s; docs/scale.md "Start-up")
# --foxglove [PORT]  serve the run live to Foxglove (foxglove_live, a bridge process that only subscribes:
#              every topic with its ROS 2 schema) on ws://127.0.0.1:PORT (default 8765; 0: any free port);
#              in Foxglove: Open connection -> Foxglove WebSocket. A port in use: exit 2 with one line
# --namespace NS  run the ward in namespace NS (e.g. /ward2): every process gets --ros-args -r __ns:=NS, so
#              every topic and node is under it (/ward2/bed1/cmd_vel, /ward2/ward/state, /ward2/furniture_sim,
#              /ward2/bed1/agent; docs/ros.md "Namespaces"); with --domain-id, two wards can share a domain
#              without seeing each other's bodies. The bag records the names of the default namespace
#
# Starts sim_node and one agent_node per controlled agent (or one agent_container per K agents) with
# ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID of its own (102..230, held by a lock file for the run, so concurrent runs never
# share one), waits until the simulator ends the run (every agent converged, max_steps, standstill or
# the timeout), stops every process (SIGTERM, then SIGKILL after 10 s; also on Ctrl-C or SIGTERM),
# prints a summary per agent read back from the bag and draws the trajectories.
#
# Exit status: 0 when the run ended (converged or not), 2 with one line for a bad argument or
# scenario, 1 when a process failed (an agent died before the end, or the simulator died: then
# every agent is stopped at once), 130/143 when interrupted.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd -P)"
repo="$(dirname "$here")"
if [ -f "$here/_env.sh" ]; then
    # shellcheck source=scripts/_env.sh
    source "$here/_env.sh"
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
PY="${PYTHON:-python}"
# The live view binds this machine only, as discovery stays on it (foxglove_live's host parameter).
FOXGLOVE_HOST=127.0.0.1

usage() { sed -n '2,/^# Starts/{/^# Starts/d; s/^# \{0,1\}//p}' "${BASH_SOURCE[0]}"; }
die() { echo "error: $*" >&2; exit 2; }

scenario="" bag="" mode="realtime" timeout_s="300" params="" domain="" per_process="1" keystore="" operators="" raw_operator=0
preload=1 foxglove_port="" namespace="/"
while [ $# -gt 0 ]; do
    case "$1" in
        -h|--help) usage; exit 0 ;;
        --bag) [ $# -ge 2 ] || die "--bag: missing DIR"; bag="$2"; shift 2 ;;
        --mode) [ $# -ge 2 ] || die "--mode: missing realtime|lockstep"; mode="$2"; shift 2 ;;
        --timeout) [ $# -ge 2 ] || die "--timeout: missing S"; timeout_s="$2"; shift 2 ;;
        --params) [ $# -ge 2 ] || die "--params: missing FILE"; params="$2"; shift 2 ;;
        --domain-id) [ $# -ge 2 ] || die "--domain-id: missing N"; domain="$2"; shift 2 ;;
        --agents-per-process) [ $# -ge 2 ] || die "--agents-per-process: missing K"; per_process="$2"; shift 2 ;;
        --secure) [ $# -ge 2 ] || die "--secure: missing KEYSTORE"; keystore="$2"; shift 2 ;;
        --allow-operator) [ $# -ge 2 ] || die "--allow-operator: missing NODE"
            [[ "$2" =~ ^(/[A-Za-z_][A-Za-z0-9_]*)+$ ]] \
                || die "--allow-operator: must be a fully qualified node name such as /teleop, got '$2'"
            operators="${operators:+$operators,}$2"; shift 2 ;;
        --raw-operator) raw_operator=1; shift ;;
        --no-preload) preload=0; shift ;;
        --namespace) [ $# -ge 2 ] || die "--namespace: missing NS"; namespace="$2"; shift 2 ;;
        --foxglove) foxglove_port=8765  # the Foxglove app's default connection; PORT is optional
            if [ $# -ge 2 ] && [[ "$2" =~ ^[0-9]+$ ]]; then foxglove_port="$2"; shift 2; else shift; fi ;;
        --*) die "$1: unknown option (see --help)" ;;
        *) [ -z "$scenario" ] || die "$1: only one SCENARIO"; scenario="$1"; shift ;;
    esac
done
[ "$raw_operator" = 1 ] && [ -z "$operators" ] && die "--raw-operator: needs --allow-operator NODE"
case "$mode" in realtime|lockstep) ;; *) die "--mode: must be realtime or lockstep, got '$mode'" ;; esac
[[ "$timeout_s" =~ ^[0-9]+([.][0-9]+)?$ ]] || die "--timeout: must be a number of seconds >= 0, got '$timeout_s'"
[[ "$per_process" =~ ^[0-9]+$ ]] && [ "$per_process" -ge 1 ] \
    || die "--agents-per-process: must be an integer >= 1, got '$per_process'"
[ -z "$keystore" ] || [ "$per_process" = 1 ] \
    || die "--secure with --agents-per-process $per_process: a container is one DDS participant with one enclave, not one per agent; use one process per agent"
if [ -n "$foxglove_port" ]; then
    [ "$foxglove_port" -le 65535 ] || die "--foxglove: must be a TCP port in 0..65535, got '$foxglove_port'"
fi
if [ -n "$domain" ]; then
    [[ "$domain" =~ ^[0-9]+$ ]] && [ "$domain" -le 232 ] || die "--domain-id: must be an integer in 0..232, got '$domain'"
fi
if [ -z "$scenario" ]; then
    scenario="$repo/config/scenarios/ward.yaml"
    [ -f "$scenario" ] || scenario="$repo/config/scenarios/three_beds.yaml"
fi
[ -n "$params" ] && { [ -f "$params" ] || die "--params: $params: no such file"; params="$(cd "$(dirname "$params")" && pwd -P)/$(basename "$params")"; }
if [ -z "$bag" ]; then
    stem="$(basename "${scenario%.*}")"
    bag="$repo/out/runs/${stem}_$(date +%Y%m%d-%H%M%S)"
fi
bag="${bag%/}"
[ ! -e "$bag" ] || [ -z "$(ls -A "$bag" 2>/dev/null)" ] || die "--bag: $bag: exists and is not empty"
logs="$bag.logs"

# Validate the scenario and plan the agents (exit 2 with its one-line error, leaving nothing behind).
plan_file="$(mktemp "${TMPDIR:-/tmp}/furniture_plan.XXXXXX")"
plan_args=(plan "$scenario" --params-out "$plan_file" --mode "$mode" --namespace "$namespace")
[ -n "$params" ] && plan_args+=(--params "$params")
names_text="$("$PY" -m furniture_sim.run_support "${plan_args[@]}")" || { rc=$?; rm -f "$plan_file"; exit "$rc"; }
mapfile -t names <<<"$names_text"
if [ -n "$foxglove_port" ]; then  # a port in use: one line and exit 2 before anything is written
    "$PY" -m furniture_sim.run_support port "$FOXGLOVE_HOST" "$foxglove_port" || { rc=$?; rm -f "$plan_file"; exit "$rc"; }
fi
sim_enclave=() agent_enclave=()
if [ -n "$keystore" ]; then
    # DDS security: checked by creating a node with it enforced (one line and exit 2 if it cannot run)
    "$PY" -m furniture_sim.run_support secure "$keystore" "${names[@]}" || { rc=$?; rm -f "$plan_file"; exit "$rc"; }
    export ROS_SECURITY_KEYSTORE="$(cd "$keystore" && pwd -P)" ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce
    sim_enclave=(--enclave /furniture/sim)
fi
mkdir -p "$(dirname "$bag")" "$logs"
mv "$plan_file" "$logs/agents.yaml"

# A domain of our own: the first free lock in 102..230, starting from our pid. The lock lives as
# long as this shell (and the children that inherit the descriptor).
lockdir="${TMPDIR:-/tmp}/furniture_dsm_domains"
mkdir -p "$lockdir"
ROS_DOMAIN_ID="$domain"
for ((i = 0; i < 129 && ${#domain} == 0; i++)); do
    id=$(( 102 + ($$ + i) % 129 ))
    exec {domain_lock}>"$lockdir/$id.lock"
    if flock -n "$domain_lock"; then ROS_DOMAIN_ID="$id"; break; fi
    exec {domain_lock}>&-
done
[ -n "$ROS_DOMAIN_ID" ] || { echo "error: no free ROS_DOMAIN_ID in 102..230" >&2; exit 1; }
export ROS_DOMAIN_ID

pids=()
preload_pid="" sockdir="" bridge_pid=""
stopping=0
stop_preloader() {
    # after the agents: a server stopped first would stop its agents before they command zero
    [ -n "$preload_pid" ] || return 0
    kill -TERM "$preload_pid" 2>/dev/null || true
    wait "$preload_pid" 2>/dev/null || true
    preload_pid=""
    [ -z "$sockdir" ] || rm -rf "$sockdir"
}
stop_all() {
    # SIGTERM every child (the live view's bridge too), wait up to 10 s, then SIGKILL what is left.
    local pid t
    local all=("${pids[@]}")
    [ -z "$bridge_pid" ] || all+=("$bridge_pid")
    for pid in "${all[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
    for ((t = 0; t < 100; t++)); do
        local alive=0
        for pid in "${all[@]}"; do kill -0 "$pid" 2>/dev/null && alive=1; done
        [ "$alive" = 0 ] && break
        sleep 0.1
    done
    bridge_pid=""
    for pid in "${all[@]}"; do
        if kill -0 "$pid" 2>/dev/null; then
            local who="process $pid"
            [ "$pid" = "${sim_pid:-}" ] && who="sim_node (pid $pid)"
            [ -n "${agent_of[$pid]:-}" ] && who="agent ${agent_of[$pid]} (pid $pid)"
            echo "run_scenario: $who did not stop within 10 s of SIGTERM: SIGKILL (its log: $logs)" >&2
            kill -KILL "$pid" 2>/dev/null || true
        fi
    done
    stop_preloader
    wait 2>/dev/null || true
}
on_exit() { trap - EXIT INT TERM; stop_all; }
on_signal() {
    local code="$1"
    trap - INT TERM
    [ "$stopping" = 1 ] && exit "$code"
    stopping=1
    echo "run_scenario: interrupted, stopping every process" >&2
    stop_all
    pids=()
    summarise || true
    exit "$code"
}
trap on_exit EXIT
trap 'on_signal 130' INT
trap 'on_signal 143' TERM

summarise() {
    [ -f "$bag/metadata.yaml" ] || return 0
    "$PY" -m furniture_sim.run_support summary "$bag" --png "$bag.png" --stats "$logs/stats.json"
}

# Every process of the ward in its namespace (nothing pushed in the default one: the graph of before)
ns_args=()
[ "$namespace" = / ] || ns_args=(-r "__ns:=$namespace")
echo "run_scenario: $(basename "$scenario"), ${#names[@]} agents (${names[*]}), $mode," \
     "$per_process per process, ROS_DOMAIN_ID=$ROS_DOMAIN_ID${ns_args[*]:+, namespace $namespace}, bag $bag" >&2
if [ -n "$foxglove_port" ]; then
    # The live view first, so that it sees the run from its start: a process of its own that only
    # subscribes (never holding the simulator up), niced so that on a busy machine the run comes first.
    nice -n 10 "$PY" -m furniture_sim.node.foxglove_bridge --ros-args -p "host:=$FOXGLOVE_HOST" \
        -p "port:=$foxglove_port" "${ns_args[@]}" >"$logs/foxglove.log" 2>&1 &
    bridge_pid=$!
    url=""
    for ((t = 0; t < 300; t++)); do
        url="$(grep -o -m 1 "serving ws://[^ ]*" "$logs/foxglove.log" 2>/dev/null | cut -d' ' -f2)" || true
        [ -n "$url" ] && break
        kill -0 "$bridge_pid" 2>/dev/null || break
        sleep 0.1
    done
    if [ -z "$url" ]; then  # e.g. the port was taken since it was checked: its one line, exit 2
        grep -m 1 "^error:" "$logs/foxglove.log" >&2 \
            || echo "error: --foxglove: the live view did not start (log: $logs/foxglove.log)" >&2
        exit 2
    fi
    echo "run_scenario: live view on $url (open in Foxglove: Open connection -> Foxglove WebSocket -> $url;" \
         "layout: Layouts > Import from file config/furniture.foxglove.json)" >&2
fi
sim_args=(--ros-args -p "scenario:=$scenario" -p "mode:=$mode" -p "bag:=$bag" -p "timeout_s:=$timeout_s"
          -p "stats_file:=$logs/stats.json" -p "trajectory_file:=$logs/trajectory.npz")
[ -n "$params" ] && sim_args+=(-p "params_file:=$params")
agent_operator_args=()
if [ -n "$operators" ] && [ "$raw_operator" = 1 ]; then
    sim_args+=(-p "allow_teleop:=$operators")
elif [ -n "$operators" ]; then
    agent_operator_args=(-p "operators:=$operators")
fi
sim_args+=("${sim_enclave[@]}" "${ns_args[@]}")
"$PY" -m furniture_sim.node.sim_node "${sim_args[@]}" > >(tee "$logs/sim.log" >&2) 2>&1 &
sim_pid=$!
pids+=("$sim_pid")
# The agent processes are forked by a preloaded server (each still a process of its own, with its
# own node; furniture_dsm.ros.spawn stands in for it here): 30 agents come up in seconds, not in the
# half minute 30 Python processes loading numba and the compiled law take on 2 cores.
launch=("$PY" -m)
if [ "$preload" = 1 ]; then
    sockdir="$(mktemp -d "${TMPDIR:-/tmp}/fdsm-XXXXXX")"
    "$PY" -m furniture_dsm.ros.preload "$sockdir/preload.sock" 2>"$logs/preload.log" &
    preload_pid=$!
    for ((t = 0; t < 600; t++)); do
        [ -S "$sockdir/preload.sock" ] && break
        kill -0 "$preload_pid" 2>/dev/null || break
        sleep 0.1
    done
    if [ -S "$sockdir/preload.sock" ]; then
        export FURNITURE_PRELOAD_SOCKET="$sockdir/preload.sock"
        launch=("$PY" -m furniture_dsm.ros.spawn)
    else
        echo "run_scenario: the preload server did not start (see $logs/preload.log): agents start the ordinary way" >&2
        stop_preloader
    fi
fi
# The agents start once the simulator's node is up: on 2 cores, 30 agents starting beside it would
# leave it a fifteenth of the CPU for its own start (the run cannot start before it anyway).
for ((t = 0; t < 600; t++)); do
    grep -q "; waiting for " "$logs/sim.log" 2>/dev/null && break
    kill -0 "$sim_pid" 2>/dev/null || break
    sleep 0.1
done
declare -A agent_of=() log_of=()
agent_logs=()
for ((i = 0; i < ${#names[@]}; i += per_process)); do
    group=("${names[@]:i:per_process}")
    if [ "$per_process" = 1 ]; then
        agent_enclave=()
        [ -n "$keystore" ] && agent_enclave=(--enclave "/furniture/${group[0]}")
        log="$logs/${group[0]}.log"
        "${launch[@]}" furniture_dsm.ros.agent_node --ros-args -p "name:=${group[0]}" --params-file "$logs/agents.yaml" \
            "${agent_operator_args[@]}" "${agent_enclave[@]}" "${ns_args[@]}" >"$log" 2>&1 &
    else  # one container for the group: its log is named after its first and last agent
        log="$logs/${group[0]}..${group[-1]}.log"
        "${launch[@]}" furniture_dsm.ros.agent_container "${group[@]}" --ros-args --params-file "$logs/agents.yaml" \
            "${agent_operator_args[@]}" "${ns_args[@]}" >"$log" 2>&1 &
    fi
    pids+=("$!")
    agent_of[$!]="${group[*]}"
    log_of[$!]="$log"
    agent_logs+=("$log")
done

# Wait for the simulator to end the run. An agent process that dies before the run started stops
# everything at once (status 1). One that dies during the run (a crash, kill -9) is
# reported at once: the simulator holds its body still (cmd_timeout_s), the others avoid it, and
# the run goes on (a restarted agent rejoins), but it ends with status 1. A simulator that dies
# (any status but 0) ends the run: every agent is stopped (each commands zero on SIGTERM, and on
# its own after odom_timeout_s without odometry) and the status is 1 (2 for a bad parameter).
status=0
failed=0
waiting=("${pids[@]}")
while :; do
    done_pid="" code=0
    wait -n -p done_pid "${waiting[@]}" || code=$?
    [ -n "$done_pid" ] || continue  # woken by a signal whose trap returned
    if [ "$done_pid" = "$sim_pid" ]; then status=$code; break; fi
    if ! grep -q "run starts" "$logs/sim.log" 2>/dev/null; then
        # before the start the run cannot go on without it: the simulator would wait for it until
        # its start-up timeout and end with nothing to show
        echo "run_scenario: agent ${agent_of[$done_pid]} (pid $done_pid) exited with status $code before the" \
             "run started: stopping (log: ${log_of[$done_pid]})" >&2
        stop_all
        pids=()
        exit 1
    fi
    echo "run_scenario: agent ${agent_of[$done_pid]} (pid $done_pid) exited with status $code before the" \
         "run ended; the simulator holds its body still (log: ${log_of[$done_pid]})" >&2
    failed=1
    rest=()
    for pid in "${waiting[@]}"; do [ "$pid" = "$done_pid" ] || rest+=("$pid"); done
    waiting=("${rest[@]}")
done
if [ "$status" -gt 128 ]; then
    echo "run_scenario: sim_node was killed by signal $((status - 128)): stopping every agent" >&2
fi
stop_all
pids=()
for log in "${agent_logs[@]}"; do
    if grep -q -E "^error:|Traceback" "$log"; then
        echo "run_scenario: agent $(basename "${log%.log}") failed, see $log:" >&2
        grep -m 3 -E "^error:|Error" "$log" >&2 || true
        failed=1
    fi
done
if [ "$status" != 0 ]; then
    echo "run_scenario: sim_node exited with status $status (log: $logs/sim.log)" >&2
    [ "$status" = 2 ] && exit 2
    summarise || true
    exit 1
fi
summarise
[ "$failed" = 0 ] || exit 1
exit 0

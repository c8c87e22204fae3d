# Node supervision for graph.sh and worker.sh (sourced, not run): what ros2 launch does for
# required nodes and respawn, in bash (>= 5.1, for `wait -n -p`).
#
# Every node runs in its own session (setsid: a Ctrl-C on the terminal reaches the script
# only, which passes one SIGINT on; a second one would make a node exit at once), and is
# signalled by its process group, never by name. A node has a role:
#   end     the learner: when it exits 0 the run is over and the others are stopped;
#   once    the bag player, the discriminator and policy trainer nodes: exiting 0 means done;
#   worker  a simulator or policy node: it never ends on its own; respawned with
#           LIAYN_RESPAWN=1.
# Any other exit (non-zero, or killed by a signal) of any node is a failure: every other
# node gets SIGINT, and SIGKILL if it is still there LIAYN_KILL_AFTER seconds later
# (default 3), and the script exits with the failed node's status, naming it. So a required
# node's death ends everything within ~3.5 s. On the learner's clean end, or a Ctrl-C /
# SIGTERM / SIGHUP to the script, the others get SIGINT and LIAYN_STOP_TIMEOUT seconds
# (default 10) to finish what they write before SIGKILL; a Ctrl-C while they stop (a
# second one) sends SIGKILL at once. A node that exits non-zero or needs the SIGKILL during
# a stop is named too. If the script ends on an error of its own, its EXIT trap stops what
# is left the same way; only a SIGKILL of the script leaves the nodes behind (they are
# process groups of their own: kill -- -PID, with the pids printed at start).
#
# LIAYN_RESPAWN=1 restarts a worker node that ended (any status) with the same arguments,
# after LIAYN_RESPAWN_DELAY seconds (default 1), at most LIAYN_RESPAWN_MAX times per node
# (default -1: no limit, as ros2 launch's respawn_max_retries); its log goes on in the same
# file. Nodes of the other roles stay required.

if ((BASH_VERSINFO[0] < 5 || (BASH_VERSINFO[0] == 5 && BASH_VERSINFO[1] < 1))); then
    echo "$0 needs bash 5.1 or later (wait -n -p); this is bash $BASH_VERSION" >&2
    exit 2
fi
sv_liayn=${sv_liayn:-target/release/liayn}
sv_logs=${sv_logs:-.}
sv_respawn=${LIAYN_RESPAWN:-0}
sv_respawn_delay=${LIAYN_RESPAWN_DELAY:-1}
sv_respawn_max=${LIAYN_RESPAWN_MAX:--1}
sv_kill_after=${LIAYN_KILL_AFTER:-3}
sv_stop_timeout=${LIAYN_STOP_TIMEOUT:-10}
for _v in RESPAWN_DELAY:$sv_respawn_delay KILL_AFTER:$sv_kill_after STOP_TIMEOUT:$sv_stop_timeout; do
    [[ ${_v#*:} =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "LIAYN_${_v%%:*}=${_v#*:}: must be seconds, e.g. 3 or 0.5" >&2; exit 2; }
done
[[ $sv_respawn_max =~ ^-?[0-9]+$ ]] || { echo "LIAYN_RESPAWN_MAX=$sv_respawn_max: must be an integer (-1: no limit)" >&2; exit 2; }
[[ $sv_respawn == 0 || $sv_respawn == 1 ]] || { echo "LIAYN_RESPAWN=$sv_respawn: must be 0 or 1" >&2; exit 2; }
unset _v

declare -A sv_pid=() sv_role=() sv_cmd=() sv_label_of=() sv_restarts=() sv_due=()
sv_failed=()      # "label (how it ended)", in the order seen
sv_status=0       # the first failure's status
sv_signals=0      # INT / TERM / HUP received
sv_timer=""       # a `sleep` job that wakes the loop for a pending respawn

sv_us() { local t=${EPOCHREALTIME//[.,]/}; echo "$t"; }
sv_seconds_us() { awk -v s="$1" 'BEGIN { printf "%d", s * 1000000 }'; }

# How a status reads: "exit status 1", "killed by SIGKILL (status 137)".
sv_describe() {
    local s=$1
    if ((s > 128 && s < 128 + 65)); then
        echo "killed by SIG$(kill -l $((s - 128)) 2>/dev/null || echo $((s - 128))) (status $s)"
    else
        echo "exit status $s"
    fi
}

# Alive and not yet a zombie (a dead child stays in /proc until it is waited for).
sv_alive() {
    local st
    { st=$(<"/proc/$1/stat"); } 2>/dev/null || return 1
    st=${st##*) }
    [[ ${st%% *} != Z ]]
}

sv_spawn() {  # sv_spawn LABEL APPEND ARGS...
    local label=$1 append=$2
    shift 2
    if [[ $append == 1 ]]; then
        setsid "$sv_liayn" "$@" >>"$sv_logs/$label.log" 2>&1 &
    else
        setsid "$sv_liayn" "$@" >"$sv_logs/$label.log" 2>&1 &
    fi
    sv_pid[$label]=$!
    sv_label_of[$!]=$label
}

sv_start() {  # sv_start LABEL ROLE ARGS...: starts `liayn ARGS...`, output in LABEL.log
    local label=$1 role=$2
    shift 2
    sv_role[$label]=$role
    sv_cmd[$label]=$(printf '%q ' "$@")
    sv_restarts[$label]=0
    sv_spawn "$label" 0 "$@"
    echo "started $label (pid ${sv_pid[$label]}): liayn $*"
}

sv_forget() {  # sv_forget LABEL: it was waited for
    unset "sv_label_of[${sv_pid[$1]}]"
    unset "sv_pid[$1]"
}

sv_fail() {  # sv_fail LABEL STATUS
    sv_failed+=("$1 ($(sv_describe "$2"))")
    ((sv_status != 0)) || sv_status=$2
}

sv_signal() {  # sv_signal SIG: to every node's process group (the pid alone if that fails)
    local pid
    for pid in "${sv_pid[@]}"; do
        kill "-$1" -- "-$pid" 2>/dev/null || kill "-$1" "$pid" 2>/dev/null
    done
}

# Waits for one pid; a trapped signal interrupts `wait`, so wait again while it is ours.
sv_wait_pid() {
    local s
    while :; do
        { wait "$1"; } 2>/dev/null  # not bash's "Killed" line: the caller names the node
        s=$?
        ((s > 128)) && kill -0 "$1" 2>/dev/null && continue
        return "$s"
    done
}

# SIGINT to every node left, SIGKILL to those still there after SECONDS (or at a second
# Ctrl-C), then their statuses.
sv_stop() {  # sv_stop SECONDS
    local label pid s left t0 bound why signals_before=$sv_signals
    if [[ -n $sv_timer ]]; then kill "$sv_timer" 2>/dev/null; wait "$sv_timer" 2>/dev/null; sv_timer=""; fi
    sv_due=()
    ((${#sv_pid[@]} > 0)) || return 0
    echo "stopping every node (SIGINT; SIGKILL after $1 s)"
    sv_signal INT
    t0=$(sv_us)
    bound=$(sv_seconds_us "$1")
    while :; do
        left=0
        for pid in "${sv_pid[@]}"; do sv_alive "$pid" && { left=1; break; }; done
        ((left == 1 && $(sv_us) - t0 < bound && sv_signals == signals_before)) || break
        sleep 0.05
    done
    why="$1 s after SIGINT"
    ((sv_signals == signals_before)) || why="at a second signal"
    for label in "${!sv_pid[@]}"; do
        pid=${sv_pid[$label]}
        if sv_alive "$pid"; then
            echo "$label (pid $pid) still running $why: SIGKILL" >&2
            kill -KILL -- "-$pid" 2>/dev/null || kill -KILL "$pid" 2>/dev/null
        fi
    done
    for label in "${!sv_pid[@]}"; do
        sv_wait_pid "${sv_pid[$label]}"
        s=$?
        # A node stopped by the SIGINT exits 0.
        ((s == 0)) || sv_fail "$label" "$s"
        sv_forget "$label"
    done
}

# A signal within 1 s of the one before is the same stop, not a second one: `timeout`,
# for one, signals the script and then its process group, and the script got both (an
# escalation to SIGKILL 0 s into the stop killed a learner before its last checkpoint).
sv_last_signal_us=0
sv_on_signal() {
    local now
    now=$(sv_us)
    if ((sv_signals == 0 || now - sv_last_signal_us >= 1000000)); then
        sv_signals=$((sv_signals + 1))
        sv_last_signal_us=$now
    fi
}
sv_on_exit() {  # the script ends with nodes still running: an error of its own
    ((${#sv_pid[@]} == 0)) || sv_stop "$sv_kill_after"
    [[ -z $sv_timer ]] || kill "$sv_timer" 2>/dev/null
}
trap sv_on_signal INT TERM HUP
trap sv_on_exit EXIT

sv_respawn_due() {
    local label now
    now=$(sv_us)
    for label in "${!sv_due[@]}"; do
        ((sv_due[$label] <= now)) || continue
        unset "sv_due[$label]"
        eval "set -- ${sv_cmd[$label]}"
        sv_restarts[$label]=$((sv_restarts[$label] + 1))
        echo "--- respawned by the launcher ($(date -Is)), restart ${sv_restarts[$label]} ---" >>"$sv_logs/$label.log"
        sv_spawn "$label" 1 "$@"
        echo "respawned $label (pid ${sv_pid[$label]}), restart ${sv_restarts[$label]}"
    done
}

sv_arm_timer() {  # a `sleep` until the earliest pending respawn
    local label first="" now
    [[ -z $sv_timer && ${#sv_due[@]} -gt 0 ]] || return 0
    for label in "${!sv_due[@]}"; do
        [[ -z $first || ${sv_due[$label]} -lt $first ]] && first=${sv_due[$label]}
    done
    now=$(sv_us)
    sleep "$(awk -v d=$((first - now)) 'BEGIN { printf "%.3f", (d > 0 ? d : 0) / 1000000 }')" &
    sv_timer=$!
}

# Supervises the nodes started with sv_start until the run ends; returns the script's exit
# status: 0 when every node ended well, the first failure's status otherwise.
sv_run() {
    local died s label role outcome="" wait_on
    while ((${#sv_pid[@]} > 0 || ${#sv_due[@]} > 0)); do
        if ((sv_signals > 0)); then
            echo "stop requested (Ctrl-C, SIGTERM or SIGHUP)"
            outcome=stop
            break
        fi
        sv_respawn_due
        sv_arm_timer
        wait_on=("${sv_pid[@]}")
        [[ -z $sv_timer ]] || wait_on+=("$sv_timer")
        died=""
        { wait -n -p died "${wait_on[@]}"; } 2>/dev/null
        s=$?
        [[ -n ${died:-} ]] || continue  # a signal: seen at the top
        if [[ $died == "$sv_timer" ]]; then
            sv_timer=""
            continue
        fi
        label=${sv_label_of[$died]}
        role=${sv_role[$label]}
        sv_forget "$label"
        if [[ $role == end && $s == 0 ]]; then
            echo "$label ended well: the run is over"
            outcome=end
            break
        elif [[ $role == once && $s == 0 ]]; then
            echo "$label ended well"
        elif [[ $role == worker && $sv_respawn == 1 ]] && ((sv_respawn_max < 0 || sv_restarts[$label] < sv_respawn_max)); then
            echo "$label ended ($(sv_describe "$s")): respawning it in $sv_respawn_delay s (LIAYN_RESPAWN=1)" >&2
            sv_due[$label]=$(($(sv_us) + $(sv_seconds_us "$sv_respawn_delay")))
        else
            echo "required node $label ended ($(sv_describe "$s")): stopping every node" >&2
            sv_fail "$label" "$s"
            # A node that ends 0 where it should not (a worker) still fails the run.
            ((sv_status != 0)) || sv_status=1
            outcome=fail
            break
        fi
    done
    case $outcome in
        fail) sv_stop "$sv_kill_after" ;;
        *) sv_stop "$sv_stop_timeout" ;;
    esac
    if ((${#sv_failed[@]} > 0)); then
        echo "nodes that did not end well: ${sv_failed[*]} (logs in $sv_logs)" >&2
    fi
    return "$sv_status"
}

# sv_run with the learner's evaluations, progress and summary shown as they come (the
# learner must have been started as `learner`), and a last line saying where the results
# are; the script's exit status, as sv_run's. robot.sh and graph.sh end with it.
sv_run_showing_learner() {  # RUN_DIR
    local run_dir=$1 tail_pid status
    echo "logs in $sv_logs; the learner's evaluations:"
    tail -n +1 -F -s 0.2 "$sv_logs/learner.log" 2>/dev/null --pid "${sv_pid[learner]}" |
        grep --line-buffered "eval return\|progress:\|summary:\|error" &
    tail_pid=$!
    sv_run
    status=$?
    # tail -F --pid ends within 0.2 s of the learner: let it print the learner's last lines
    # (its summary) before the pipe is cut.
    for _ in $(seq 10); do kill -0 "$tail_pid" 2>/dev/null || break; sleep 0.1; done
    kill "$tail_pid" 2>/dev/null
    if [[ $status -eq 0 ]]; then
        echo "every node ended well; results in $run_dir"
    fi
    return "$status"
}

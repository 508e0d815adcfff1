#!/usr/bin/env bash
# Several hosts on one machine: a supervisor, two cells of units (each its own plant and bus) and a
# Zenoh router, each in its own Linux network namespace, joined by veth links to the router's
# namespace only. The router's namespace does not forward IP, so a unit is reachable from the
# supervisor only through the router (checked). Then, across it:
#   status (liveliness + telemetry), push to a unit in each cell, router killed (units keep running
#   on their last set), router restarted (every unit seen again; samples, version and faults intact).
#
#   scripts/multi-host.sh [--python PY] [--period S]      (as root; CI runs as root)
#
# Prints one "multi-host: ok: ..." line per check and a summary; exits 0 only if every check holds.
# Addresses are those of this script's own namespaces (10.231.N.0/30), never of another host.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3} period=0.05
while (($#)); do
    case $1 in
        --python) PY=$2; shift 2 ;;
        --period) period=$2; shift 2 ;;
        *) echo "multi-host: error: unknown option '$1'" >&2; exit 2 ;;
    esac
done
[[ $(id -u) == 0 ]] || { echo "multi-host: error: needs root for ip netns (run with sudo)" >&2; exit 2; }
command -v ip >/dev/null || { echo "multi-host: error: ip not found: apt-get install iproute2" >&2; exit 2; }

tag=mh$$ work=$(mktemp -d) pids=()
RT=$tag-rt SUP=$tag-sup CELLS=(a b)
declare -A NODE=([a]=1 [b]=2) NET=([sup]=1 [a]=2 [b]=3)

cleanup() {
    for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
    wait 2>/dev/null || true
    for ns in "$RT" "$SUP" "${CELLS[@]/#/$tag-}"; do ip netns del "$ns" 2>/dev/null || true; done
    rm -rf "$work"
}
trap cleanup EXIT
fail() { echo "multi-host: FAIL: $*" >&2; exit 1; }
ok() { echo "multi-host: ok: $*"; }
in_ns() { local ns=$1; shift; ip netns exec "$ns" env PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" "$@"; }
bg_ns() { local ns=$1; shift; exec ip netns exec "$ns" env PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" "$@"; }
# bg_ns runs in a background subshell (``( bg_ns ... ) &``) and becomes the process, so $! is its pid

# -- topology: router namespace in the middle, one /30 link to each host ------------------------
ip netns add "$RT"
ip netns exec "$RT" ip link set lo up
ip netns exec "$RT" sysctl -qw net.ipv4.ip_forward=0
listen=() endpoints=()
for host in sup "${CELLS[@]}"; do
    ns=$tag-$host n=${NET[$host]}
    ip netns add "$ns"
    ip netns exec "$ns" ip link set lo up
    ip link add "$tag$n-r" netns "$RT" type veth peer name "$tag$n-h" netns "$ns"
    ip netns exec "$RT" ip addr add "10.231.$n.1/30" dev "$tag$n-r"
    ip netns exec "$RT" ip link set "$tag$n-r" up
    ip netns exec "$ns" ip addr add "10.231.$n.2/30" dev "$tag$n-h"
    ip netns exec "$ns" ip link set "$tag$n-h" up
    listen+=(--listen "tcp/10.231.$n.1:7447") endpoints+=("tcp/10.231.$n.1:7447")
    in_ns "$RT" "$PY" -m supervisor router --listen "tcp/10.231.$n.1:7447" --print-client-config \
        > "$work/$host.json5"
done

unreachable() {  # from the supervisor's namespace, a unit's address must not answer at all
    in_ns "$SUP" "$PY" - "$1" <<'EOF'
import socket, sys
s = socket.socket(); s.settimeout(1.0)
try:
    s.connect((sys.argv[1], 7447)); sys.exit(1)
except OSError as exc:
    print(exc.strerror or exc); sys.exit(0)
EOF
}
for host in "${CELLS[@]}"; do
    why=$(unreachable "10.231.${NET[$host]}.2") || fail "cell $host is reachable from the supervisor's namespace"
done
ok "no cell is reachable from the supervisor except through the router ($why)"

start_router() {
    ( bg_ns "$RT" "$PY" -m supervisor router "${listen[@]}" ) > "$work/router.out" 2>&1 &
    router=$!
    pids+=("$router")
    for _ in $(seq 200); do grep -q "router: listening" "$work/router.out" && return 0; sleep 0.05; done
    fail "router did not start: $(cat "$work/router.out")"
}
start_router
ok "router listening on ${endpoints[*]}"

# -- each cell: plant, unit and recorder on its own in-process bus, real time, Zenoh via the router
for host in "${CELLS[@]}"; do
    ( bg_ns "$tag-$host" "$PY" -m supervisor bench --inprocess -i virtual --period "$period" --steps 100000000 \
        --node "${NODE[$host]}" --zenoh-config "$work/$host.json5" ) > "$work/cell-$host.out" 2>&1 &
    pids+=("$!")
done

status() {  # the supervisor's view: {node: row} of live units, as JSON on one line
    in_ns "$SUP" "$PY" -m supervisor status --json --wait "${1:-1}" --zenoh-config "$work/sup.json5" 2>/dev/null || true
}
field() {  # field NODE KEY < status json
    "$PY" -c 'import json,sys; n,k=int(sys.argv[1]),sys.argv[2]; d=json.load(sys.stdin)
r=[u for u in d["units"] if u["node"]==n and u.get("alive")]
print(json.dumps(r[0].get(k)) if r else "none")' "$@"
}
all_fresh() {  # every cell's unit alive with fresh telemetry in the status JSON $1
    local host
    for host in "${CELLS[@]}"; do [[ $(field "${NODE[$host]}" status <<<"$1") == '"ok"' ]] || return 1; done
}
wait_all_alive() {  # seconds until every unit is alive with fresh telemetry, or fail after $1 s
    local t0 st
    t0=$(date +%s.%N)
    while :; do
        st=$(status 1)
        if [[ -n $st ]] && all_fresh "$st"; then
            echo "$st" > "$work/status.json"
            "$PY" -c "import time; print(f'{time.time() - $t0:.1f}')"; return 0
        fi
        "$PY" -c "import sys, time; sys.exit(0 if time.time() - $t0 < $1 else 1)" || return 1
    done
}
took=$(wait_all_alive 180) || fail "the supervisor does not see every unit: $(status 1); $(tail -n 3 "$work"/cell-*.out)"
ok "status: nodes ${NODE[*]} alive with fresh telemetry, seen through the router"

# -- push to one unit in each cell ---------------------------------------------------------------
for host in "${CELLS[@]}"; do
    n=${NODE[$host]}
    in_ns "$SUP" "$PY" -m supervisor design --node "$n" --r 0.2 --alpha 0.8 -o "$work/g$n.json" >/dev/null
    out=$(in_ns "$SUP" "$PY" -m supervisor push --node "$n" --zenoh-config "$work/sup.json5" "$work/g$n.json" 2>&1) \
        || fail "push to node $n: $out"
    ok "push to node $n: $out"
done
wait_all_alive 30 >/dev/null || fail "units not seen after the push"
declare -A VER SAMPLE
for host in "${CELLS[@]}"; do
    n=${NODE[$host]}
    VER[$n]=$(field "$n" version < "$work/status.json")
    want=$("$PY" -c 'import json,sys; print(json.load(open(sys.argv[1]))["version"])' "$work/g$n.json")
    [[ ${VER[$n]} == "$want" ]] || fail "node $n runs version ${VER[$n]}, pushed $want"
    SAMPLE[$n]=$(field "$n" sample < "$work/status.json")
done
ok "telemetry: each node runs the version pushed to it"

# -- the router dies: the cells keep running on their last set -----------------------------------
kill -9 "$router"; wait "$router" 2>/dev/null || true
t_kill=$(date +%s.%N)
sleep 2
for p in "${pids[@]:1}"; do kill -0 "$p" 2>/dev/null || fail "a cell died with the router: $(tail -n 3 "$work"/cell-*.out)"; done
down_err=$(in_ns "$SUP" "$PY" -m supervisor status --json --wait 0.5 --zenoh-config "$work/sup.json5" 2>&1 >/dev/null) \
    && fail "status still answers with the router down"
[[ $down_err == "error: zenoh: cannot open a session with "*"a client needs its router"* ]] \
    || fail "status with the router down: expected a one-line error naming the router, found: $down_err"
ok "router killed: the supervisor sees no unit, every cell process still runs"

start_router
took=$(wait_all_alive 60) || fail "units not seen again after the router restart: $(status 1)"
ok "router restarted: every unit seen again ${took} s later"
down=$("$PY" -c "import time; print(f'{time.time() - $t_kill:.1f}')")
for host in "${CELLS[@]}"; do
    n=${NODE[$host]}
    v=$(field "$n" version < "$work/status.json") s=$(field "$n" sample < "$work/status.json")
    f=$(field "$n" faults < "$work/status.json")
    [[ $v == "${VER[$n]}" ]] || fail "node $n lost its gain set: version $v, was ${VER[$n]}"
    "$PY" -c "import sys; sys.exit(0 if $s - ${SAMPLE[$n]} >= 0.5 * $down / $period else 1)" \
        || fail "node $n did not keep sampling while the router was down: sample ${SAMPLE[$n]} -> $s in $down s"
    [[ $f == "{}" || $f == "null" ]] || fail "node $n counted faults: $f"
    ok "node $n: version $v kept, sample ${SAMPLE[$n]} -> $s over ${down} s, no faults"
done
echo "multi-host: all checks passed (router ${endpoints[*]}; period $period s)"

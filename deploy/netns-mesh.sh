#!/usr/bin/env bash
# deploy/netns-mesh.sh — a three-host dtem mesh on one machine, in network namespaces.
#
# Usage: deploy/netns-mesh.sh up|down|status|link|exec [options] [args]
#
#   up              create the namespaces ROBOT, LAPTOP, SERVER and the links,
#                   then (unless --net-only) start:
#                     server: zenohd with the RocksDB storage (router_config/server.json5)
#                     robot:  two mapper nodes (laser_left, laser_right) and a
#                             replay feeder of a CARMEN log (lock-step)
#                     laptop: a mapper node (landmarks) and a dashboard subscriber
#                             (dtem dashboard --save RUN/dashboard.rrd)
#   down            stop what `up` started (by PID) and delete the namespaces
#   status          namespaces, addresses, processes, and the maps the server keeps
#   link NS up|down take the host NS's network link down or up (a partition)
#   exec NS CMD...  run CMD inside the namespace NS (e.g. `exec laptop dtem map ls
#                   --mesh lab --config router_config/dashboard.json5`)
#
# Network: the SERVER namespace holds a bridge (br0, 10.77.0.1/24); the ROBOT
# (eth0, 10.77.0.2) and LAPTOP (eth0, 10.77.0.3) namespaces are joined to it by
# veth pairs. These addresses exist only inside the namespaces: nothing is
# added to the machine's own network, and nothing is routed out of them.
# Inside each namespace, lo is up (127.0.0.1 is that namespace's own).
#
# Options (each also as an environment variable):
#   --prefix P      namespace name prefix (DTEM_NETNS_PREFIX, default none:
#                   namespaces robot, laptop, server); tests use a unique one
#   --run-dir DIR   logs, PIDs, generated files, RocksDB (DTEM_NETNS_RUN,
#                   default /tmp/dtem-netns-mesh-<prefix>)
#   --mesh NAME     mesh name (DTEM_MESH, default lab)
#   --zenohd-dir D  directory of zenohd and the plugins (DTEM_ZENOHD_DIR,
#                   default: the last line of tools/build-zenohd)
#   --log FILE      log the feeder replays (DTEM_REPLAY_LOG, default the shared
#                   freiburg-079 if present, else the packaged aces log)
#   --limit N       scans the feeder replays (DTEM_REPLAY_LIMIT, default 400)
#   --net-only      `up` creates the namespaces and links only (tests start
#                   their own processes)
#   -h, --help      this text
#
# Needs root (ip netns). Users and passwords: deploy/zenoh-users.example, the
# same as in router_config/{robot,laptop,dashboard,operator}.json5.
set -euo pipefail

HERE="$(cd "$(dirname "$0")" && pwd -P)"
REPO="$(dirname "$HERE")"

usage() { sed -n '2,/^set -euo pipefail/p' "$0" | sed -e '$d' -e 's/^# \{0,1\}//'; }
die() { printf 'netns-mesh: %s\n' "$*" >&2; exit 1; }
say() { printf 'netns-mesh: %s\n' "$*" >&2; }

PREFIX="${DTEM_NETNS_PREFIX:-}"
RUN="${DTEM_NETNS_RUN:-}"
MESH="${DTEM_MESH:-lab}"
ZDIR="${DTEM_ZENOHD_DIR:-}"
LOG="${DTEM_REPLAY_LOG:-}"
LIMIT="${DTEM_REPLAY_LIMIT:-400}"
NET_ONLY=0
CMD=""
ARGS=()

while (($#)); do
    case "$1" in
        -h|--help) usage; exit 0 ;;
        --prefix) PREFIX="$2"; shift 2 ;;
        --run-dir) RUN="$2"; shift 2 ;;
        --mesh) MESH="$2"; shift 2 ;;
        --zenohd-dir) ZDIR="$2"; shift 2 ;;
        --log) LOG="$2"; shift 2 ;;
        --limit) LIMIT="$2"; shift 2 ;;
        --net-only) NET_ONLY=1; shift ;;
        up|down|status|link|exec)
            if [[ -z $CMD ]]; then CMD="$1"; shift; else ARGS+=("$1"); shift; fi
            if [[ $CMD == exec ]]; then ARGS+=("$@"); break; fi
            ;;
        *) ARGS+=("$1"); shift ;;
    esac
done
[[ -n $CMD ]] || { usage >&2; exit 2; }
RUN="${RUN:-/tmp/dtem-netns-mesh${PREFIX:+-$PREFIX}}"

NS_ROBOT="${PREFIX}robot"
NS_LAPTOP="${PREFIX}laptop"
NS_SERVER="${PREFIX}server"
SUBNET="10.77.0"
ADDR_SERVER="$SUBNET.1"
ADDR_ROBOT="$SUBNET.2"
ADDR_LAPTOP="$SUBNET.3"
PORT=7447

need_root() { [[ $(id -u) == 0 ]] || die "needs root (ip netns); run with sudo"; }
ns_exists() { ip netns list | awk '{print $1}' | grep -qx "$1"; }

# ------------------------------------------------------------------ network
net_up() {
    local ns
    for ns in "$NS_SERVER" "$NS_ROBOT" "$NS_LAPTOP"; do
        ns_exists "$ns" && die "namespace $ns exists already (deploy/netns-mesh.sh down${PREFIX:+ --prefix $PREFIX})"
    done
    for ns in "$NS_SERVER" "$NS_ROBOT" "$NS_LAPTOP"; do
        ip netns add "$ns"
        ip -n "$ns" link set lo up
    done
    # The bridge lives in the server namespace: the server is the hub (like an
    # access point), and no device is added to the machine's own namespace.
    ip -n "$NS_SERVER" link add br0 type bridge
    ip -n "$NS_SERVER" addr add "$ADDR_SERVER/24" dev br0
    ip -n "$NS_SERVER" link set br0 up
    local host addr
    for host in robot laptop; do
        if [[ $host == robot ]]; then ns="$NS_ROBOT"; addr="$ADDR_ROBOT"; else ns="$NS_LAPTOP"; addr="$ADDR_LAPTOP"; fi
        # both ends created directly in their namespaces (no name clash in the root one)
        ip link add eth0 netns "$ns" type veth peer name "v-$host" netns "$NS_SERVER"
        ip -n "$NS_SERVER" link set "v-$host" master br0
        ip -n "$NS_SERVER" link set "v-$host" up
        ip -n "$ns" addr add "$addr/24" dev eth0
        ip -n "$ns" link set eth0 up
    done
    say "namespaces $NS_SERVER ($ADDR_SERVER), $NS_ROBOT ($ADDR_ROBOT), $NS_LAPTOP ($ADDR_LAPTOP) up"
}

net_down() {
    local ns
    for ns in "$NS_ROBOT" "$NS_LAPTOP" "$NS_SERVER"; do
        if ns_exists "$ns"; then ip netns del "$ns"; fi
    done
}

# ------------------------------------------------------------------ processes
# start NAME NS CMD...: run CMD in NS in the background, log and PID in $RUN.
start() {
    local name="$1" ns="$2"
    shift 2
    ip netns exec "$ns" "$@" >"$RUN/$name.log" 2>&1 </dev/null &
    echo $! >"$RUN/$name.pid"
    say "started $name in $ns (pid $!, log $RUN/$name.log)"
}

# wait_log NAME PATTERN SECONDS: until the log of NAME shows PATTERN (or it died).
wait_log() {
    local name="$1" pat="$2" secs="$3" i pid
    pid="$(cat "$RUN/$name.pid")"
    for ((i = 0; i < secs * 10; i++)); do
        grep -q "$pat" "$RUN/$name.log" 2>/dev/null && return 0
        kill -0 "$pid" 2>/dev/null || { tail -n 30 "$RUN/$name.log" >&2; die "$name exited"; }
        sleep 0.1
    done
    tail -n 30 "$RUN/$name.log" >&2
    die "$name: no '$pat' in its log after ${secs}s"
}

procs_up() {
    command -v dtem >/dev/null || die "dtem not on PATH (pip install -e '.[mesh]')"
    if [[ -z $ZDIR ]]; then ZDIR="$("$REPO/tools/build-zenohd" --quiet | tail -n1)"; fi
    [[ -x $ZDIR/zenohd ]] || die "no zenohd in $ZDIR (tools/build-zenohd)"
    if [[ -z $LOG ]]; then
        LOG="$REPO/../shared/data/carmen/freiburg-079-corrected.log.gz"
        [[ -f $LOG ]] || LOG="$REPO/tools/data/aces-corrected.log.gz"
    fi
    mkdir -p "$RUN/rocksdb"
    install -m 600 "$HERE/zenoh-users.example" "$RUN/users.txt"
    local cfg="$REPO/router_config"
    # zenohd: the server config, listening on the server's address, users from $RUN.
    start zenohd "$NS_SERVER" env \
        ZENOH_BACKEND_ROCKSDB_ROOT="$RUN/rocksdb" \
        RUST_LOG="${DTEM_ZENOHD_LOG:-info,zenoh::net::routing::interceptor::access_control=trace,zenoh_transport::unicast::establishment=debug}" \
        NO_COLOR=1 \
        "$ZDIR/zenohd" -c "$cfg/server.json5" --listen "tcp/$ADDR_SERVER:$PORT" \
        --cfg "transport/auth/usrpwd/dictionary_file:\"$RUN/users.txt\""
    wait_log zenohd "Zenoh can be reached at" 30
    local mod
    for mod in laser_left laser_right; do
        start "node-$mod" "$NS_ROBOT" dtem -v node --mesh "$MESH" --modality "$mod" \
            --snapshot-every 10 --restore-timeout 5 --config "$cfg/robot.json5"
    done
    start node-landmarks "$NS_LAPTOP" dtem -v node --mesh "$MESH" --modality landmarks \
        --snapshot-every 10 --restore-timeout 5 --config "$cfg/laptop.json5"
    start dashboard "$NS_LAPTOP" dtem dashboard --mesh "$MESH" --save "$RUN/dashboard.rrd" \
        --config "$cfg/dashboard.json5"
    for mod in laser_left laser_right landmarks; do wait_log "node-$mod" "node $MESH/$mod up" 120; done
    start feeder "$NS_ROBOT" dtem -v replay "$LOG" --publish --mesh "$MESH" --limit "$LIMIT" \
        --config "$cfg/robot.json5"
    say "mesh '$MESH' up; feeding $LIMIT scans of $(basename "$LOG"). Try:"
    say "  $0 status${PREFIX:+ --prefix $PREFIX}"
    say "  $0 exec laptop dtem map ls --mesh $MESH --config $cfg/dashboard.json5"
}

procs_down() {
    [[ -d $RUN ]] || return 0
    local f pid name
    # nodes first (they put a final snapshot), the router last
    for name in feeder dashboard node-landmarks node-laser_left node-laser_right zenohd; do
        f="$RUN/$name.pid"
        [[ -f $f ]] || continue
        pid="$(cat "$f")"
        if kill -0 "$pid" 2>/dev/null; then
            kill -TERM "$pid" 2>/dev/null || true
            for _ in $(seq 1 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
            kill -0 "$pid" 2>/dev/null && kill -KILL "$pid" 2>/dev/null || true
            say "stopped $name (pid $pid)"
        fi
        rm -f "$f"
    done
}

status() {
    local ns f name pid
    for ns in "$NS_SERVER" "$NS_ROBOT" "$NS_LAPTOP"; do
        if ns_exists "$ns"; then
            printf '%-16s %s\n' "$ns" "$(ip -n "$ns" -br addr | grep -v '^lo' | awk '{print $1, $2, $3}' | paste -sd' ')"
        else
            printf '%-16s %s\n' "$ns" "absent"
        fi
    done
    if [[ -d $RUN ]]; then
        for f in "$RUN"/*.pid; do
            [[ -e $f ]] || continue
            name="$(basename "$f" .pid)"
            pid="$(cat "$f")"
            if kill -0 "$pid" 2>/dev/null; then printf '%-16s pid %s running\n' "$name" "$pid"
            else printf '%-16s pid %s exited\n' "$name" "$pid"; fi
        done
    fi
    if ns_exists "$NS_LAPTOP" && [[ -f $RUN/zenohd.pid ]] && command -v dtem >/dev/null; then
        ip netns exec "$NS_LAPTOP" dtem map ls --mesh "$MESH" --config "$REPO/router_config/dashboard.json5" || true
    fi
}

case "$CMD" in
    up)
        need_root
        mkdir -p "$RUN"
        net_up
        if [[ $NET_ONLY == 0 ]]; then procs_up; fi
        ;;
    down)
        need_root
        procs_down
        net_down
        say "down"
        ;;
    status) status ;;
    link)
        need_root
        ((${#ARGS[@]} == 2)) || die "usage: link robot|laptop up|down"
        case "${ARGS[0]}" in robot) ns="$NS_ROBOT" ;; laptop) ns="$NS_LAPTOP" ;; *) die "link: robot or laptop" ;; esac
        case "${ARGS[1]}" in up|down) ;; *) die "link: up or down" ;; esac
        ip -n "$ns" link set eth0 "${ARGS[1]}"
        say "$ns eth0 ${ARGS[1]}"
        ;;
    exec)
        ((${#ARGS[@]} >= 2)) || die "usage: exec robot|laptop|server CMD..."
        case "${ARGS[0]}" in robot) ns="$NS_ROBOT" ;; laptop) ns="$NS_LAPTOP" ;; server) ns="$NS_SERVER" ;; *) die "exec: robot, laptop or server" ;; esac
        exec ip netns exec "$ns" "${ARGS[@]:1}"
        ;;
esac

#!/usr/bin/env bash
# dockerd.sh start|stop|status: a Docker daemon for the compose demo, that leaves the
# machine's firewall alone.
#
# A stock dockerd rewrites the host's firewall: it sets the iptables FORWARD policy to DROP,
# adds its own chains and NAT rules, and turns on IP forwarding. That breaks whatever else
# forwards packets on the machine (network-namespace tests over a Linux bridge, say). The
# demo needs none of it: its containers talk only to one another on their own bridge, and
# the viewer's port is published on 127.0.0.1 by docker-proxy. So this daemon runs with
#   --iptables=false    no firewall rule, no FORWARD policy change, no NAT
#   --ip-forward=false  IP forwarding left as it is (containers reach nothing but each other)
#   --bridge=none       no default docker0 bridge; compose makes the demo's own network
#
# start  starts dockerd (and its containerd) unless a daemon already answers on
#        /var/run/docker.sock, in which case that one is used and never stopped. It records
#        the firewall (iptables-save, ip6tables-save) and the forwarding and bridge-netfilter
#        sysctls first. If the FORWARD policy is not ACCEPT (someone's stock dockerd ran
#        here), it adds ACCEPT rules for the demo's bridges (wsdemo+), removed at stop.
# stop   stops the daemon that start started, then puts the recorded firewall and sysctls
#        back if anything differs, and says what it restored.
# status says whether a daemon answers and whether this script started it.
#
# State: /run/wallsim-dockerd/ (the pid, the records, dockerd's log). Needs root.
set -euo pipefail

STATE=${WALLSIM_DOCKERD_STATE:-/run/wallsim-dockerd}
SOCKET=/var/run/docker.sock
BRIDGES=wsdemo+   # the demo's bridge names (docker/compose.yaml: wsdemo0, the tests' wsdemoN)
SYSCTLS=(net.ipv4.ip_forward net.ipv6.conf.all.forwarding net.bridge.bridge-nf-call-iptables
         net.bridge.bridge-nf-call-ip6tables net.bridge.bridge-nf-call-arptables)

die() { echo "dockerd.sh: $*" >&2; exit 1; }
answers() { docker -H "unix://$SOCKET" version --format '{{.Server.Version}}' >/dev/null 2>&1; }
ours() { [[ -f $STATE/pid ]] && kill -0 "$(cat "$STATE/pid")" 2>/dev/null; }

firewall() {  # the state we promise to leave as we found it, as text
    local name
    for name in "${SYSCTLS[@]}"; do
        echo "sysctl $name=$(sysctl -n "$name" 2>/dev/null || echo absent)"
    done
    if command -v iptables-save >/dev/null; then
        echo "# iptables"; iptables-save 2>/dev/null | tables
        echo "# ip6tables"; ip6tables-save 2>/dev/null | tables
    fi
}

tables() {  # iptables-save's output without counters, and without the tables that filter
            # nothing (only built-in chains that accept): those are as good as absent
    awk '/^#/ { next }
         { gsub(/ \[[0-9]+:[0-9]+\]/, "") }
         /^\*/ { table = $0 "\n"; busy = 0; next }
         /^COMMIT/ { if (busy) printf "%sCOMMIT\n", table; next }
         { table = table $0 "\n" }
         !/^:[A-Z]+ ACCEPT$/ { busy = 1 }'
}

restore_tables() {  # restore_tables SAVE RESTORE FILE: the tables as recorded in FILE
    local save=$1 restore=$2 file=$3 table
    command -v "$save" >/dev/null || return 0
    # tables that exist now but were not recorded (docker's nat, say): emptied
    for table in $("$save" 2>/dev/null | sed -n 's/^\*//p'); do
        if ! grep -qx "\*$table" "$file"; then
            "${save%-save}" -t "$table" -F && "${save%-save}" -t "$table" -X
            "$save" -t "$table" | sed -n 's/^:\([A-Z]*\) \([A-Z]*\).*/\1 \2/p' |
                while read -r chain policy; do
                    [[ $policy == - || $policy == ACCEPT ]] ||
                        "${save%-save}" -t "$table" -P "$chain" ACCEPT
                done
        fi
    done
    [[ -s $file ]] && "$restore" <"$file"
    return 0
}

start() {
    [[ $(id -u) -eq 0 ]] || die "needs root"
    command -v dockerd >/dev/null || die "dockerd is not installed (apt-get install docker.io)"
    if answers; then
        echo "dockerd.sh: a Docker daemon already answers on $SOCKET: using it as it is" >&2
        return 0
    fi
    ours && die "dockerd $(cat "$STATE/pid") (started here) does not answer; see $STATE/dockerd.log"
    record
    setsid dockerd --iptables=false --ip-forward=false --bridge=none \
        --host "unix://$SOCKET" --log-level warn \
        </dev/null >"$STATE/dockerd.log" 2>&1 &
    echo $! >"$STATE/pid"
    for _ in $(seq 300); do  # the socket appears after a second or two
        answers && { echo "dockerd.sh: dockerd $(cat "$STATE/pid") started" >&2; return 0; }
        ours || break
        sleep 0.1
    done
    tail -n 20 "$STATE/dockerd.log" >&2
    stop || :
    die "dockerd did not start (log above)"
}

stop() {
    [[ -f $STATE/pid ]] || { echo "dockerd.sh: no dockerd started here" >&2; return 0; }
    local pid
    pid=$(cat "$STATE/pid")
    if kill -0 "$pid" 2>/dev/null; then
        kill -TERM "$pid"
        for _ in $(seq 300); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        kill -0 "$pid" 2>/dev/null && kill -KILL "$pid"
        echo "dockerd.sh: dockerd $pid stopped" >&2
    fi
    rm -f "$STATE/pid"
    restore
}

record() {  # the firewall and sysctls as they are, for restore; and the demo's bridges let through
    mkdir -p "$STATE"
    firewall >"$STATE/firewall.before"
    local name value
    for name in "${SYSCTLS[@]}"; do
        value=$(sysctl -n "$name" 2>/dev/null) && echo "$name=$value"
    done >"$STATE/sysctl.before"
    if command -v iptables-save >/dev/null; then
        iptables-save >"$STATE/iptables.before" 2>/dev/null || :
        ip6tables-save >"$STATE/ip6tables.before" 2>/dev/null || :
        if [[ $(iptables -S FORWARD 2>/dev/null | head -n 1) != "-P FORWARD ACCEPT" ]]; then
            iptables -I FORWARD -i "$BRIDGES" -o "$BRIDGES" -j ACCEPT
            echo "dockerd.sh: FORWARD does not accept by default here: allowed $BRIDGES" \
                 "to $BRIDGES until stop" >&2
        fi
    fi
}

restore() {  # the firewall and sysctls as record found them, if anything differs
    [[ -f $STATE/firewall.before ]] || return 0
    firewall >"$STATE/firewall.after"
    if ! cmp -s "$STATE/firewall.before" "$STATE/firewall.after"; then
        echo "dockerd.sh: restoring the firewall and sysctls as they were:" >&2
        diff "$STATE/firewall.before" "$STATE/firewall.after" >&2 || :
        local name value
        while IFS== read -r name value; do
            sysctl -q -w "$name=$value" >/dev/null || :
        done <"$STATE/sysctl.before"
        restore_tables iptables-save iptables-restore "$STATE/iptables.before"
        restore_tables ip6tables-save ip6tables-restore "$STATE/ip6tables.before"
        firewall >"$STATE/firewall.after"
        cmp -s "$STATE/firewall.before" "$STATE/firewall.after" ||
            die "the firewall still differs from $STATE/firewall.before"
    fi
    rm -f "$STATE"/*.before "$STATE/firewall.after"
}

status() {
    if answers; then
        if ours; then echo "dockerd $(cat "$STATE/pid") answers (started by dockerd.sh)"
        else echo "a Docker daemon answers (not started by dockerd.sh)"; fi
    else
        echo "no Docker daemon answers on $SOCKET"; return 1
    fi
}

case ${1:-} in
    start) start ;;
    stop) stop ;;
    status) status ;;
    record) record ;;    # start's and stop's firewall halves, on their own (tests/test_firewall.py)
    restore) restore ;;
    *) echo "usage: $0 start|stop|status" >&2; exit 2 ;;
esac

#!/usr/bin/env bash
# sd_notify by hand: READY=1, STATUS=..., WATCHDOG=1 (with WATCHDOG_USEC) and STOPPING=1 reach a
# datagram listener on $NOTIFY_SOCKET, both as a path and as an abstract '@' name.
. "$(dirname "$0")/daemon_lib.sh"
run_one() { # NOTIFY_SOCKET-VALUE OUTPUT-FILE
    local ns=$1 out=$2
    $PY notify "$ns" --seconds 8 --expect READY=1 --expect WATCHDOG=1 --expect STOPPING=1 >"$out" 2>&1 &
    local lp=$!
    EXTRA_PIDS=$lp
    for _ in $(seq 100); do grep -q ready "$out" 2>/dev/null && break; sleep 0.05; done
    : >"$WORK/empty.conf"
    NOTIFY_SOCKET=$ns WATCHDOG_USEC=400000 "$BIN/trackcald" --config "$WORK/empty.conf" --device sim:clean \
        --unix "$WORK/t.sock" --udp none 2>>"$WORK/daemon.log" &
    DAEMON_PID=$!
    wait_for_socket "$WORK/t.sock"
    sleep 0.6   # a few watchdog periods
    stop_daemon
    wait "$lp" || fail "notify listener ($ns): $(cat "$out")"
    EXTRA_PIDS=""
    grep -q 'STATUS=' "$out" || fail "no STATUS= sent: $(cat "$out")"
    echo "$ns: $(tail -n 1 "$out")"
}
run_one "$WORK/notify.sock" "$WORK/notify-path.out"
run_one "@tcd-e2e-$$-$RANDOM" "$WORK/notify-abstract.out"
# Under systemd the log lines carry <N> priority prefixes.
grep -q '^<5>' "$WORK/daemon.log" || fail "no sd-daemon <N> prefixes with NOTIFY_SOCKET set"
echo "PASS"

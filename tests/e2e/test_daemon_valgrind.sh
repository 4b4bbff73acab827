#!/usr/bin/env bash
# trackcald under valgrind (memcheck): the sim device at level 3, a Unix client, a UDP
# subscriber, a reload with a corrupt blob and a good one, then SIGTERM. Zero errors and no
# definitely/indirectly lost memory.
. "$(dirname "$0")/daemon_lib.sh"
command -v valgrind >/dev/null || fail "valgrind missing (scripts/deps --test installs it)"
"$BIN/tcal-sim" grid clean --grid 4x3x2 --samples 10 -o "$WORK/g.csv" >/dev/null
"$BIN/tcal-build" -q "$WORK/g.csv" -o "$WORK/cal.tcal"
cp "$WORK/cal.tcal" "$WORK/live.tcal"
PORT=$($PY free-port)
: >"$WORK/empty.conf"
OPENBLAS_NUM_THREADS=1 valgrind --quiet --error-exitcode=99 --leak-check=full --errors-for-leak-kinds=definite,indirect \
    --log-file="$WORK/vg.log" "$BIN/trackcald" --config "$WORK/empty.conf" --device sim:clean,sensors=2,rate=50 \
    --calibration "$WORK/live.tcal" --level 3 --unix "$WORK/s.sock" --udp "127.0.0.1:$PORT" 2>>"$WORK/daemon.log" &
DAEMON_PID=$!
for _ in $(seq 200); do [ -S "$WORK/s.sock" ] && break; sleep 0.1; done
[ -S "$WORK/s.sock" ] || fail "no socket under valgrind"
"$BIN/tcal-listen" --unix "$WORK/s.sock" --csv --count 50 --timeout 20 >"$WORK/u.csv" || fail "unix client"
"$BIN/tcal-listen" --udp "127.0.0.1:$PORT" --csv --count 50 --timeout 20 >"$WORK/d.csv" || fail "udp client"
head -c 100 "$WORK/cal.tcal" >"$WORK/live.tcal"
kill -HUP "$DAEMON_PID"
wait_for_log "calibration reload failed, keeping" 20
cp "$WORK/cal.tcal" "$WORK/live.tcal"
kill -HUP "$DAEMON_PID"
"$BIN/tcal-listen" --unix "$WORK/s.sock" --csv --count 20 --timeout 20 >/dev/null || fail "client after reload"
kill -TERM "$DAEMON_PID"
rc=0; wait "$DAEMON_PID" || rc=$?
DAEMON_PID=""
[ "$rc" -eq 0 ] || { cat "$WORK/vg.log" >&2; fail "trackcald under valgrind exited $rc"; }
[ "$(wc -l <"$WORK/u.csv")" -eq 51 ] || fail "unix client got $(($(wc -l <"$WORK/u.csv") - 1)) poses"
echo "valgrind: clean ($(grep -c . "$WORK/vg.log" || true) log lines)"

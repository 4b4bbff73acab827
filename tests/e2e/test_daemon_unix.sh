#!/usr/bin/env bash
# trackcald on sim:clean with a Unix socket: our stdlib decoder and tcal-listen both receive
# HELLO, STATUS and valid poses; SIGTERM exits 0 and removes the socket file.
. "$(dirname "$0")/daemon_lib.sh"
SOCK=$WORK/t.sock
start_daemon --device sim:clean,sensors=3,rate=100 --unix "$SOCK" --udp none
wait_for_socket "$SOCK"

out=$($PY unix "$SOCK" --seconds 1.0 --min-poses 150 --no-gaps --expect-level 0) || fail "unix client: $out"
echo "unix client: $out"
# three sensors per frame, numbered 1..3
echo "$out" | grep -q '"calib_ids": \["00000000"\]' || fail "no-calibration STATUS should carry id 0: $out"

if [ -x "$BIN/tcal-listen" ]; then
    n=$("$BIN/tcal-listen" --unix "$SOCK" --csv --count 30 --timeout 5 | tail -n +2 | wc -l) || fail "tcal-listen failed"
    [ "$n" -eq 30 ] || fail "tcal-listen printed $n poses, wanted 30"
    sensors=$("$BIN/tcal-listen" --unix "$SOCK" --csv --count 30 --timeout 5 | tail -n +2 | cut -d, -f1 | sort -u | tr '\n' ' ')
    [ "$sensors" = "1 2 3 " ] || fail "sensors seen: '$sensors', wanted '1 2 3 '"
fi

# Without a calibration only level 0 exists: SET_LEVEL 2 is refused, the stream stays at 0.
if [ -x "$BIN/tcal-listen" ]; then
    rc=0
    "$BIN/tcal-listen" --unix "$SOCK" --set-level 2 --timeout 5 >"$WORK/setlevel.out" 2>&1 || rc=$?
    [ "$rc" -ne 0 ] || fail "SET_LEVEL 2 without a calibration succeeded: $(cat "$WORK/setlevel.out")"
    grep -qi "unsupported\|no calibration" "$WORK/setlevel.out" || fail "unclear refusal: $(cat "$WORK/setlevel.out")"
fi

# A second daemon on the same socket refuses clearly and leaves the first one's socket alone.
rc=0
"$BIN/trackcald" --config "$WORK/empty.conf" --device sim:clean --unix "$SOCK" --udp none 2>"$WORK/second.log" || rc=$?
[ "$rc" -ne 0 ] || fail "second daemon on the same socket started"
grep -q "in use by another running trackcald" "$WORK/second.log" || fail "unclear message: $(cat "$WORK/second.log")"
[ -S "$SOCK" ] || fail "second daemon removed the first one's socket"

# ... also when both would publish on the same UDP port (bound before the Unix socket): the
# message names the running daemon, not "address in use".
UPORT=$($PY free-port)
"$BIN/trackcald" --config "$WORK/empty.conf" --device sim:clean --unix "$WORK/u.sock" --udp "127.0.0.1:$UPORT" \
    2>"$WORK/udp1.log" &
UDP1=$!
EXTRA_PIDS=$UDP1
for _ in $(seq 200); do [ -S "$WORK/u.sock" ] && break; sleep 0.05; done
[ -S "$WORK/u.sock" ] || fail "daemon with UDP did not start: $(cat "$WORK/udp1.log")"
rc=0
"$BIN/trackcald" --config "$WORK/empty.conf" --device sim:clean --unix "$WORK/u.sock" --udp "127.0.0.1:$UPORT" \
    2>"$WORK/udp2.log" || rc=$?
[ "$rc" -ne 0 ] || fail "second daemon with the same UDP port started"
grep -q "in use by another running trackcald" "$WORK/udp2.log" && ! grep -q "Address already in use" "$WORK/udp2.log" \
    || fail "second daemon with UDP: $(cat "$WORK/udp2.log")"
kill -TERM "$UDP1"
wait "$UDP1" || fail "daemon with UDP did not stop cleanly: $(cat "$WORK/udp1.log")"
EXTRA_PIDS=""

stop_daemon
[ ! -e "$SOCK" ] || fail "socket file left behind after SIGTERM"
grep -q "SIGTERM: shutting down" "$WORK/daemon.log" || fail "no shutdown log line"
echo "PASS"

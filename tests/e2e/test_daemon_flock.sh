#!/usr/bin/env bash
# trackcald against the Flock of Birds emulator (tcal-sim serve) on a real pty:
# start-up + streaming of 2 birds; 1 % byte corruption -> corrupt records dropped and counted,
# none published (the Flock has no checksum: the lexer's structure checks plus the daemon's
# default 2 in jump limit must catch every flipped bit that moves a sensor farther than that); a second daemon on the same port fails clearly; stall -> watchdog -> reopen
# -> streaming again; unplug/replug through the --link symlink -> resumes; the real (slow)
# start-up does not block the loop.
. "$(dirname "$0")/daemon_lib.sh"
"$BIN/tcal-sim" serve --help 2>&1 | grep -q -- "--link" || fail "tcal-sim serve not available"
LINK=$WORK/flock
CTL=$WORK/ctl.sock
"$BIN/tcal-sim" serve clean --protocol flock --sensors 2 --link "$LINK" --control "$CTL" --corrupt 0.01 \
    >"$WORK/serve.out" 2>"$WORK/serve.err" &
EXTRA_PIDS=$!
for _ in $(seq 100); do [ -L "$LINK" ] && [ -S "$CTL" ] && break; sleep 0.05; done
[ -L "$LINK" ] || fail "emulator did not create $LINK: $(cat "$WORK/serve.err")"
ctl() { python3 -c "
import socket, sys
s = socket.socket(socket.AF_UNIX); s.connect(sys.argv[1]); s.sendall((sys.argv[2] + '\n').encode())
s.settimeout(2); r = s.recv(200).decode().strip()
sys.exit(0 if r.startswith('ok') else 'emulator said: ' + r)" "$CTL" "$1"; }

SOCK=$WORK/t.sock
start_daemon --device "flock:$LINK,sensors=2,fast" --unix "$SOCK" --udp none --watchdog 0.5
wait_for_socket "$SOCK"
wait_for_log "flock .*: streaming: streaming" 10

out=$($PY unix "$SOCK" --seconds 2 --min-poses 200 --sensors 2 --max-jump 2.5 --min-dropped 1) || fail "corrupted stream: $out"
echo "1% corruption: $out"

rc=0
"$BIN/trackcald" --config "$WORK/empty.conf" --device "flock:$LINK,sensors=2,fast" --unix "$WORK/t2.sock" --udp none \
    2>"$WORK/second.log" || rc=$?
[ "$rc" -ne 0 ] || fail "second daemon on the same port started"
grep -q "in use by another process" "$WORK/second.log" || fail "unclear message: $(cat "$WORK/second.log")"

ctl "fault corrupt off"
ctl "stall 1.5"
wait_for_log "no data for 0.5 s (watchdog)" 5
wait_for_log "streaming again after" 10
out=$($PY unix "$SOCK" --seconds 0.5 --min-poses 40 --sensors 2 --max-jump 2.5) || fail "after stall: $out"

n_before=$(grep -c "streaming again after" "$WORK/daemon.log")
ctl "unplug 1.5"
wait_for_log "hang-up" 5
for _ in $(seq 200); do
    [ "$(grep -c "streaming again after" "$WORK/daemon.log")" -gt "$n_before" ] && break
    sleep 0.05
done
[ "$(grep -c "streaming again after" "$WORK/daemon.log")" -gt "$n_before" ] || fail "no recovery after replug"
out=$($PY unix "$SOCK" --seconds 0.5 --min-poses 40 --sensors 2 --max-jump 2.5) || fail "after replug: $out"
echo "after unplug/replug: $out"
# Each transition logged once: retries during the unplug are not repeated at warning level.
[ "$(grep -c 'warning: .*cannot open' "$WORK/daemon.log")" -le 1 ] || fail "reopen retries logged repeatedly"
stop_daemon

# With the real start-up timing (seconds of waits) the loop keeps serving: a client connecting
# during the start-up gets HELLO and STATUS "starting" at once.
start_daemon --device "flock:$LINK,sensors=2" --unix "$SOCK" --udp none
wait_for_socket "$SOCK"
out=$($PY unix "$SOCK" --seconds 0.5 --min-poses 0) || fail "during start-up: $out"
echo "$out" | grep -q '"states": \[0\]' || fail "expected state starting during start-up: $out"
stop_daemon
echo "PASS"

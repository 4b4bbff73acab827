#!/usr/bin/env bash
# A client that stops reading loses messages and is disconnected after client_timeout; another
# client on the same daemon sees every message, without a gap or a stall.
. "$(dirname "$0")/daemon_lib.sh"
SOCK=$WORK/t.sock
cat >"$WORK/slow.conf" <<CONF
[unix]
socket = $SOCK
client_buffer = 65536
client_timeout = 1
[udp]
listen = none
CONF
# 4 sensors at 300 Hz: 125 kB/s, so the stalled client fills its socket (~200 kB) and queue
# (64 kB) in about 2 s and is dropped a second later.
"$BIN/trackcald" --config "$WORK/slow.conf" --device sim:clean,sensors=4,rate=300 2>>"$WORK/daemon.log" &
DAEMON_PID=$!
wait_for_socket "$SOCK"
$PY hold "$SOCK" --seconds 8 --expect-closed >"$WORK/hold.out" 2>&1 &
EXTRA_PIDS=$!
sleep 0.2
out=$($PY unix "$SOCK" --seconds 4 --min-poses 2400 --no-gaps --max-gap-ms 500) || fail "reading client affected: $out"
echo "reading client: $out"
echo "$out" | grep -q '"lost": \[0\]' || fail "reading client lost messages: $out"
wait "$EXTRA_PIDS" || fail "stalled client: $(cat "$WORK/hold.out")"
EXTRA_PIDS=""
cat "$WORK/hold.out"
grep -q "disconnected: not reading (lost [1-9]" "$WORK/daemon.log" || fail "no disconnect log line for the stalled client"
stop_daemon

# The client table is bounded: with max_clients = 1 a second client gets ERROR full and EOF,
# and the first one keeps streaming.
sed -i 's/^client_timeout = 1$/client_timeout = 1\nmax_clients = 1/' "$WORK/slow.conf"
"$BIN/trackcald" --config "$WORK/slow.conf" --device sim:clean,rate=100 2>>"$WORK/daemon.log" &
DAEMON_PID=$!
wait_for_socket "$SOCK"
n_conn=$(grep -c "connected (1 of 1)" "$WORK/daemon.log" || true)
$PY unix "$SOCK" --seconds 1.5 --min-poses 100 --no-gaps >"$WORK/first.out" 2>&1 &
EXTRA_PIDS=$!
for _ in $(seq 200); do # the first client must hold the one place before the second comes
    [ "$(grep -c "connected (1 of 1)" "$WORK/daemon.log" || true)" -gt "$n_conn" ] && break
    sleep 0.025
done
$PY refused "$SOCK" || fail "second client not refused"
wait "$EXTRA_PIDS" || fail "first client disturbed: $(cat "$WORK/first.out")"
EXTRA_PIDS=""
grep -q "refused a client" "$WORK/daemon.log" || fail "no log line for the refused client"
stop_daemon

sed -i 's/^client_timeout = 1$/client_timeout = 30/; /^max_clients/d; s/^client_buffer = .*/client_buffer = 8192/' "$WORK/slow.conf"
"$BIN/trackcald" --config "$WORK/slow.conf" --device sim:clean,sensors=4,rate=500 2>>"$WORK/daemon.log" &
DAEMON_PID=$!
wait_for_socket "$SOCK"
# A client that reads, but too slowly (small reads with pauses): it loses whole messages, sees
# them as seq gaps, and its stream never contains a partial message (the queue wraps around
# while it is never empty). Then it catches up and a later STATUS reports the loss (while the
# queue was full, STATUS messages were lost too).
out=$($PY unix "$SOCK" --seconds 3 --read-delay 0.01 --read-size 500 --drain 1.5 --min-poses 100 --min-lost 1) \
    || fail "slow reader: $out"
echo "slow reader: $out"
stop_daemon
echo "PASS"

#!/usr/bin/env bash
# UDP subscription: SUBSCRIBE -> CHALLENGE (no larger than the request, nothing streamed yet)
# -> CONFIRM -> SUBSCRIBED + STATUS + poses, renewal, UNSUBSCRIBE stops the stream.
# Abuse: short SUBSCRIBE unanswered, forged cookie re-challenged, garbage ignored.
. "$(dirname "$0")/daemon_lib.sh"
PORT=$($PY free-port)
start_daemon --device sim:clean,sensors=2,rate=50 --unix none --udp "127.0.0.1:$PORT"
wait_for_log "listening on udp 127.0.0.1:$PORT"

out=$($PY udp 127.0.0.1 "$PORT" --seconds 2.5 --min-poses 150 --no-gaps) || fail "udp client: $out"
echo "udp client: $out"
out=$($PY udp-abuse 127.0.0.1 "$PORT") || fail "udp abuse: $out"
echo "udp abuse: $out"
if [ -x "$BIN/tcal-listen" ]; then
    "$BIN/tcal-listen" --udp "127.0.0.1:$PORT" --count 20 --timeout 5 >/dev/null || fail "tcal-listen over UDP"
fi
grep -q "udp subscriber 127.0.0.1:[0-9]* added" "$WORK/daemon.log" || fail "no subscribe log line"
grep -q "udp subscriber 127.0.0.1:[0-9]* left" "$WORK/daemon.log" || fail "no unsubscribe log line"
stop_daemon
echo "PASS"

#!/usr/bin/env bash
# trackcald --vrpn: configuration and command line, the listener on TCP and UDP, a minimal
# VRPN client (cookie + descriptions + Pos_Quat over TCP), a clear error for a port in use,
# SIGTERM exit 0. The full protocol check is tests/py/test_vrpn_decoder.py.
. "$(dirname "$0")/daemon_lib.sh"

PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
SOCK=$WORK/t.sock
printf '[vrpn]\nvrpn = %s\nvrpn_tracker = Flock0\n' "$PORT" >"$WORK/vrpn.conf"
"$BIN/trackcald" --config "$WORK/vrpn.conf" --check-config >"$WORK/check.out" || fail "check-config: $(cat "$WORK/check.out")"
grep -q "vrpn Flock0@127.0.0.1:$PORT" "$WORK/check.out" || fail "check-config output: $(cat "$WORK/check.out")"
# a bad value names the option
: >"$WORK/empty.conf"
rc=0
"$BIN/trackcald" --config "$WORK/empty.conf" --vrpn 99999 --check-config >/dev/null 2>"$WORK/bad.err" || rc=$?
[ "$rc" -ne 0 ] && grep -q -- "--vrpn: expected" "$WORK/bad.err" || fail "--vrpn 99999: $(cat "$WORK/bad.err")"

"$BIN/trackcald" --config "$WORK/vrpn.conf" --device sim:clean,sensors=2,rate=100 --unix "$SOCK" --udp none \
    2>>"$WORK/daemon.log" &
DAEMON_PID=$!
wait_for_socket "$SOCK"
wait_for_log "vrpn: serving Flock0@127.0.0.1:$PORT"

python3 - "$PORT" <<'PY' || fail "VRPN client"
import socket, struct, sys, time
port = int(sys.argv[1])
s = socket.create_connection(("127.0.0.1", port))
s.settimeout(3)
s.sendall(b"vrpn: ver. 07.38  0".ljust(24, b"\0"))
buf = b""
end = time.time() + 1.0
while time.time() < end:
    buf += s.recv(65536)
assert buf[:24] == b"vrpn: ver. 07.38  0".ljust(24, b"\0"), buf[:24]
off, names, types, reports = 24, {}, {}, 0
while off + 24 <= len(buf):
    length, sec, usec, sender, typ, seq = struct.unpack(">IIIiiI", buf[off:off + 24])
    total = 24 + (length - 24 + 7) // 8 * 8
    if off + total > len(buf):
        break
    body = buf[off + 24:off + length]
    if typ in (-1, -2):
        (n,) = struct.unpack(">I", body[:4])
        (names if typ == -1 else types)[sender] = body[4:4 + n - 1].decode()
    elif types.get(typ) == "vrpn_Tracker Pos_Quat":
        assert length == 88 and names[sender] == "Flock0"
        reports += 1
    off += total
assert reports >= 150, reports
print("vrpn client: %d Pos_Quat reports from %s" % (reports, names[0]))
PY

# A second daemon on the same VRPN port fails clearly.
rc=0
"$BIN/trackcald" --config "$WORK/vrpn.conf" --device sim:clean --unix "$WORK/other.sock" --udp none \
    2>"$WORK/second.log" || rc=$?
[ "$rc" -ne 0 ] || fail "second daemon on the same VRPN port started"
grep -q "vrpn: tcp 127.0.0.1:$PORT: Address already in use" "$WORK/second.log" || fail "unclear: $(cat "$WORK/second.log")"

stop_daemon
grep -q "vrpn client 1 (127.0.0.1:[0-9]*) connected" "$WORK/daemon.log" || fail "no connect log line"
echo "PASS"

#!/usr/bin/env bash
# trackcald --vrpn: configuration and command line, the listener on TCP and UDP, a minimal
# VRPN client (cookie + descriptions + Pos_Quat over TCP), a clear error for a port in use,
# SIGTERM exit 0. The full protocol check is tests/py/test_vrpn_decoder.py.
. "$(dirname "$0")/daemon_lib.sh"

PORT=$($PY free-port)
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
assert reports >= 100, reports  # half of 1 s at 100 Hz x 2: a loaded machine skips sim frames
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

# State changes reach VRPN clients as "vrpn_Base text_message": a calibration reload (SIGHUP)
# changes the calibration id, which the connected client is told.
[ -x "$BIN/tcal-sim" ] && [ -x "$BIN/tcal-build" ] || fail "tcal-sim/tcal-build not built"
"$BIN/tcal-sim" grid clean --samples 5 -o "$WORK/g1.csv"
"$BIN/tcal-sim" grid clean --samples 5 --seed 9 -o "$WORK/g2.csv"
"$BIN/tcal-build" -q "$WORK/g1.csv" -o "$WORK/cal.tcal"
"$BIN/tcal-build" -q "$WORK/g2.csv" -o "$WORK/b.tcal"
id_b=$("$BIN/tcal-build" --info "$WORK/b.tcal" | awk '$1 == "id" {print $2}')
"$BIN/trackcald" --config "$WORK/vrpn.conf" --device sim:clean,sensors=1,rate=50 --unix "$SOCK" --udp none \
    --calibration "$WORK/cal.tcal" 2>>"$WORK/daemon.log" &
DAEMON_PID=$!
wait_for_socket "$SOCK"
# The reload comes once this client is through the handshake (text goes to running clients).
python3 - "$PORT" "$id_b" "$DAEMON_PID" "$WORK" <<'PY' || fail "no text_message after the reload"
import os, shutil, signal, socket, struct, sys, time
port, want = int(sys.argv[1]), sys.argv[2].lower().replace("0x", "")
pid, work = int(sys.argv[3]), sys.argv[4]
end = time.time() + 10
while True:  # the VRPN listener opens after the Unix socket
    try:
        s = socket.create_connection(("127.0.0.1", port))
        break
    except ConnectionRefusedError:
        if time.time() > end:
            raise
        time.sleep(0.05)
s.settimeout(0.5)
s.sendall(b"vrpn: ver. 07.38  0".ljust(24, b"\0"))
buf, types, texts, reloaded = b"", {}, [], False
end = time.time() + 10
while time.time() < end and not texts:
    try:
        buf += s.recv(65536)
    except socket.timeout:
        pass
    off = 24
    while off + 24 <= len(buf):
        length, sec, usec, sender, typ, seq = struct.unpack(">IIIiiI", buf[off:off + 24])
        total = 24 + (length - 24 + 7) // 8 * 8
        if off + total > len(buf):
            break
        body = buf[off + 24:off + length]
        if typ == -2:
            (n,) = struct.unpack(">I", body[:4])
            types[sender] = body[4:4 + n - 1].decode()
        elif types.get(typ) == "vrpn_Base text_message":
            assert length == 24 + 1032, length
            severity, level = struct.unpack(">II", body[:8])
            texts.append((severity, body[8:].split(b"\0")[0].decode()))
        elif types.get(typ) == "vrpn_Tracker Pos_Quat" and not reloaded:
            # reports go to running clients only: the daemon has our cookie, reload now
            shutil.copy(os.path.join(work, "b.tcal"), os.path.join(work, "cal.tcal"))
            os.kill(pid, signal.SIGHUP)
            reloaded = True
        off += total
assert reloaded, "no report before the deadline"
assert texts, "no text message"
sev, text = texts[0]
assert sev == 0 and "streaming" in text and want in text, (sev, text, want)
print("text_message:", text)
PY
EXTRA_PIDS=""
stop_daemon
echo "PASS"

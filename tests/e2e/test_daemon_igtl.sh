#!/usr/bin/env bash
# trackcald --igtl against a client built on the reference OpenIGTLink library (Debian's
# libopenigtlink-dev, installed here when missing and root): tests/interop/igtl_receive.cxx
# is compiled with g++ in a temp dir, receives 300 TRANSFORMs with the library's CRC check,
# and sees the configured device names, rotation matrices and the native stream's
# translations in millimetres (float32 precision). Without the library or g++ the test FAILS.
. "$(dirname "$0")/daemon_lib.sh"

if ! [ -f /usr/include/openigtlink/igtlTransformMessage.h ]; then
    [ "$(id -u)" -eq 0 ] || fail "libopenigtlink-dev missing and not root to install it"
    echo "installing libopenigtlink-dev (Debian package)..." >&2
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q libopenigtlink-dev g++ >"$WORK/apt.log" 2>&1 ||
        { tail -5 "$WORK/apt.log" >&2; fail "apt-get install libopenigtlink-dev failed"; }
fi
command -v g++ >/dev/null || fail "g++ not found"
# Debian ships no .pc file; OpenIGTLinkConfig.cmake says the same: headers + one library.
g++ -O1 -I/usr/include/openigtlink "$SRC/tests/interop/igtl_receive.cxx" -o "$WORK/igtl_receive" -lOpenIGTLink \
    2>"$WORK/gxx.log" || { cat "$WORK/gxx.log" >&2; fail "igtl_receive does not build"; }

PORT=$($PY free-port)
SOCK=$WORK/t.sock
cat >"$WORK/igtl.conf" <<CONF
[igtl]
igtl = 127.0.0.1:$PORT
igtl_device_names = ProbeToTracker,StylusToTracker
CONF
"$BIN/trackcald" --config "$WORK/igtl.conf" --check-config >"$WORK/check.out" || fail "check-config: $(cat "$WORK/check.out")"
grep -q "igtl 127.0.0.1:$PORT, units mm" "$WORK/check.out" || fail "check-config output: $(cat "$WORK/check.out")"

"$BIN/trackcald" --config "$WORK/igtl.conf" --device sim:clean,sensors=3,rate=100 --unix "$SOCK" --udp none \
    2>>"$WORK/daemon.log" &
DAEMON_PID=$!
wait_for_socket "$SOCK"
wait_for_log "igtl: serving TRANSFORM"

# The native reference stream runs from before the first transform until after the last.
"$BIN/tcal-listen" --unix "$SOCK" --csv --count 100000 --timeout 60 >"$WORK/native.csv" 2>/dev/null &
LISTEN_PID=$!
EXTRA_PIDS=$LISTEN_PID
for _ in $(seq 200); do [ "$(wc -l <"$WORK/native.csv")" -ge 2 ] && break; sleep 0.05; done
[ "$(wc -l <"$WORK/native.csv")" -ge 2 ] || fail "tcal-listen: no pose in 10 s"
"$WORK/igtl_receive" 127.0.0.1 "$PORT" 300 >"$WORK/igtl.out" || fail "igtl_receive: $(tail -3 "$WORK/igtl.out")"
python3 - "$WORK/igtl.out" "$WORK/native.csv" <<'PY'   # until the reference has the last one too
import sys, time
last = [l.split()[2] for l in open(sys.argv[1]) if l.startswith("T ")][-1].split(".")
want = int(last[0]) * 10**9 + int(last[1])
end = time.monotonic() + 10
while time.monotonic() < end:
    rows = open(sys.argv[2]).read().splitlines()
    col = rows[0].split(",").index("t_real_ns")
    if any(int(r.split(",")[col]) >= want for r in rows[-8:] if r.count(",") == rows[0].count(",")):
        break
    time.sleep(0.05)
PY
kill -TERM "$LISTEN_PID"
wait "$LISTEN_PID" || true
EXTRA_PIDS=""
grep -q "^summary transforms 300 crc_failures 0 other 0$" "$WORK/igtl.out" || fail "$(tail -1 "$WORK/igtl.out")"
names=$(grep '^T ' "$WORK/igtl.out" | cut -d' ' -f2 | sort -u | tr '\n' ' ')
[ "$names" = "ProbeToTracker Sensor3ToTracker StylusToTracker " ] || fail "device names: '$names'"

python3 - "$WORK/igtl.out" "$WORK/native.csv" <<'PY' || fail "values differ from the native stream"
import bisect, csv, sys
import numpy as np
from scipy.spatial.transform import Rotation
names = {"ProbeToTracker": 1, "StylusToTracker": 2, "Sensor3ToTracker": 3}
native = {}
with open(sys.argv[2]) as f:
    for r in csv.DictReader(f):
        native.setdefault(int(r["sensor"]), []).append((int(r["t_real_ns"]), r))
for v in native.values():
    v.sort(key=lambda p: p[0])
n = 0
for line in open(sys.argv[1]):
    if not line.startswith("T "):
        continue
    _, dev, t, *vals = line.split()
    sec, nsec = t.split(".")
    t_ns = int(sec) * 10**9 + int(nsec)
    lst = native[names[dev]]
    i = bisect.bisect_left([p[0] for p in lst], t_ns - 2000)
    assert i < len(lst) and abs(lst[i][0] - t_ns) <= 2000, "no native pose near %s %s" % (dev, t)
    r = lst[i][1]
    m = np.array([float(v) for v in vals]).reshape(4, 3).T  # columns: rotation, then translation
    R = Rotation.from_quat([float(r[k]) for k in ("qx", "qy", "qz", "qw")]).as_matrix()
    tr = np.array([float(r[k]) for k in ("x", "y", "z")]) * 25.4
    assert np.allclose(m[:, :3], R, rtol=0, atol=2e-7), (dev, m, R)
    assert np.allclose(m[:, 3], tr, rtol=2e-7, atol=1e-6), (dev, m[:, 3], tr)
    n += 1
assert n == 300, n
print("igtl_receive values match the native stream: %d transforms" % n)
PY

stop_daemon
grep -q "igtl client 1 (127.0.0.1:[0-9]*) connected" "$WORK/daemon.log" || fail "no connect log line"
echo "PASS"

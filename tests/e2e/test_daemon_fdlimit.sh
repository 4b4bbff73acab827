#!/usr/bin/env bash
# Out of file descriptors: with a hard limit of 24 the daemon says at start that its client
# maxima cannot be reached; when accept() then fails with EMFILE (connections still queued,
# the listener still readable) it rests the listener instead of spinning on it — CPU stays
# low, the stream keeps flowing, one warning — and takes clients again once some leave.
. "$(dirname "$0")/daemon_lib.sh"
SOCK=$WORK/t.sock
: >"$WORK/empty.conf"
(ulimit -n 24 && exec "$BIN/trackcald" --config "$WORK/empty.conf" --device sim:clean,rate=100 --unix "$SOCK" \
    --udp none --log-level info 2>>"$WORK/daemon.log") &
DAEMON_PID=$!
wait_for_socket "$SOCK"
wait_for_log "file descriptors, the limit is 24"

python3 - "$SOCK" "$DAEMON_PID" <<'PY' || fail "descriptor exhaustion"
import os, re, socket, sys, time
path, pid = sys.argv[1], int(sys.argv[2])
hz = os.sysconf("SC_CLK_TCK")

def cpu():
    with open("/proc/%d/stat" % pid) as f:
        v = f.read().rsplit(")", 1)[1].split()
    return (int(v[11]) + int(v[12])) / hz

def log():
    return open(os.path.join(os.path.dirname(path), "daemon.log")).read()

# More connections than 24 descriptors allow, until some wait in the listen backlog: a full
# backlog (EAGAIN) before the daemon ran out of descriptors only means it has not caught up.
socks = []
deadline = time.monotonic() + 10
while len(socks) < 60 and time.monotonic() < deadline:
    s = socket.socket(socket.AF_UNIX)
    s.setblocking(False)
    try:
        s.connect(path)
    except (BlockingIOError, OSError):
        s.close()
        if "cannot accept connections" in log():
            break
        time.sleep(0.02)
        continue
    socks.append(s)
time.sleep(0.5)
accepted = len(re.findall(r"client \d+ connected \(", log()))
assert len(socks) > accepted, "no connection left waiting (%d made, %d accepted)" % (len(socks), accepted)
c0, t0 = cpu(), time.monotonic()
time.sleep(2.0)
share = (cpu() - c0) / (time.monotonic() - t0)
text = log()
assert "cannot accept connections" in text, "no EMFILE warning:\n" + text
assert text.count("cannot accept connections") == 1, "warned more than once per episode"
assert share < 0.25, "daemon used %.0f%% of a core while out of descriptors (spinning)" % (100 * share)
print("ok: %d connections, %d accepted, daemon CPU %.1f%% of a core while out of descriptors"
      % (len(socks), accepted, 100 * share))
for s in socks[:accepted]:  # clients leave: the waiting ones are taken
    s.close()
deadline = time.monotonic() + 5
while time.monotonic() < deadline and "accepting connections again" not in log():
    time.sleep(0.05)
assert "accepting connections again" in log(), "never accepted again"
PY
out=$($PY unix "$SOCK" --seconds 0.5 --min-poses 20) || fail "stream after the descriptor shortage: $out"
stop_daemon
echo "PASS"

#!/usr/bin/env bash
# trackcald's optional sample-path timing (TRACKCALD_TIMING=FILE, src/daemon/timing.c): with
# it set, the exit report has one line per stage, counts that match what a Unix client and a
# UDP subscriber received, ordered percentiles and a summary log line; without it, no report
# and no timing log line. Also: the stage times are plausible (every stage below the frame
# period at the median; the in-daemon time covers the parts).
. "$(dirname "$0")/daemon_lib.sh"

SOCK=$WORK/t.sock
REPORT=$WORK/timing.txt
PORT=$($PY free-port)
TRACKCALD_TIMING=$REPORT start_daemon --device "sim:smooth,sensors=3,rate=200" --unix "$SOCK" \
    --udp "127.0.0.1:$PORT" --log-level info
wait_for_socket "$SOCK"
$PY udp 127.0.0.1 "$PORT" --seconds 2.5 --min-poses 300 >"$WORK/udp.out" &
UDP_PID=$!
EXTRA_PIDS=$UDP_PID
out=$($PY unix "$SOCK" --seconds 2 --min-poses 300 --no-gaps) || fail "unix client: $out"
wait "$UDP_PID" || fail "udp client: $(cat "$WORK/udp.out")"
EXTRA_PIDS=""
stop_daemon
[ -s "$REPORT" ] || fail "no timing report in $REPORT"
cat "$REPORT"
grep -q "notice: timing: [0-9]* frames" "$WORK/daemon.log" || fail "no timing summary line in the log"

python3 - "$REPORT" "$out" <<'EOF' || fail "timing report inconsistent"
import json, sys
rep, client = sys.argv[1], json.loads(sys.argv[2])
vals, stages = {}, {}
for line in open(rep):
    w = line.split()
    if not w or w[0].startswith("#"):
        continue
    if w[0] == "stage":
        stages[w[1]] = {k: float(v) for k, v in (x.split("=") for x in w[2:])}
    else:
        vals[w[0]] = int(w[1])
def check(cond, what):
    if not cond:
        sys.exit("timing: " + what)
expected = ["to_encode", "read_lex", "calibrate", "encode", "first_send", "last_send", "per_send", "in_daemon"]
check(sorted(stages) == sorted(expected), "stages %s" % sorted(stages))
frames = vals["frames"]
# 200 Hz for 3-4 s of running; the client saw 2 s of it (3 poses per frame).
check(frames * 3 == vals["poses"], "poses %d != 3 x frames %d" % (vals["poses"], frames))
check(frames >= client["poses"] / 3, "%d frames < %d client poses / 3" % (frames, client["poses"]))
check(frames <= 200 * 30, "%d frames: more than the device made" % frames)
for name in ("to_encode", "encode"):
    check(stages[name]["n"] == frames, "%s counted %d of %d frames" % (name, stages[name]["n"], frames))
sent = stages["first_send"]["n"]
check(0 < sent <= frames and sent == stages["last_send"]["n"] == stages["in_daemon"]["n"], "send counts")
check(sent + vals["frames_unsent"] == frames, "sent %d + unsent %d != %d" % (sent, vals["frames_unsent"], frames))
# Two subscribers for most frames: per_send needs at least two copies.
check(stages["per_send"]["n"] > 0, "no frame with two copies")
check(vals["copies"] >= client["poses"] / 3, "fewer copies than frames the client got")
for name, s in stages.items():
    if not s["n"]:
        continue
    q = [s[k] for k in ("min", "p50", "p90", "p99", "p999", "max")]
    check(q == sorted(q), "%s percentiles not ordered: %s" % (name, q))
    check(s["min"] <= s["mean"] <= s["max"], "%s mean outside [min, max]" % name)
    check(s["p50"] < 5e6, "%s median %.0f ns > the 5 ms frame period" % (name, s["p50"]))
# Per sent frame in_daemon = to_encode + encode + last_send, so (exact min/max; sums from
# the rounded means, +-0.5 ns each) in_daemon bounds last_send and is bounded by the sum of
# the parts over all frames.
tot = lambda k: stages[k]["mean"] * stages[k]["n"]
ind, ls = stages["in_daemon"], stages["last_send"]
check(ind["min"] >= ls["min"] and ind["max"] >= ls["max"], "in_daemon below last_send")
check(tot("last_send") - frames <= tot("in_daemon") <= tot("to_encode") + tot("encode") + tot("last_send") + 3 * frames,
      "in_daemon total %.0f outside its parts" % tot("in_daemon"))
check(stages["read_lex"]["n"] == 0, "read_lex without the device manager's hook")
check(0 <= vals["clock_cost_ns"] < 10000, "clock cost %d ns" % vals["clock_cost_ns"])
print("timing report consistent: %d frames, %d copies" % (frames, vals["copies"]))
EOF

# Off by default: no report, no timing line.
: >"$WORK/daemon.log"
rm -f "$REPORT"
start_daemon --device "sim:smooth,sensors=1,rate=100" --unix "$SOCK" --udp none
wait_for_socket "$SOCK"
out=$($PY unix "$SOCK" --seconds 0.5 --min-poses 20) || fail "unix client without timing: $out"
stop_daemon
[ ! -e "$REPORT" ] || fail "timing report written without TRACKCALD_TIMING"
grep -q "timing:" "$WORK/daemon.log" && fail "timing line logged without TRACKCALD_TIMING"
echo "PASS"

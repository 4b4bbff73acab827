#!/usr/bin/env bash
# tcal-acquire end to end: tcal-sim serve (Flock of Birds emulator, low-warp scene) -> trackcald
# (raw stream) -> tcal-acquire, with tests/e2e/acquire_person.py moving the emulator's true
# sensor pose like the person at the apparatus.
#  1. a 7x5x3 grid in batch mode (one 'redo'); q_correct by the two-rotation procedure (--auto,
#     90-degree turns: the scene's per-placement jitter enters q_correct amplified by about
#     1/(2 sin(angle/2)), 0.3-0.4 deg with 30-degree turns); tcal-build, tcal-eval; level-3
#     median position error against the same pipeline on `tcal-sim grid` grids of the same
#     scene (mean over 5 seeds; one seed alone varies by +-7 %): within 10 %; compare (Table 1)
#     between the acquired and a simulated grid; test points (--auto), killed and resumed once.
#  2. kill test: SIGKILL tcal-acquire at random moments, --resume each time (once with a torn
#     last line added), the final grid has every point and every line accepted before a kill,
#     byte for byte.
. "$(dirname "$0")/daemon_lib.sh"
ACQ=$BIN/tcal-acquire
SIM=$BIN/tcal-sim
SCENE=low-warp
PERSON="python3 $SRC/tests/e2e/acquire_person.py"
[ -x "$ACQ" ] || fail "no $ACQ"

LINK=$WORK/flock
CTL=$WORK/ctl.sock
"$SIM" serve "$SCENE" --protocol flock --rate 1500 --baud 230400 --link "$LINK" --control "$CTL" --seed 3 \
    >"$WORK/serve.out" 2>"$WORK/serve.err" &
EXTRA_PIDS=$!
for _ in $(seq 100); do [ -L "$LINK" ] && [ -S "$CTL" ] && break; sleep 0.05; done
[ -S "$CTL" ] || fail "emulator did not start: $(cat "$WORK/serve.err")"
SOCK=$WORK/t.sock
start_daemon --device "flock:$LINK,sensors=1,fast,baud=230400" --unix "$SOCK" --udp none
wait_for_socket "$SOCK"
wait_for_log "flock .*: streaming: streaming" 10

# Stillness for the emulator's noise (about 0.03 in, 0.13 deg RMS per reading), short window.
STILL="--samples 100 --window 0.06 --max-pos 0.08 --max-angle 0.6"
person() { $PERSON --control "$CTL" --tcal-sim "$SIM" --scene "$SCENE" "$@"; }
jget() { python3 -c "import json,sys; d=json.loads(sys.argv[1]); print(eval(sys.argv[2]))" "$1" "$2"; }

# ---- 1. grid, q_correct, build, eval ----
t0=$(date +%s.%N)
out=$(person --seed 11 --redo-at 5 --log "$WORK/grid.log" -- \
    "$ACQ" grid --unix "$SOCK" --grid 7x5x3 --spacing 4.1 -o "$WORK/acq.csv" $STILL --batch) \
    || fail "grid acquisition: $out"
t1=$(date +%s.%N)
[ "$(jget "$out" 'd["exit"]')" = 0 ] || fail "grid acquisition exit: $out $(tail -3 "$WORK/grid.log")"
[ "$(jget "$out" 'd["accepted"]')" = 106 ] || fail "expected 105 points + 1 redo accepted: $out"
grep -q '^REDO$' "$WORK/grid.log" || fail "redo not seen"
[ -f "$WORK/acq.csv" ] && [ ! -e "$WORK/acq.csv.partial" ] || fail "final grid / journal state wrong"
[ "$(grep -c '^[0-9]' "$WORK/acq.csv")" = 105 ] || fail "final grid does not have 105 rows"
echo "grid 7x5x3 acquired in $(python3 -c "print('%.1f' % ($t1 - $t0))") s"

"$BIN/tcal-build" "$WORK/acq.csv" -o "$WORK/acq1.tcal" >/dev/null 2>"$WORK/build1.err" || fail "tcal-build: $(cat "$WORK/build1.err")"
out=$(person --seed 12 --rot-deg 90 -- "$ACQ" qcorrect --unix "$SOCK" --axis-a 1,0,0 --axis-b 0,1,0 \
    --calibration "$WORK/acq1.tcal" --into "$WORK/acq.csv" $STILL --auto) || fail "qcorrect: $out"
qc=$(jget "$out" 'd["qcorrect"]')
[ "$qc" != None ] || fail "no QCORRECT line: $out"
qtrue=$("$SIM" show "$SCENE" | awk '$1 == "q_correct" { print $2 "," $3 "," $4 "," $5 }')
qerr=$(python3 -c "
import math, sys
a = [float(x) for x in sys.argv[1].split(',')]; b = [float(x) for x in sys.argv[2].split(',')]
n = math.sqrt(sum(x * x for x in b)); d = abs(sum(x * y / n for x, y in zip(a, b)))
print('%.3f' % math.degrees(2 * math.acos(min(1.0, d))))" "$qc" "$qtrue")
echo "q_correct measured $qc, scene $qtrue: $qerr deg apart"
python3 -c "import sys; sys.exit(0 if float(sys.argv[1]) < 0.5 else 1)" "$qerr" || fail "q_correct off by $qerr deg"
grep -q "^# q_correct: $qc\$" "$WORK/acq.csv" || fail "q_correct not written into the grid"
"$BIN/tcal-build" "$WORK/acq.csv" -o "$WORK/acq.tcal" >/dev/null 2>"$WORK/build.err" || fail "tcal-build: $(cat "$WORK/build.err")"

# The same pipeline on simulated grids of the same scene, evaluated on one test set.
"$SIM" test "$SCENE" --points 200 --samples 100 --seed 77 -o "$WORK/simtest.csv"
l3() { "$BIN/tcal-eval" "$1" "$2" --json | python3 -c "
import json, sys; l = json.load(sys.stdin)['levels'][2]
print('%.6f %.6f' % (l['position']['median'], l['orientation_deg']['median']))"; }
ref=""
for seed in 21 22 23 24 25; do
    "$SIM" grid "$SCENE" --samples 100 --seed $seed -o "$WORK/sim$seed.csv"
    "$BIN/tcal-build" "$WORK/sim$seed.csv" -o "$WORK/sim$seed.tcal" >/dev/null
    ref="$ref $(l3 "$WORK/sim$seed.tcal" "$WORK/simtest.csv")"
done
acq=$(l3 "$WORK/acq.tcal" "$WORK/simtest.csv")
verdict=$(python3 -c "
import sys
ref = [float(x) for x in sys.argv[1].split()]; acq = [float(x) for x in sys.argv[2].split()]
pos = ref[0::2]; ang = ref[1::2]
mp = sum(pos) / len(pos); ma = sum(ang) / len(ang)
rel = acq[0] / mp - 1
print('level-3 median position: acquired %.4f in, tcal-sim grid %.4f in (seeds %s), %+.1f %%; '
      'orientation %.3f vs %.3f deg' % (acq[0], mp, ' '.join('%.4f' % p for p in pos), 100 * rel, acq[1], ma))
print('ok' if abs(rel) <= 0.10 else 'bad')" "$ref" "$acq")
echo "$verdict" | head -1
[ "$(echo "$verdict" | tail -1)" = ok ] || fail "level-3 median not within 10 %"

# Table 1: the acquired grid against a simulated one (both: jitter + 100-reading averages).
"$ACQ" compare "$WORK/acq.csv" "$WORK/sim21.csv"
cmp=$("$ACQ" compare "$WORK/acq.csv" "$WORK/sim21.csv" --json)
python3 -c "
import json, sys; d = json.loads(sys.argv[1])
assert d['points'] == 105, d
assert 0.003 < d['position']['median'] < 0.04, d
assert 0.03 < d['angle_deg']['median'] < 0.5, d" "$cmp" || fail "compare out of range: $cmp"
# ... and its statistics against numpy/scipy on the two files
python3 - "$cmp" "$WORK/acq.csv" "$WORK/sim21.csv" <<'PYEOF' || fail "compare differs from the numpy oracle"
import json, sys
import numpy as np
from scipy.spatial.transform import Rotation
d = json.loads(sys.argv[1])
def load(path):
    lines = [l for l in open(path).read().splitlines() if l and not l.startswith("#")]
    cols = lines[0].split(",")
    a = np.array([[float(x) for x in l.split(",")] for l in lines[1:]])
    c = {n: a[:, cols.index(n)] for n in cols}
    o = np.lexsort((c["i"], c["j"], c["k"]))
    return (np.c_[c["x"], c["y"], c["z"]][o], np.c_[c["qx"], c["qy"], c["qz"], c["qw"]][o])
p1, q1 = load(sys.argv[2]); p2, q2 = load(sys.argv[3])
dp = np.linalg.norm(p1 - p2, axis=1)
da = np.degrees((Rotation.from_quat(q1) * Rotation.from_quat(q2).inv()).magnitude())
for name, v in (("position", dp), ("angle_deg", da)):
    want = {"mean": v.mean(), "sd": v.std(ddof=1), "median": np.median(v), "max": v.max()}
    for k, w in want.items():
        assert abs(d[name][k] - w) <= 1e-6 * max(1.0, abs(w)), (name, k, d[name][k], w)
PYEOF

# Test points at random lattice places and orientations, for tcal-eval.
out=$(person --seed 13 -- "$ACQ" test --unix "$SOCK" --points 12 --seed 5 --grid 7x5x3 --spacing 4.1 \
    --orientation random -o "$WORK/acqtest.csv" $STILL --auto) || fail "test acquisition: $out"
[ "$(jget "$out" 'd["exit"]')" = 0 ] || fail "test acquisition exit: $out"
"$BIN/tcal-eval" "$WORK/acq.tcal" "$WORK/acqtest.csv" --json >"$WORK/acqtest.json" || fail "tcal-eval on acquired test points"
python3 -c "
import json; d = json.load(open('$WORK/acqtest.json')); l = d['levels'][2]
print('acquired test points (12): level-3 median %.4f in, %.3f deg' % (l['position']['median'], l['orientation_deg']['median']))
assert d['points'] == 12 and l['position']['median'] < 0.05 and l['orientation_deg']['median'] < 0.5, l"

# Test points survive a kill too: --resume keeps the rows taken (same --seed = same points).
TARGS="--unix $SOCK --points 8 --seed 6 --grid 7x5x3 --spacing 4.1 --orientation random -o $WORK/kt.csv $STILL --auto"
out=$(person --seed 14 --kill-after 0.8 -- "$ACQ" test $TARGS) || fail "test kill run: $out"
if [ "$(jget "$out" 'd["killed"]')" = True ] && [ -f "$WORK/kt.csv.partial" ]; then
    cp "$WORK/kt.csv.partial" "$WORK/ktsnap"
    out=$(person --seed 15 -- "$ACQ" test $TARGS --resume) || fail "test resume: $out"
    [ "$(jget "$out" 'd["exit"]')" = 0 ] || fail "test resume exit: $out"
    python3 -c "
import sys
snap = open(sys.argv[1]).read(); final = open(sys.argv[2]).read()
assert final.startswith(snap[:snap.rfind(chr(10)) + 1]), 'rows taken before the kill changed'
assert sum(1 for l in final.splitlines() if l[:1].isdigit() or l[:1] == '-') == 8" "$WORK/ktsnap" "$WORK/kt.csv" \
        || fail "test file after resume"
    echo "test points: killed after $(grep -c '^[-0-9]' "$WORK/ktsnap") rows, resumed, 8 rows"
else
    echo "test points: the kill came too late or too early ($out); resume not exercised"
fi

# ---- 2. kill test ----
KG=$WORK/kill.csv
KARGS="--grid 4x3x2 --spacing 4.1 --origin 4.1,4.1,0 -o $KG $STILL --auto"
: >"$WORK/accepted.txt"
runs=0
resume=""
final_exit=""
while [ $runs -lt 12 ]; do
    runs=$((runs + 1))
    delay=$(python3 -c "import random; print('%.2f' % random.uniform(0.3, 1.0))")
    [ $runs -ge 6 ] && delay=0   # enough kills: let it finish
    out=$(person --seed $((100 + runs)) --kill-after "$delay" -- "$ACQ" grid --unix "$SOCK" $KARGS $resume) \
        || fail "kill run $runs: $out"
    jget "$out" '"\n".join(d["accepted_ijk"])' | sed '/^$/d' >>"$WORK/accepted.txt"
    if [ "$(jget "$out" 'd["killed"]')" = True ]; then
        if [ ! -f "$KG.partial" ]; then
            # The kill came after the run wrote the grid and removed its journal, before it
            # exited: the grid is complete (checked below like any other ending).
            if [ -f "$KG" ]; then final_exit=0; echo "kill run $runs: landed after completion"; break; fi
            # killed before the journal existed: start again
            [ -z "$resume" ] || fail "killed, and the journal is gone ($out)"
            continue
        fi
        # every point reported ACCEPTED is in the journal
        while read -r i j k; do
            grep -q "^$i,$j,$k," "$KG.partial" || fail "accepted point $i $j $k lost by the kill"
        done <"$WORK/accepted.txt"
        cp "$KG.partial" "$WORK/snap$runs"
        if [ $runs = 2 ]; then
            printf '3,2,1,16.3999,12.3,4.1,17.0' >>"$KG.partial"   # a torn append
        fi
        resume=--resume
        continue
    fi
    final_exit=$(jget "$out" 'd["exit"]')
    break
done
[ "$final_exit" = 0 ] || fail "kill test: the last run did not complete ($out)"
kills=$(ls "$WORK"/snap* 2>/dev/null | wc -l)
[ "$kills" -ge 3 ] || fail "only $kills kills happened"
[ ! -e "$KG.partial" ] || fail "journal left after completion"
[ "$(grep -c '^[0-9]' "$KG")" = 24 ] || fail "kill test grid does not have 24 rows"
"$BIN/tcal-build" "$KG" -o "$WORK/kill.tcal" >/dev/null 2>&1 || fail "tcal-build rejects the resumed grid"
python3 - "$KG" "$WORK"/snap* <<'PYEOF' || fail "a line accepted before a kill changed or vanished"
import sys
final = set(open(sys.argv[1]).read().split("\n"))
for snap in sys.argv[2:]:
    text = open(snap).read()
    complete = text[:text.rfind("\n") + 1]   # a torn last line is not an accepted point
    for line in complete.splitlines():
        if line[:1].isdigit() and line not in final:
            sys.exit("line of %s not in the final grid: %s" % (snap, line))
PYEOF
echo "kill test: $kills SIGKILLs, $runs runs, final grid complete, every accepted line kept"
stop_daemon

# A points file that leaves out points of its box could never complete: refused at once.
{ echo "i,j,k,x_correct,y_correct,z_correct"
  for k in 0 1; do for j in 0 1; do for i in 0 1; do
      [ "$i$j$k" = 101 ] && continue; echo "$i,$j,$k,$i,$j,$k"; done; done; done; } >"$WORK/sparse.csv"
rc=0
"$ACQ" grid --unix "$WORK/none.sock" --points "$WORK/sparse.csv" -o "$WORK/sparse-out.csv" 2>"$WORK/err" || rc=$?
[ "$rc" -eq 1 ] && grep -q "1 of the 2x2x2 box's 8 points are missing (first: i,j,k = 1,0,1)" "$WORK/err" \
    || fail "sparse points file: exit $rc, $(cat "$WORK/err")"
[ ! -e "$WORK/sparse-out.csv.partial" ] || fail "sparse points file left a journal"

# SIGTERM while waiting for the first pose (a daemon that sends none) is "stopped", exit 3.
# (SIGTERM: this script's background jobs start with SIGINT ignored, and it stays ignored.)
python3 - "$WORK/mute.sock" <<'PY' &
import socket, sys, time
s = socket.socket(socket.AF_UNIX); s.bind(sys.argv[1]); s.listen(1)
c, _ = s.accept(); open(sys.argv[1] + ".up", "w").close(); time.sleep(5)
PY
EXTRA_PIDS="$EXTRA_PIDS $!"
for _ in $(seq 100); do [ -S "$WORK/mute.sock" ] && break; sleep 0.05; done
"$ACQ" test --unix "$WORK/mute.sock" --points 3 --grid 2x2x2 --spacing 1 -o "$WORK/mute.csv" 2>"$WORK/err" &
acq=$!
# connected, so past installing its signal handlers (they come first)
for _ in $(seq 200); do [ -e "$WORK/mute.sock.up" ] && break; sleep 0.05; done
sleep 0.1
kill -TERM "$acq"
rc=0; wait "$acq" || rc=$?
[ "$rc" -eq 3 ] && grep -q "stopped before the first pose" "$WORK/err" || fail "SIGTERM before a pose: exit $rc, $(cat "$WORK/err")"
echo "PASS"

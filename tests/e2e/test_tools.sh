#!/bin/bash
# Offline tools end to end: tcal-build -> --info -> tcal-eval -> tcal-apply on a generated
# warped grid. Level 0 passes poses through; other columns pass through untouched (quoted
# ones too); -o replaces the output atomically (complete file, new inode, no temp files
# left); stdin/stdout and -i/-o agree; --help exits 0; unknown options exit 2.
set -u
BIN=${TCAL_BIN:?TCAL_BIN must name the build bin directory}
SRC=${TCAL_SRC:-$(cd "$(dirname "$0")/../.." && pwd)}
GEN="$SRC/tests/e2e/gen_warped_grid.py"
T=$(mktemp -d /tmp/tcal-e2e-tools.XXXXXX)
trap 'rm -rf "$T"' EXIT
fails=0
fail() { echo "FAIL: $*" >&2; fails=$((fails + 1)); }
ok() { echo "ok: $*"; }

python3 "$GEN" --dims 7 5 3 --grid "$T/grid.csv" --test "$T/test.csv" --n 60 --seed 3 || { echo "generator failed"; exit 1; }
python3 "$GEN" --dims 7 5 3 --samples "$T/samples.csv" --n 80 --seed 4 || exit 1

# ---- build ----
out=$("$BIN/tcal-build" "$T/grid.csv" -o "$T/cal.tcal" 2>"$T/err"); rc=$?
[ $rc -eq 0 ] || fail "tcal-build exit $rc: $(cat "$T/err")"
[ -s "$T/cal.tcal" ] || fail "no blob written"
grep -q "7x5x3 points, with orientation" <<<"$out" || fail "build summary lacks the grid: $out"
grep -q "^wrote .*cal.tcal" <<<"$out" || fail "build summary lacks 'wrote'"
[ -s "$T/err" ] && fail "build printed to stderr: $(cat "$T/err")"
leftover=$(find "$T" -name '*.tmp*')
[ -z "$leftover" ] || fail "temporary files left: $leftover"
ok build
# quiet prints nothing
out=$("$BIN/tcal-build" -q "$T/grid.csv" -o "$T/cal2.tcal" 2>&1) || fail "tcal-build -q failed"
[ -z "$out" ] || fail "tcal-build -q printed: $out"

# ---- info: the id is the blob's CRC-32 (computed by python's zlib) ----
info=$("$BIN/tcal-build" --info "$T/cal.tcal") || fail "--info failed"
crc=$(python3 -c 'import sys, zlib; b = open(sys.argv[1], "rb").read(); print("%08x" % (zlib.crc32(b[:-4]) & 0xffffffff))' "$T/cal.tcal")
grep -q "^id  *$crc\$" <<<"$info" || fail "info id is not the CRC $crc: $info"
grep -q "^grid  *7x5x3 (105 points), with orientation" <<<"$info" || fail "info grid line: $info"
grep -q "^units  *in\$" <<<"$info" || fail "info units: $info"
grep -q "^source  *grid.csv" <<<"$info" || fail "info source: $info"
ok info

# ---- eval: text and JSON; the levels improve on this smooth warp ----
"$BIN/tcal-eval" "$T/cal.tcal" "$T/test.csv" >"$T/eval.txt" || fail "tcal-eval failed"
grep -q "60 test points" "$T/eval.txt" || fail "eval text: $(cat "$T/eval.txt")"
"$BIN/tcal-eval" --json "$T/cal.tcal" "$T/test.csv" >"$T/eval.json" || fail "tcal-eval --json failed"
python3 - "$T/eval.json" "$crc" <<'EOF' || fail "eval JSON"
import json, sys
ev = json.load(open(sys.argv[1]))
assert ev["calibration"] == sys.argv[2], ev["calibration"]
assert ev["points"] == 60
m = [lv["position"]["mean"] for lv in ev["levels"]]
o = [lv["orientation_deg"]["mean"] for lv in ev["levels"]]
assert m[2] < m[1] < m[0], m
assert o[2] < o[1] < o[0], o
assert ev["level3"]["applied"] + ev["level3"]["fallback"] + ev["level3"]["not_converged"] >= 60
EOF
ok eval

# ---- apply ----
"$BIN/tcal-apply" "$T/cal.tcal" --level 0 -i "$T/samples.csv" -o "$T/out0.csv" || fail "apply level 0"
"$BIN/tcal-apply" "$T/cal.tcal" -i "$T/samples.csv" -o "$T/out3.csv" || fail "apply level 3"
"$BIN/tcal-apply" "$T/cal.tcal" <"$T/samples.csv" >"$T/out3-stdout.csv" || fail "apply stdin/stdout"
cmp -s "$T/out3.csv" "$T/out3-stdout.csv" || fail "-i/-o and stdin/stdout outputs differ"
for l in 1 2; do
    "$BIN/tcal-apply" "$T/cal.tcal" --level $l -i "$T/samples.csv" -o "$T/out$l.csv" || fail "apply level $l"
done
python3 - "$T" <<'EOF' || fail "apply outputs"
import csv, math, sys
d = sys.argv[1]
def rows(name):
    with open(f"{d}/{name}", newline="") as f:
        r = list(csv.reader(f))
    return r[0], r[1:]
ih, ib = rows("samples.csv")
pose = ["x", "y", "z", "qw", "qx", "qy", "qz"]
for level in range(4):
    oh, ob = rows(f"out{level}.csv")
    # same columns in the same order, then level, region, flags
    assert oh == ih + ["level", "region", "flags"], oh
    assert len(ob) == len(ib)
    for a, b in zip(ib, ob):
        for c in ih:
            if c not in pose:  # pass-through columns, byte for byte after CSV unquoting
                assert a[ih.index(c)] == b[oh.index(c)], (c, a, b)
        assert b[oh.index("region")] in ("grid", "shell", "outside")
        lv = int(b[oh.index("level")])
        assert 0 <= lv <= level
        if level == 0:
            assert lv == 0
            for c in pose:  # pass through (quaternions renormalized: 1e-15)
                x, y = float(a[ih.index(c)]), float(b[oh.index(c)])
                assert (x == y) if c in "xyz" else abs(x - y) < 1e-15, (c, x, y)
        else:
            q = [float(b[oh.index(c)]) for c in pose[3:]]
            assert abs(math.sqrt(sum(v * v for v in q)) - 1) < 1e-12
    regions = {b[oh.index("region")] for b in ob}
    if level == 3:
        assert regions == {"grid", "shell", "outside"}, regions
        assert {b[oh.index("level")] for b in ob} == {"1", "2", "3"}
# the quoted label survived with its comma and quotes
assert any(r[ih.index("label")] == 'sample 0, "quoted"' for r in ib)
EOF
ok apply

# ---- -o replaces atomically: new inode, complete content, no temp files ----
echo "old content" >"$T/replace.csv"
ino_before=$(stat -c %i "$T/replace.csv")
"$BIN/tcal-apply" "$T/cal.tcal" -i "$T/samples.csv" -o "$T/replace.csv" || fail "apply onto an existing file"
ino_after=$(stat -c %i "$T/replace.csv")
[ "$ino_before" != "$ino_after" ] || fail "output rewritten in place, not renamed over"
cmp -s "$T/replace.csv" "$T/out3.csv" || fail "replaced output differs from a fresh one"
[ "$(stat -c %a "$T/replace.csv")" = 644 ] || fail "output mode $(stat -c %a "$T/replace.csv")"
ino_before=$(stat -c %i "$T/cal.tcal")
"$BIN/tcal-build" -q "$T/grid.csv" -o "$T/cal.tcal" || fail "rebuild"
[ "$ino_before" != "$(stat -c %i "$T/cal.tcal")" ] || fail "blob rewritten in place"
leftover=$(find "$T" -name '*.tmp*')
[ -z "$leftover" ] || fail "temporary files left: $leftover"
ok atomic

# ---- options reach the blob; existing level/region/flags columns are replaced ----
"$BIN/tcal-build" -q "$T/grid.csv" -o "$T/opt.tcal" --tets A --no-shell --end natural --solver simplex \
    --max-steps 300 --position trilinear --orientation trilinear || fail "build with options"
info=$("$BIN/tcal-build" --info "$T/opt.tcal")
grep -q "^level 2  *tetrahedrization A, shell off" <<<"$info" || fail "info: tets/shell: $info"
grep -q "^level 3  *natural spline, solver simplex (cap 300), position trilinear, orientation trilinear" <<<"$info" ||
    fail "info: level 3 options: $info"
"$BIN/tcal-eval" --json "$T/opt.tcal" "$T/test.csv" >"$T/opt.json" || fail "eval of the option blob"
python3 -c 'import json,sys; e=json.load(open(sys.argv[1])); assert e["solver"]=="simplex" and e["max_steps"]==300, e' \
    "$T/opt.json" || fail "eval does not use the blob's solver and cap"
"$BIN/tcal-eval" --json --solver newton "$T/opt.tcal" "$T/test.csv" >"$T/opt2.json" || fail "eval --solver"
python3 -c 'import json,sys; e=json.load(open(sys.argv[1])); assert e["solver"]=="newton", e' "$T/opt2.json" ||
    fail "eval --solver newton ignored"
printf 'flags,x,y,z,qw,qx,qy,qz,level\nold,1,2,3,1,0,0,0,old\n' >"$T/has-cols.csv"
"$BIN/tcal-apply" "$T/cal.tcal" -i "$T/has-cols.csv" >"$T/has-cols-out.csv" || fail "apply with level/flags columns"
head -n 1 "$T/has-cols-out.csv" | grep -qx 'flags,x,y,z,qw,qx,qy,qz,level,region' ||
    fail "existing columns not replaced in place: $(head -n 1 "$T/has-cols-out.csv")"
grep -q ',old' "$T/has-cols-out.csv" && fail "old level/flags values kept"
ok options

# ---- a position-only grid; a grid without q_correct warns ----
python3 "$GEN" --dims 4 3 2 --grid "$T/noori.csv" --no-orientation || fail "generator"
"$BIN/tcal-build" -q "$T/noori.csv" -o "$T/noori.tcal" || fail "build position-only"
"$BIN/tcal-build" --info "$T/noori.tcal" | grep -q "position only" || fail "info: position only"
"$BIN/tcal-eval" --json "$T/noori.tcal" "$T/test.csv" >"$T/noori.json" || fail "eval position-only"
python3 -c 'import json,sys; e=json.load(open(sys.argv[1])); assert all("orientation_deg" not in l for l in e["levels"]), e' \
    "$T/noori.json" || fail "orientation statistics for a position-only calibration"
"$BIN/tcal-apply" "$T/noori.tcal" -i "$T/samples.csv" -o "$T/noori-out.csv" || fail "apply position-only"
python3 - "$T/noori-out.csv" <<'EOF2' || fail "position-only apply flags"
import csv, sys
rows = list(csv.reader(open(sys.argv[1], newline="")))
h = rows[0]
assert all(int(r[h.index("flags")]) & 8 for r in rows[1:])  # TC_FLAG_NO_ORIENTATION
EOF2
python3 "$GEN" --dims 4 3 2 --grid "$T/noqc.csv" --no-q-correct || fail "generator"
"$BIN/tcal-build" "$T/noqc.csv" -o "$T/noqc.tcal" --rigid simplex >/dev/null 2>"$T/err" ||
    fail "build without q_correct"
grep -q "warning: .*q_correct" "$T/err" || fail "no warning for a missing q_correct: $(cat "$T/err")"
"$BIN/tcal-build" --info "$T/noqc.tcal" | grep -q "^level 1  *simplex;" || fail "info: rigid method simplex"
ok position-only

# ---- a failed write to standard output is an error ----
if [ -w /dev/full ]; then
    "$BIN/tcal-apply" "$T/cal.tcal" -i "$T/samples.csv" >/dev/full 2>"$T/err"; rc=$?
    [ $rc -eq 1 ] && grep -q "write error" "$T/err" || fail "tcal-apply to a full disk: exit $rc $(cat "$T/err")"
    "$BIN/tcal-eval" --json "$T/cal.tcal" "$T/test.csv" >/dev/full 2>/dev/null; rc=$?
    [ $rc -eq 1 ] || fail "tcal-eval to a full disk: exit $rc"
    "$BIN/tcal-build" --info "$T/cal.tcal" >/dev/full 2>/dev/null; rc=$?
    [ $rc -eq 1 ] || fail "tcal-build --info to a full disk: exit $rc"
    ok full-disk
fi

# ---- hostile and odd inputs ----
cp "$T/grid.csv" "$T/grid-copy.csv"
"$BIN/tcal-build" "$T/grid.csv" -o "$T/grid.csv" >/dev/null 2>"$T/err"; rc=$?
[ $rc -eq 2 ] && grep -q "is the grid file itself" "$T/err" || fail "-o onto the grid: exit $rc $(cat "$T/err")"
cmp -s "$T/grid.csv" "$T/grid-copy.csv" || fail "-o onto the grid changed the grid"
printf 'x,y,z,qw,qx,qy,qz\n1.79e308,1,1,1,0,0,0\n' >"$T/huge.csv"
"$BIN/tcal-apply" "$T/cal.tcal" -i "$T/huge.csv" >/dev/null 2>"$T/err"; rc=$?
[ $rc -eq 1 ] && grep -q "huge.csv:2: column 'x'.*beyond" "$T/err" || fail "huge coordinate: exit $rc $(cat "$T/err")"
printf 'x,y,z,qw,qx,qy,qz\n0x1p3,1,1,1,0,0,0\n' >"$T/hex.csv"
"$BIN/tcal-apply" "$T/cal.tcal" -i "$T/hex.csv" >/dev/null 2>"$T/err"; rc=$?
[ $rc -eq 1 ] && grep -q "hex.csv:2:" "$T/err" || fail "hex float accepted: exit $rc"
sed "s/^# units: in$/# units: mm/" "$T/test.csv" >"$T/test-mm.csv"
"$BIN/tcal-eval" "$T/cal.tcal" "$T/test-mm.csv" >/dev/null 2>"$T/err"; rc=$?
[ $rc -eq 1 ] && grep -q "units 'mm' differ from the calibration's 'in'" "$T/err" || fail "units mismatch: exit $rc $(cat "$T/err")"
sed "s/^# units: in$/# units: furlong/" "$T/test.csv" >"$T/test-fur.csv"
"$BIN/tcal-eval" "$T/cal.tcal" "$T/test-fur.csv" >/dev/null 2>"$T/err"; rc=$?
[ $rc -eq 1 ] && grep -q "test-fur.csv:1: units: expected" "$T/err" || fail "unknown units: exit $rc $(cat "$T/err")"
# a UTF-8 byte-order mark and CR-only line ends (spreadsheets, old Macs) are read like the plain file
printf '\xef\xbb\xbf' >"$T/test-bom.csv"; cat "$T/test.csv" >>"$T/test-bom.csv"
tr '\n' '\r' <"$T/test.csv" >"$T/test-cr.csv"
"$BIN/tcal-eval" --json "$T/cal.tcal" "$T/test.csv" >"$T/e0.json"
for v in bom cr; do
    "$BIN/tcal-eval" --json "$T/cal.tcal" "$T/test-$v.csv" >"$T/e-$v.json" 2>"$T/err" || fail "$v file refused: $(cat "$T/err")"
    cmp -s "$T/e0.json" "$T/e-$v.json" || fail "$v file evaluates differently"
done
# level 0 passes the input's own digits; levels 0 and 1 still say where the sample is
"$BIN/tcal-apply" "$T/cal.tcal" --level 0 -i "$T/samples.csv" >"$T/l0.csv" || fail "level 0"
python3 - "$T/samples.csv" "$T/l0.csv" <<'PY' || fail "level 0 changed the digits or reports no region"
import csv, sys
a = list(csv.DictReader(open(sys.argv[1]))); b = list(csv.DictReader(open(sys.argv[2])))
assert len(a) == len(b)
for r, s in zip(a, b):
    for k in ("x", "y", "z", "qw", "qx", "qy", "qz"):
        assert r[k] == s[k], (k, r[k], s[k])
assert any(s["region"] == "grid" for s in b), "no sample reported in the grid at level 0"
PY
grep -q "(cap 20)" <<<"$("$BIN/tcal-build" --info "$T/cal.tcal")" || fail "--info does not show the effective Newton cap"
# -o onto a device or FIFO writes through it: renaming over it would replace the node itself
mkfifo "$T/fifo"
cat "$T/fifo" >"$T/fifo.out" &
"$BIN/tcal-apply" "$T/cal.tcal" -i "$T/samples.csv" -o "$T/fifo" 2>"$T/err" || fail "-o FIFO: $(cat "$T/err")"
wait
[ -p "$T/fifo" ] || fail "-o FIFO replaced the FIFO with a file"
[ "$(wc -l <"$T/fifo.out")" -eq "$(wc -l <"$T/samples.csv")" ] || fail "-o FIFO: output did not come through"
ok hostile-inputs

# ---- a recording larger than memory wants: corrected in pieces, same rows, bounded RSS ----
# 36 MB of samples (the 80 above, 3000 times) goes through in 4 MiB pieces: the output is the
# small file's output repeated, peak RSS stays far below what holding it would take, and a bad
# row deep inside is reported at its own line with nothing written.
"$BIN/tcal-apply" "$T/cal.tcal" -i "$T/samples.csv" -o "$T/small.out" || fail "small apply"
python3 - "$T" "$BIN/tcal-apply" <<'PY' || fail "streaming apply"
import os, resource, subprocess, sys
t, apply_ = sys.argv[1], sys.argv[2]
lines = open(os.path.join(t, "samples.csv")).read().splitlines(True)
head, body = lines[0], lines[1:]
with open(os.path.join(t, "big.csv"), "w") as f:
    f.write(head)
    for _ in range(3000):
        f.writelines(body)
size = os.path.getsize(os.path.join(t, "big.csv"))
# In the sanitizer build ASan's quarantine keeps freed memory (256 MB by default): keep it
# small so the peak RSS measures the program (other builds ignore the variable).
env = dict(os.environ)
env["ASAN_OPTIONS"] = ":".join(x for x in (os.environ.get("ASAN_OPTIONS", ""),
                                           "quarantine_size_mb=4:thread_local_quarantine_size_kb=64") if x)
subprocess.run([apply_, os.path.join(t, "cal.tcal"), "-i", os.path.join(t, "big.csv"), "-o",
                os.path.join(t, "big.out")], check=True, env=env)
rss_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
small = open(os.path.join(t, "small.out")).read().splitlines(True)
want = small[0] + "".join(small[1:]) * 3000
got = open(os.path.join(t, "big.out")).read()
assert got == want, "streamed output differs from the small file's, repeated"
assert size > 30e6 and rss_mb < 100, "input %.1f MB, peak RSS %.0f MB" % (size / 1e6, rss_mb)
# a bad number on line 200001 (past the first pieces): named there, no output file
bad = body * 3000
row = 200001 - 2
bad[row] = "0.0,abc," + bad[row].split(",", 2)[2]
with open(os.path.join(t, "bad.csv"), "w") as f:
    f.write(head)
    f.writelines(bad)
r = subprocess.run([apply_, os.path.join(t, "cal.tcal"), "-i", os.path.join(t, "bad.csv"), "-o",
                    os.path.join(t, "bad.out")], capture_output=True, text=True)
assert r.returncode == 1 and "bad.csv:200001: column 'qw'" in r.stderr, (r.returncode, r.stderr)
assert not os.path.exists(os.path.join(t, "bad.out")), "a refused input left an output file"
assert not [n for n in os.listdir(t) if ".tmp" in n], "temporary file left"
# interrupted while writing -o: the temporary file goes, no output appears
import signal, time
def started(prefix):  # the temporary output exists: the run is under way
    for _ in range(500):
        if [n for n in os.listdir(t) if n.startswith(prefix + ".tmp")] or p.poll() is not None:
            return
        time.sleep(0.01)
p = subprocess.Popen([apply_, os.path.join(t, "cal.tcal"), "-i", os.path.join(t, "big.csv"), "-o",
                      os.path.join(t, "sig.out")])
started("sig.out")
p.send_signal(signal.SIGINT)
assert p.wait() == -signal.SIGINT, "tcal-apply did not die of SIGINT"
assert not [n for n in os.listdir(t) if n.startswith("sig.out")], "SIGINT left %s" % os.listdir(t)
# a signal the caller ignores (nohup, a background job) stays ignored: the run completes
p = subprocess.Popen([apply_, os.path.join(t, "cal.tcal"), "-i", os.path.join(t, "big.csv"), "-o",
                      os.path.join(t, "hup.out")], preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN))
started("hup.out")
assert p.poll() is None, "finished before the signal: nothing tested"
p.send_signal(signal.SIGHUP)
assert p.wait() == 0, "tcal-apply with SIGHUP ignored exited %d" % p.returncode
assert open(os.path.join(t, "hup.out")).read() == want, "ignored SIGHUP: output incomplete"
os.unlink(os.path.join(t, "hup.out"))
print("ok: streaming: %.1f MB in, peak RSS %.0f MB" % (size / 1e6, rss_mb))
PY
rm -f "$T/big.csv" "$T/big.out" "$T/bad.csv"
ok streaming

# -o through a symlink replaces the file it points at and keeps the link; -o /dev/stdout with
# stdout redirected to a file fills that file (and appends with >>); -o - is standard output.
echo old >"$T/target.csv"
ln -s target.csv "$T/link.csv"
"$BIN/tcal-apply" "$T/cal.tcal" -i "$T/samples.csv" -o "$T/link.csv" || fail "-o through a symlink"
[ -L "$T/link.csv" ] || fail "-o replaced the symlink itself"
cmp -s "$T/target.csv" "$T/small.out" || fail "-o through a symlink: the target does not hold the output"
"$BIN/tcal-apply" "$T/cal.tcal" -i "$T/samples.csv" -o /dev/stdout >"$T/redir.csv" || fail "-o /dev/stdout"
cmp -s "$T/redir.csv" "$T/small.out" || fail "-o /dev/stdout into a redirected file"
# /dev/stdout and /dev/fd/N are the descriptors themselves: ">>" appends, nothing is replaced.
echo "# kept" >"$T/log.csv"
"$BIN/tcal-apply" "$T/cal.tcal" -i "$T/samples.csv" -o /dev/stdout >>"$T/log.csv" || fail "-o /dev/stdout >>"
{ echo "# kept"; cat "$T/small.out"; } | cmp -s - "$T/log.csv" || fail "-o /dev/stdout >> did not append"
"$BIN/tcal-apply" "$T/cal.tcal" -i "$T/samples.csv" -o /dev/fd/7 7>>"$T/log.csv" || fail "-o /dev/fd/7"
{ echo "# kept"; cat "$T/small.out" "$T/small.out"; } | cmp -s - "$T/log.csv" || fail "-o /dev/fd/7 did not append"
"$BIN/tcal-apply" "$T/cal.tcal" -i "$T/samples.csv" -o /dev/fd/9 2>"$T/err" && fail "-o to a closed descriptor"
grep -q "/dev/fd/9: Bad file descriptor" "$T/err" || fail "closed descriptor: $(cat "$T/err")"
(cd "$T" && "$BIN/tcal-apply" cal.tcal -i samples.csv -o - >"$T/dash.csv") || fail "-o -"
cmp -s "$T/dash.csv" "$T/small.out" && [ ! -e "$T/-" ] || fail "-o - is not standard output"
ok output-targets

# A result that cannot be written to standard output is an error in every mode of tcal-eval.
for mode in "" "--compare" "--dump levels"; do
    # shellcheck disable=SC2086
    "$BIN/tcal-eval" $mode "$T/cal.tcal" "$T/test.csv" >/dev/full 2>"$T/err"; rc=$?
    [ $rc -eq 1 ] && grep -q "write error on standard output" "$T/err" || fail "tcal-eval $mode >/dev/full: exit $rc"
done
"$BIN/tcal-eval" --dump-grid "$T/cal.tcal" >/dev/full 2>"$T/err"; rc=$?
[ $rc -eq 1 ] || fail "tcal-eval --dump-grid >/dev/full: exit $rc"
ok eval-output-errors

# ---- usage ----
for t in tcal-build tcal-eval tcal-apply; do
    out=$("$BIN/$t" --help 2>/dev/null); rc=$?
    [ $rc -eq 0 ] || fail "$t --help exit $rc"
    grep -q "^usage: $t" <<<"$out" || fail "$t --help prints no usage on stdout"
    "$BIN/$t" --no-such-option >/dev/null 2>"$T/err"; rc=$?
    [ $rc -eq 2 ] || fail "$t unknown option exit $rc (expected 2)"
    [ -s "$T/err" ] || fail "$t unknown option: nothing on stderr"
    "$BIN/$t" >/dev/null 2>&1; rc=$?
    [ $rc -eq 2 ] || fail "$t without arguments exit $rc (expected 2)"
done
"$BIN/tcal-apply" "$T/cal.tcal" --level 4 -i "$T/samples.csv" >/dev/null 2>&1; rc=$?
[ $rc -eq 2 ] || fail "tcal-apply --level 4 exit $rc"
"$BIN/tcal-build" "$T/grid.csv" -o "$T/x.tcal" --tets C >/dev/null 2>&1; rc=$?
[ $rc -eq 2 ] || fail "tcal-build --tets C exit $rc"
[ -e "$T/x.tcal" ] && fail "usage error still wrote a blob"
"$BIN/tcal-build" -q "$T/grid.csv" -o "$T/x.tcal" --max-steps 0 || fail "tcal-build --max-steps 0 (the default) refused"
"$BIN/tcal-build" --info "$T/x.tcal" | grep -q "^id " || fail "--max-steps 0 blob unreadable"
rm -f "$T/x.tcal"
"$BIN/tcal-eval" --max-steps 0 "$T/cal.tcal" "$T/test.csv" >/dev/null 2>&1; rc=$?
[ $rc -eq 2 ] || fail "tcal-eval --max-steps 0 exit $rc"
# An empty value (an unset variable in a script) is a usage error naming the option, in every
# tool, for both spellings; nothing is written.
while IFS='|' read -r t sub opt rest; do
    for form in sep eq; do
        if [ $form = sep ]; then set -- "$opt" ""; else set -- "$opt="; fi
        [ "${opt#--}" = "$opt" ] && [ $form = eq ] && continue # -o= is not a spelling
        # shellcheck disable=SC2086
        (cd "$T" && timeout 10 "$BIN/$t" $sub "$@" $rest) >/dev/null 2>"$T/err"; rc=$?
        [ $rc -eq 2 ] && grep -q -- "${opt}: empty value" "$T/err" \
            || fail "$t $sub $opt '' ($form): exit $rc, $(cat "$T/err")"
    done
done <<EOF2
tcal-build||--output|grid.csv
tcal-build||--tets|grid.csv -o x.tcal
tcal-eval||--report|cal.tcal test.csv
tcal-apply||-o|cal.tcal -i samples.csv
tcal-listen||--unix|
tcal-listen||--udp|
tcal-sim|grid|--output|clean
tcal-sim|serve|--link|clean
tcal-acquire|grid|--unix|
EOF2
[ -e "$T/x.tcal" ] && fail "an empty value still wrote a blob"
ok usage

if [ $fails -ne 0 ]; then
    echo "$fails failure(s)"
    exit 1
fi
echo "all tool tests passed"

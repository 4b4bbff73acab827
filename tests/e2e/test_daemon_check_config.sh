#!/usr/bin/env bash
# trackcald --check-config: the shipped example and a good file pass (exit 0); bad files fail
# (exit 1) with "file:line: ..." on stderr; command-line overrides are checked too.
. "$(dirname "$0")/daemon_lib.sh"
"$BIN/trackcald" --check-config --config "$SRC/etc/trackcald.conf" >"$WORK/out" || fail "shipped config rejected"
grep -q "OK" "$WORK/out" || fail "no OK line"

cat >"$WORK/good.conf" <<CONF
device = fastrak:/dev/ttyUSB0,stations=2
[calibration]
level = 2
[udp]
listen = 127.0.0.1:4000
CONF
"$BIN/trackcald" --check-config --config "$WORK/good.conf" >"$WORK/out" || fail "good config rejected"
grep -q "fastrak:/dev/ttyUSB0,stations=2" "$WORK/out" || fail "device not reported: $(cat "$WORK/out")"

check_bad() { # FILE-CONTENT EXPECTED-STDERR-REGEX
    printf '%s\n' "$1" >"$WORK/bad.conf"
    rc=0
    "$BIN/trackcald" --check-config --config "$WORK/bad.conf" >/dev/null 2>"$WORK/err" || rc=$?
    [ "$rc" -eq 1 ] || fail "bad config '$1' gave exit $rc"
    grep -Eq "$2" "$WORK/err" || fail "bad config '$1': message '$(cat "$WORK/err")' does not match '$2'"
}
check_bad $'# x\n[device]\nwatchdog = 100' "bad.conf:3: watchdog: expected a number 0.1..60"
check_bad $'[unix]\n\nmax_clients = many' "bad.conf:3: max_clients: expected an integer"
check_bad $'[nosuch]' "bad.conf:1: unknown section"
check_bad $'level = 7' "bad.conf:1: level: expected a calibration level 0..3"
check_bad $'device = flock:/dev/ttyS0,sensors=20' "bad.conf:1: device: sensors: expected 1..14"

rc=0
"$BIN/trackcald" --check-config --config "$WORK/nonexistent.conf" 2>"$WORK/err" || rc=$?
[ "$rc" -eq 1 ] && grep -q "nonexistent.conf" "$WORK/err" || fail "missing explicit config not reported"
rc=0
"$BIN/trackcald" --check-config --config "$WORK/good.conf" --level 9 2>"$WORK/err" || rc=$?
[ "$rc" -eq 1 ] && grep -q -- "--level" "$WORK/err" || fail "bad --level accepted"
rc=0
"$BIN/trackcald" --check-config --config "$WORK/good.conf" --device sim: 2>"$WORK/err" || rc=$?
[ "$rc" -eq 1 ] && grep -q -- "--device" "$WORK/err" || fail "bad --device accepted"
# The calibration file is loaded too: a good blob is reported with its id, a corrupt one fails.
if [ -x "$BIN/tcal-sim" ] && [ -x "$BIN/tcal-build" ]; then
    "$BIN/tcal-sim" grid clean --samples 3 -o "$WORK/g.csv"
    "$BIN/tcal-build" -q "$WORK/g.csv" -o "$WORK/c.tcal"
    id=$("$BIN/tcal-build" --info "$WORK/c.tcal" | awk '$1 == "id" {print $2}')
    "$BIN/trackcald" --check-config --config "$WORK/good.conf" --calibration "$WORK/c.tcal" >"$WORK/out" \
        || fail "good calibration rejected"
    grep -q "id $id" "$WORK/out" || fail "calibration id not reported: $(cat "$WORK/out")"
    head -c 5000 "$WORK/c.tcal" >"$WORK/bad.tcal"
    rc=0
    "$BIN/trackcald" --check-config --config "$WORK/good.conf" --calibration "$WORK/bad.tcal" >/dev/null 2>"$WORK/err" || rc=$?
    [ "$rc" -eq 1 ] && grep -q "bad.tcal" "$WORK/err" || fail "truncated calibration accepted: $(cat "$WORK/err")"
fi
rc=0
"$BIN/trackcald" --bogus 2>/dev/null || rc=$?
[ "$rc" -eq 2 ] || fail "unknown option gave exit $rc, wanted 2"
echo "PASS"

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

# check_fails WHAT EXPECTED-STDERR-REGEX ARGS...: exit 1, exactly one line on stderr matching the
# regex, and nothing on stdout (no "OK" for a configuration that cannot start).
check_fails() {
    what=$1 re=$2
    shift 2
    rc=0
    "$BIN/trackcald" --check-config "$@" >"$WORK/out" 2>"$WORK/err" || rc=$?
    [ "$rc" -eq 1 ] || fail "$what gave exit $rc: $(cat "$WORK/err")"
    [ ! -s "$WORK/out" ] || fail "$what: stdout not empty: $(cat "$WORK/out")"
    [ "$(wc -l <"$WORK/err")" -eq 1 ] || fail "$what: wanted one line on stderr, got: $(cat "$WORK/err")"
    grep -Eq "$re" "$WORK/err" || fail "$what: message '$(cat "$WORK/err")' does not match '$re'"
}
check_bad() { # FILE-CONTENT EXPECTED-STDERR-REGEX
    printf '%s\n' "$1" >"$WORK/bad.conf"
    check_fails "bad config '$1'" "$2" --config "$WORK/bad.conf"
}
# A directory is not an empty file: it fails, it does not start on the defaults.
check_fails "--config DIR" "$WORK: Is a directory" --config "$WORK"
# low_latency takes yes or no.
check_bad $'device = fastrak:/dev/ttyUSB0,low_latency=maybe' "bad.conf:1: device: low_latency: expected yes or no"
check_bad $'# x\n[device]\nwatchdog = 100' "bad.conf:3: watchdog: expected a number 0.1..60"
check_bad $'[unix]\n\nmax_clients = many' "bad.conf:3: max_clients: expected an integer"
check_bad $'[nosuch]' "bad.conf:1: unknown section"
check_bad $'level = 7' "bad.conf:1: level: expected a calibration level 0..3"
check_bad $'device = flock:/dev/ttyS0,sensors=20' "bad.conf:1: device: sensors: expected 1..14"
# Rules between keys point at the later key's line.
check_bad $'[device]\nreopen_min = 5\nreopen_max = 1' "bad.conf:3: reopen_max: expected at least reopen_min"
check_bad $'[unix]\nsocket = none\n[udp]\nlisten = none' "bad.conf:4: listen: expected at least one output"
check_bad $'vrpn = 3883\nigtl = 3883' "bad.conf:2: igtl: expected a port other than vrpn's"
check_bad $'[vrpn]\nvrpn = 3884' "bad.conf:2: vrpn: expected a UDP port other than udp listen's"
check_bad "socket = /tmp/$(printf 'x%.0s' $(seq 120))" "bad.conf:1: socket: expected a path shorter than 108"
# Rules between keys are checked after the command line: an override can resolve a clash the
# file has (vrpn on udp listen's port, then --udp elsewhere) or make one (still file:line).
printf '[vrpn]\nvrpn = 3884\n' >"$WORK/clash.conf"
"$BIN/trackcald" --check-config --config "$WORK/clash.conf" --udp none >"$WORK/out" 2>"$WORK/err" \
    || fail "--udp none did not resolve the file's port clash: $(cat "$WORK/err")"
"$BIN/trackcald" --check-config --config "$WORK/clash.conf" --udp 127.0.0.1:4100 >"$WORK/out" 2>"$WORK/err" \
    || fail "--udp 127.0.0.1:4100 did not resolve the file's port clash: $(cat "$WORK/err")"
check_fails "clash made by --udp" "good.conf:5: listen: expected a UDP port other than vrpn's" \
    --config "$WORK/good.conf" --vrpn 4000
check_fails "clash between two overrides" "^trackcald: command line: vrpn and igtl both on port 4200" \
    --config "$WORK/good.conf" --vrpn 4200 --igtl 4200
# ...also when the file has lines for those keys: the command line replaced them.
printf '[udp]\nlisten = 127.0.0.1:3885\n[vrpn]\nvrpn = none\n' >"$WORK/over.conf"
check_fails "override clash over file keys" "^trackcald: command line: vrpn and udp listen both on UDP port 3884" \
    --config "$WORK/over.conf" --vrpn 3884 --udp 127.0.0.1:3884

# A sim: device's scene is loaded as at start: an unknown one fails, naming it.
check_fails "unknown sim scene" "sim:nosuch: .*nosuch" --config "$WORK/good.conf" --device sim:nosuch
printf 'sphere oops\n' >"$WORK/bad.scene"
check_fails "bad scene file" "bad.scene:1: " --config "$WORK/good.conf" --device "sim:$WORK/bad.scene"
"$BIN/trackcald" --check-config --config "$WORK/good.conf" --device sim:high-warp >"$WORK/out" \
    || fail "bundled scene high-warp rejected"
check_fails "missing calibration" "nosuch.tcal: No such file" --config "$WORK/good.conf" \
    --calibration "$WORK/nosuch.tcal"
# The real start agrees: the same device fails there too.
rc=0
timeout 10 "$BIN/trackcald" --config "$WORK/good.conf" --device sim:nosuch --unix "$WORK/s.sock" \
    --udp none 2>"$WORK/err" || rc=$?
[ "$rc" -eq 1 ] && grep -q "nosuch" "$WORK/err" || fail "daemon with sim:nosuch: exit $rc, $(cat "$WORK/err")"

# Disabled outputs print as "none".
"$BIN/trackcald" --check-config --config "$WORK/good.conf" --udp none --unix "$WORK/s.sock" >"$WORK/out" \
    || fail "--udp none rejected"
grep -qx "  udp none" "$WORK/out" || fail "udp none not reported: $(cat "$WORK/out")"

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
    check_fails "truncated calibration" "bad.tcal: " --config "$WORK/good.conf" --calibration "$WORK/bad.tcal"
fi
# An empty value is a usage error (an unset variable), not "none"; "none" still disables.
for opt in --unix --udp --vrpn --igtl --calibration --device --config --level; do
    for form in sep eq; do
        rc=0
        if [ $form = sep ]; then
            "$BIN/trackcald" --check-config --config "$WORK/good.conf" "$opt" "" >/dev/null 2>"$WORK/err" || rc=$?
        else
            "$BIN/trackcald" --check-config --config "$WORK/good.conf" "$opt=" >/dev/null 2>"$WORK/err" || rc=$?
        fi
        [ "$rc" -eq 2 ] && grep -q -- "$opt: empty value" "$WORK/err" \
            || fail "empty $opt ($form) gave exit $rc: $(cat "$WORK/err")"
    done
done
"$BIN/trackcald" --check-config --config "$WORK/good.conf" --unix none >"$WORK/out" || fail "--unix none rejected"
grep -qx "  unix none" "$WORK/out" || fail "--unix none not reported: $(cat "$WORK/out")"
# Every option the parser in main.c knows is in --help and in trackcald(8).
"$BIN/trackcald" --help >"$WORK/help" || fail "--help failed"
for opt in $(grep -o '"--*[a-z][a-z-]*"' "$SRC/src/daemon/main.c" | tr -d '"' | sort -u); do
    grep -Eq -- "(^|[ ,])$opt([ ,=]|\$)" "$WORK/help" || fail "$opt missing in --help"
    grep -q -- "$(printf '%s' "$opt" | sed 's/-/\\\\-/g')" "$SRC/man/trackcald.8" || fail "$opt missing in trackcald.8"
done
rc=0
"$BIN/trackcald" --bogus 2>/dev/null || rc=$?
[ "$rc" -eq 2 ] || fail "unknown option gave exit $rc, wanted 2"
echo "PASS"

#!/usr/bin/env bash
# etc/trackcald.service: systemd-analyze verifies the hardening rates <= 2.0 ("OK"), and the
# unit keeps what the daemon relies on (Type=notify, watchdog, unprivileged, runtime dir).
# systemd-analyze comes with Debian's "systemd" package (scripts/deps --test); without it: FAIL.
set -eu
SRC=${TCAL_SRC:?TCAL_SRC not set}
UNIT=$SRC/etc/trackcald.service
fail() { echo "FAIL: $*" >&2; exit 1; }
for line in "Type=notify" "WatchdogSec=" "RuntimeDirectory=trackcald" "ExecReload=" "NoNewPrivileges=yes"; do
    grep -q "^$line" "$UNIT" || fail "$UNIT lacks $line"
done
grep -Eq "^(DynamicUser=yes|User=)" "$UNIT" || fail "$UNIT runs as root"
# The exposure score is the point of this test: without systemd-analyze it fails, it does not pass
# on the static checks alone.
command -v systemd-analyze >/dev/null 2>&1 ||
    fail "systemd-analyze not installed (Debian package systemd; scripts/deps --test installs it)"
out=$(systemd-analyze security --offline=true --no-pager "$UNIT" 2>&1) || true
score=$(printf '%s\n' "$out" | sed -n 's/.*Overall exposure level for trackcald.service: \([0-9.]*\).*/\1/p')
[ -n "$score" ] || fail "no score from systemd-analyze: $out"
echo "exposure $score"
awk -v s="$score" 'BEGIN { exit !(s <= 2.0) }' || fail "exposure $score > 2.0"
echo "PASS"

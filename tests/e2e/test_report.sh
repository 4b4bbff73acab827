#!/bin/bash
# tcal-eval --report: the page is self-contained (no scripts, no external references),
# structurally complete (every figure and table), renders in headless Chromium to a
# non-blank image, and the console reports no errors. Chromium is installed from Debian if
# missing (needs root); without it the test FAILS, it does not skip.
set -euo pipefail
BIN=${TCAL_BIN:?TCAL_BIN not set}
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }

CHROMIUM=$(command -v chromium || command -v chromium-browser || true)
if [ -z "$CHROMIUM" ]; then
    if [ "$(id -u)" -ne 0 ]; then
        fail "chromium is not installed and we are not root to install it (apt-get install chromium)"
    fi
    echo "installing chromium (Debian package)..." >&2
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium >"$W/apt.log" 2>&1 ||
        { tail -5 "$W/apt.log" >&2; fail "apt-get install chromium failed"; }
    CHROMIUM=$(command -v chromium) || fail "chromium still not found after installing"
fi

"$BIN/tcal-sim" grid low-warp --samples 50 --seed 5 -o "$W/g.csv"
"$BIN/tcal-sim" test low-warp --samples 50 --seed 1005 --points 80 -o "$W/t.csv"
"$BIN/tcal-build" "$W/g.csv" -o "$W/c.tcal" -q --models all --bake 2
"$BIN/tcal-eval" "$W/c.tcal" "$W/t.csv" --report "$W/rep" >"$W/out.txt"
grep -q "report: $W/rep/index.html" "$W/out.txt" || fail "no report line in the output"
H="$W/rep/index.html"
[ -s "$H" ] || fail "no index.html"

# Self-contained: no scripts, no external URLs or resources.
! grep -qi "<script" "$H" || fail "the report has a script"
! grep -Eqi '(src|href)="(https?:)?//' "$H" || fail "the report references an external resource"
! grep -Eqi '<(link|img|iframe)' "$H" || fail "the report loads separate resources"

# Structure: through the browser's own parser (--dump-dom), then counted.
PROFILE=$(mktemp -d -p "$W")
FLAGS=(--headless --no-sandbox --disable-gpu --disable-background-networking --disable-component-update
       --disable-sync --no-first-run --user-data-dir="$PROFILE")
timeout 60 "$CHROMIUM" "${FLAGS[@]}" --dump-dom "file://$H" >"$W/dom.html" 2>"$W/dom.err" ||
    fail "chromium --dump-dom failed: $(tail -3 "$W/dom.err")"
python3 - "$W/dom.html" <<'PY' || fail "report structure"
import sys
from html.parser import HTMLParser
class P(HTMLParser):
    def __init__(self):
        super().__init__(); self.count = {}; self.text = []
    def handle_starttag(self, tag, attrs):
        self.count[tag] = self.count.get(tag, 0) + 1
    def handle_data(self, d):
        self.text.append(d)
p = P(); p.feed(open(sys.argv[1]).read())
text = " ".join(p.text)
need = {"svg": 3 + 3 + 2 + 2, "table": 2, "polyline": 50, "circle": 100}
bad = [(t, p.count.get(t, 0), n) for t, n in need.items() if p.count.get(t, 0) < n]
for phrase in ["Figure 5", "Figure 6", "Figure 7", "CDF of position error", "rbf-mq", "baked", "curvgrid", "level-1"]:
    if phrase not in text:
        bad.append((phrase, 0, 1))
if bad:
    print("missing:", bad); sys.exit(1)
PY

# Render: a screenshot that is not blank, and no console errors.
PROFILE2=$(mktemp -d -p "$W")
FLAGS[${#FLAGS[@]}-1]=--user-data-dir="$PROFILE2"
( cd "$W" && timeout 90 "$CHROMIUM" "${FLAGS[@]}" --enable-logging=stderr --v=0 --screenshot="$W/out.png" \
      --window-size=1400,3000 "file://$H" >"$W/chr.log" 2>&1 ) || fail "chromium --screenshot failed: $(tail -3 "$W/chr.log")"
[ -s "$W/out.png" ] || fail "no screenshot"
if grep -E "Uncaught|ERROR:CONSOLE|CONSOLE\(" "$W/chr.log"; then fail "console errors while rendering"; fi
python3 - "$W/out.png" <<'PY' || fail "the screenshot looks blank"
import sys, zlib, struct
import numpy as np
# Minimal PNG decoder (8-bit RGB/RGBA, non-interlaced: what Chromium writes); None/Sub/Up
# rows in numpy, Average/Paeth rows pixel by pixel.
data = open(sys.argv[1], "rb").read()
assert data[:8] == b"\x89PNG\r\n\x1a\n"
pos, idat = 8, b""
while pos < len(data):
    n, typ = struct.unpack(">I4s", data[pos:pos + 8])
    body = data[pos + 8:pos + 8 + n]
    if typ == b"IHDR":
        w, h, depth, ctype, _, _, interlace = struct.unpack(">IIBBBBB", body)
        assert depth == 8 and ctype in (2, 6) and interlace == 0, (depth, ctype, interlace)
        bpp = 3 if ctype == 2 else 4
    elif typ == b"IDAT":
        idat += body
    pos += 12 + n
raw = np.frombuffer(zlib.decompress(idat), dtype=np.uint8).reshape(h, w * bpp + 1)
img = np.zeros((h, w * bpp), dtype=np.uint8)
prev = np.zeros(w * bpp, dtype=np.uint8)
for y in range(h):
    f, line = raw[y, 0], raw[y, 1:]
    if f == 0:
        cur = line.copy()
    elif f == 1:
        cur = (np.cumsum(line.reshape(w, bpp).astype(np.int64), axis=0) % 256).astype(np.uint8).reshape(-1)
    elif f == 2:
        cur = line + prev
    else:
        cur = bytearray(line.tobytes())
        pv = prev.tobytes()
        for x in range(w * bpp):
            a = cur[x - bpp] if x >= bpp else 0
            b = pv[x]
            if f == 3:
                cur[x] = (cur[x] + (a + b) // 2) & 255
            else:
                c = pv[x - bpp] if x >= bpp else 0
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                cur[x] = (cur[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        cur = np.frombuffer(bytes(cur), dtype=np.uint8)
    img[y] = cur
    prev = img[y]
px = img.reshape(h, w, bpp)[:, :, :3].reshape(-1, 3)
colours = len(np.unique(px[::7], axis=0))
frac = float(np.mean(np.any(px != 255, axis=1)))
print("screenshot %dx%d: %d colours, %.1f%% non-white" % (w, h, colours, 100 * frac))
sys.exit(0 if colours >= 20 and frac > 0.03 else 1)
PY
echo "ok"

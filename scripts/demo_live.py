#!/usr/bin/env python3
"""Live part of `make demo`: a Flock of Birds emulator on a pty (the 'high-warp' room), trackcald
calibrating its stream at level 3, and tcal-listen printing corrected poses next to the
emulator's true poses. Ends with the error before (level 1 only) and after calibration.

    demo_live.py BIN_DIR CAL.tcal WORK_DIR [SECONDS]
"""
import csv, math, os, signal, subprocess, sys, time

def main():
    bindir, cal, work = sys.argv[1:4]
    seconds = float(sys.argv[4]) if len(sys.argv) > 4 else 10.0
    b = lambda n: os.path.join(bindir, n)
    truth_path = os.path.join(work, "truth.csv")
    link, sock = os.path.join(work, "flock"), os.path.join(work, "trackcald.sock")
    procs = []

    def stop_all():
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    try:
        sim = subprocess.Popen([b("tcal-sim"), "serve", "high-warp", "--protocol", "flock", "--sensors", "2",
                                "--rate", "50", "--motion", "path", "--link", link, "--truth-log", truth_path],
                               stdout=subprocess.PIPE, text=True)
        procs.append(sim)
        sim.stdout.readline()  # the port is ready once it is printed
        daemon = subprocess.Popen([b("trackcald"), "--config", "/dev/null", "--device",
                                   "flock:%s,sensors=2,fast" % link, "--calibration", cal, "--level", "3",
                                   "--unix", sock, "--udp", "none", "--log-level", "notice"])
        procs.append(daemon)
        for _ in range(100):
            if os.path.exists(sock):
                break
            time.sleep(0.05)
        listen = subprocess.Popen([b("tcal-listen"), "--unix", sock, "--raw", "--csv", "--timeout",
                                   str(seconds + 10), "--count", str(int(seconds * 100))],
                                  stdout=subprocess.PIPE, stderr=open(os.path.join(work, "listen.log"), "w"),
                                  text=True)
        procs.append(listen)
        rows = []
        reader = csv.DictReader(listen.stdout)
        print("%-6s %-7s %-28s %-28s %8s" % ("time", "sensor", "true position (in)", "corrected (in)", "error"))
        t0 = time.monotonic()
        truth = TruthIndex(truth_path)
        for row in reader:
            rows.append(row)
            if len(rows) % 50 == 0 and len(rows) > 40:
                # the emulator flushes its truth log every 0.2 s: show a pose from 0.4 s ago
                row = rows[-40]
                tr = truth.match(row)
                p = [float(row[k]) for k in ("x", "y", "z")]
                if tr:
                    err = math.dist(p, tr)
                    print("%5.1fs %-7s %-28s %-28s %7.3f in" % (time.monotonic() - t0, row["sensor"], fmt(tr), fmt(p), err))
                else:
                    print("%5.1fs %-7s %-28s %-28s" % (time.monotonic() - t0, row["sensor"], "(not logged yet)", fmt(p)))
        listen.wait()
    finally:
        stop_all()
    summarize(bindir, cal, work, rows, TruthIndex(truth_path))

def fmt(v):
    return "(%7.3f,%7.3f,%7.3f)" % tuple(v)

class TruthIndex:
    """The emulator's log: per record the true pose and the pose it encoded (= the raw pose)."""
    def __init__(self, path):
        self.path, self.by_sensor, self.header, self.partial = path, {}, None, ""
        self.f = None
    def _load(self):
        if not self.f:
            if not os.path.exists(self.path):
                return
            self.f = open(self.path)
        data = self.partial + self.f.read()
        lines = data.split("\n")
        self.partial = lines.pop()  # an unfinished last line waits for the next read
        for line in lines:
            parts = line.split(",")
            if self.header is None:
                self.header = parts
                continue
            r = dict(zip(self.header, parts))
            try:
                rec = ([float(r[k]) for k in ("rep_x", "rep_y", "rep_z")],
                       [float(r[k]) for k in ("true_x", "true_y", "true_z")])
            except (KeyError, ValueError):
                continue
            # the truth log counts sensors from 0, the protocol as the device does (from 1)
            self.by_sensor.setdefault(int(r["sensor"]) + 1, []).append(rec)
    def match(self, row):
        """True position of the record whose reported pose is the row's raw pose."""
        self._load()
        raw = [float(row["raw_" + k]) for k in ("x", "y", "z")]
        best, bd = None, 0.02  # a few Flock LSBs (36/8192 in)
        for rep, true in reversed(self.by_sensor.get(int(row["sensor"]), [])):
            d = math.dist(rep, raw)
            if d < bd:
                best, bd = true, d
        return best

def summarize(bindir, cal, work, rows, truth):
    if not rows:
        print("demo: no poses received", file=sys.stderr)
        sys.exit(1)
    if not truth.match(rows[-1]):
        print("demo: poses do not match the emulator's truth log", file=sys.stderr)
        sys.exit(1)
    # Level 1 only, for comparison: the same raw poses through tcal-apply.
    raw_csv = os.path.join(work, "raw.csv")
    with open(raw_csv, "w") as f:
        f.write("n,x,y,z,qw,qx,qy,qz\n")
        for i, r in enumerate(rows):
            f.write("%d,%s\n" % (i, ",".join(r["raw_" + k] for k in ("x", "y", "z", "qw", "qx", "qy", "qz"))))
    l1 = subprocess.run([os.path.join(bindir, "tcal-apply"), cal, "--level", "1", "-i", raw_csv],
                        check=True, capture_output=True, text=True).stdout.splitlines()[1:]
    e1, e3, regions = [], [], {}
    for r, line in zip(rows, l1):
        tr = truth.match(r)
        if not tr:
            continue
        v = line.split(",")
        e1.append(math.dist([float(x) for x in v[1:4]], tr))
        e3.append(math.dist([float(r[k]) for k in ("x", "y", "z")], tr))
        regions[r["region"]] = regions.get(r["region"], 0) + 1
    med = lambda xs: sorted(xs)[len(xs) // 2]
    print()
    print("%d poses matched to the emulator's truth (regions: %s)" % (len(e3), ", ".join("%s %d" % kv for kv in sorted(regions.items()))))
    print("median position error: %.3f in with level 1 only, %.3f in after level-3 calibration (%.0f%% lower)"
          % (med(e1), med(e3), 100 * (1 - med(e3) / med(e1))))

if __name__ == "__main__":
    main()

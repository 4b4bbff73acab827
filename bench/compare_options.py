#!/usr/bin/env python3
"""Accuracy of the calibration levels and of the level-3 variants on simulated rooms.

    python3 bench/compare_options.py [--bin build/bin] [--seeds 5] [--scenes low-warp,high-warp]

For each scene and seed: tcal-sim grid + test (7x5x3 at 4.1 in, 1000 readings per point,
100 test points), tcal-build with each variant, tcal-eval --json. Prints the median over
seeds of each variant's median position / orientation error, and the paper-shape ratios.
"""
import argparse, json, os, statistics, subprocess, sys, tempfile

VARIANTS = [
    ("default (spline pos, tricubic ori)", []),
    ("affine T^-1 pos", ["--position", "affine"]),
    ("trilinear error-vector pos", ["--position", "trilinear"]),
    ("trilinear ori", ["--orientation", "trilinear"]),
    ("natural end", ["--end", "natural"]),
    ("tets A", ["--tets", "A"]),
    ("tets B", ["--tets", "B"]),
]

def run(*args):
    return subprocess.run(args, check=True, capture_output=True, text=True).stdout

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="build/bin")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--scenes", default="low-warp,high-warp")
    a = ap.parse_args()
    b = lambda n: os.path.join(a.bin, n)
    with tempfile.TemporaryDirectory() as d:
        for scene in a.scenes.split(","):
            res = {v[0]: {"p1": [], "p2": [], "p3": [], "o1": [], "o2": [], "o3": []} for v in VARIANTS}
            for seed in range(1, a.seeds + 1):
                g, t = os.path.join(d, "g.csv"), os.path.join(d, "t.csv")
                run(b("tcal-sim"), "grid", scene, "--seed", str(seed), "-o", g)
                run(b("tcal-sim"), "test", scene, "--seed", str(1000 + seed), "--points", "100", "-o", t)
                for name, opts in VARIANTS:
                    cal = os.path.join(d, "c.tcal")
                    run(b("tcal-build"), g, "-o", cal, "-q", *opts)
                    ev = json.loads(run(b("tcal-eval"), cal, t, "--json"))
                    for lv in ev["levels"]:
                        res[name]["p%d" % lv["level"]].append(lv["position"]["median"])
                        res[name]["o%d" % lv["level"]].append(lv["orientation_deg"]["median"])
            med = lambda xs: statistics.median(xs)
            print("scene %s, %d seeds (median over seeds of the median error)" % (scene, a.seeds))
            print("  %-38s %9s %9s %9s %9s %9s %9s" % ("variant", "pos L1", "pos L2", "pos L3", "ori L1", "ori L2", "ori L3"))
            for name, _ in VARIANTS:
                r = res[name]
                print("  %-38s %9.4f %9.4f %9.4f %9.3f %9.3f %9.3f" % (name, med(r["p1"]), med(r["p2"]), med(r["p3"]),
                      med(r["o1"]), med(r["o2"]), med(r["o3"])))
            r = res[VARIANTS[0][0]]
            p1, p2, p3 = med(r["p1"]), med(r["p2"]), med(r["p3"])
            o1, o2 = med(r["o1"]), med(r["o2"])
            print("  default: level 2 cuts median position error by %.1f%%, level 3 by %.1f%%; level 3 vs 2: %.1f%%; "
                  "orientation at level 2: %.1f%%" % (100 * (1 - p2 / p1), 100 * (1 - p3 / p1), 100 * (1 - p3 / p2),
                                                       100 * (1 - o2 / o1)))
            print()

if __name__ == "__main__":
    sys.exit(main())

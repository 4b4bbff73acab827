#!/usr/bin/env python3
"""Which correction model wins, and does --select pick it? Scene/seed sweep.

    python3 bench/bench_models.py [--bin build/bin] [--seeds 5] [--scenes low-warp,high-warp,large,smooth]
                                  [--points 100] [--extra "--bake 3"]

Per scene and seed s: tcal-sim grid (seed s), two test sets from different seeds: A (seed
1000+s, used by tcal-build --select) and B (seed 2000+s, held out). tcal-eval --compare
--json on both. Reports per scene (median over seeds): every model's median position error on
B; the selected model; selected/best median ratio in-sample (A) and held-out (B, best = the
best model on B itself); how often the selection is within 1.05 x the best on B.
"""
import argparse, json, os, statistics, subprocess, sys, tempfile
from collections import Counter

def run(*args):
    return subprocess.run(args, check=True, capture_output=True, text=True).stdout

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="build/bin")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--scenes", default="low-warp,high-warp,large,smooth")
    ap.add_argument("--points", type=int, default=100)
    ap.add_argument("--extra", default="")
    a = ap.parse_args()
    b = lambda n: os.path.join(a.bin, n)
    allok = True
    with tempfile.TemporaryDirectory() as d:
        for scene in a.scenes.split(","):
            per_model = {}
            sel_counter = Counter()
            ratio_a, ratio_b, within = [], [], 0
            rbf_vs_l2 = []
            baked_vs_l3 = []
            for seed in range(1, a.seeds + 1):
                g, ta, tb = (os.path.join(d, x) for x in ("g.csv", "a.csv", "b.csv"))
                cal = os.path.join(d, "c.tcal")
                run(b("tcal-sim"), "grid", scene, "--seed", str(seed), "-o", g)
                run(b("tcal-sim"), "test", scene, "--seed", str(1000 + seed), "--points", str(a.points), "-o", ta)
                run(b("tcal-sim"), "test", scene, "--seed", str(2000 + seed), "--points", str(a.points), "-o", tb)
                run(b("tcal-build"), g, "-o", cal, "-q", "--models", "all", "--select", ta, *a.extra.split())
                ea = json.loads(run(b("tcal-eval"), cal, ta, "--compare", "--json"))
                eb = json.loads(run(b("tcal-eval"), cal, tb, "--compare", "--json"))
                sel = ea["default_model"]
                sel_counter[sel] += 1
                ma = {m["name"]: m["position"]["median"] for m in ea["models"]}
                mb = {m["name"]: m["position"]["median"] for m in eb["models"]}
                cands = [m["name"] for m in eb["models"] if m["rank"] > 0]
                for k, v in mb.items():
                    per_model.setdefault(k, []).append(v)
                ratio_a.append(ma[sel] / min(ma[c] for c in cands))
                rb = mb[sel] / min(mb[c] for c in cands)
                ratio_b.append(rb)
                within += rb <= 1.05
                rbf_vs_l2.append(mb["rbf-mq"] / mb["level-2"])
                baked_vs_l3.append(mb["baked"] / mb["levels"])
            med = statistics.median
            print("scene %s, %d seeds, %d test points per set" % (scene, a.seeds, a.points))
            print("  held-out median position error (median over seeds):")
            for k in sorted(per_model, key=lambda k: med(per_model[k])):
                print("    %-9s %8.4f" % (k, med(per_model[k])))
            print("  selected: %s" % ", ".join("%s x%d" % kv for kv in sel_counter.most_common()))
            print("  selected / best median: in-sample (A) max %.3f; held-out (B) median %.3f, max %.3f; "
                  "within 1.05 on B: %d/%d" % (max(ratio_a), med(ratio_b), max(ratio_b), within, a.seeds))
            print("  rbf-mq / level-2 median on B: median %.3f, max %.3f" % (med(rbf_vs_l2), max(rbf_vs_l2)))
            print("  baked / levels median on B: median %.3f, max %.3f" % (med(baked_vs_l3), max(baked_vs_l3)))
            print()
            sys.stdout.flush()
    return 0

if __name__ == "__main__":
    sys.exit(main())

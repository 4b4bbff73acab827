"""Extra models against independent oracles, through the tools.

The grid after level 1 comes from `tcal-eval CAL --dump-grid`; test points are made in that
frame and mapped back through the inverse of level 1; `tcal-eval CAL TEST --dump MODEL`
gives the corrected poses. Oracles: scipy.interpolate.RBFInterpolator (multiquadric with
epsilon = 1/(c h), cubic = r^3, degree 1) and numpy.linalg.lstsq on the capped monomial
design matrix documented in src/core/polyfit.h. Also: --compare ranks by median, --select
stores the best model and --info shows it, bad options exit 2.
"""
import json
import os
import subprocess

import numpy as np
import pytest
from scipy.interpolate import RBFInterpolator

BIN = os.environ.get("TCAL_BIN", "build/bin")


def tool(name):
    return os.path.join(BIN, name)


def run(*args, check=True):
    return subprocess.run([str(a) for a in args], capture_output=True, text=True, check=check)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("models")
    g, cal = d / "g.csv", d / "c.tcal"
    run(tool("tcal-sim"), "grid", "high-warp", "--grid", "6x5x3", "--samples", "20", "--seed", "3", "-o", g)
    run(tool("tcal-build"), g, "-o", cal, "-q", "--models", "rbf-mq,rbf-tps,poly", "--poly-degree", "3")
    hdr, rows = {}, []
    for line in run(tool("tcal-eval"), cal, "--dump-grid").stdout.splitlines():
        if line.startswith("# "):
            k, v = line[2:].split(": ")
            hdr[k] = [float(x) for x in v.split(",")]
        elif line[0].isdigit():
            rows.append([float(x) for x in line.split(",")])
    rows = np.array(rows)
    dim = [int(x) for x in hdr["dim"]]
    R = np.array(hdr["R"]).reshape(3, 3)
    t = np.array(hdr["t"])
    X, E = rows[:, 3:6], rows[:, 6:9]
    # random points in the grid: trilinear images of random lattice coordinates
    rng = np.random.default_rng(42)
    nodes = X.reshape(dim[2], dim[1], dim[0], 3)
    pts = []
    for _ in range(200):
        u = [rng.uniform(0.05, dim[a] - 1.05) for a in range(3)]
        i, j, k = (int(np.floor(x)) for x in u)
        fx, fy, fz = u[0] - i, u[1] - j, u[2] - k
        p = np.zeros(3)
        for di in (0, 1):
            for dj in (0, 1):
                for dk in (0, 1):
                    w = (fx if di else 1 - fx) * (fy if dj else 1 - fy) * (fz if dk else 1 - fz)
                    p += w * nodes[k + dk, j + dj, i + di]
        pts.append(p)
    P1 = np.array(pts)
    raw = (P1 - t) @ R  # R^T (p1 - t), row-wise
    test = d / "t.csv"
    with open(test, "w") as f:
        f.write("# units: in\nx_correct,y_correct,z_correct,qw_correct,qx_correct,qy_correct,qz_correct,"
                "x,y,z,qw,qx,qy,qz\n")
        for p in raw:
            f.write("0,0,0,1,0,0,0,%.17g,%.17g,%.17g,1,0,0,0\n" % tuple(p))
    return dict(d=d, g=g, cal=cal, dim=dim, R=R, t=t, X=X, E=E, P1=raw @ R.T + t, test=test, hdr=hdr)


def dumped(s, model):
    out = run(tool("tcal-eval"), s["cal"], s["test"], "--dump", model).stdout.splitlines()[1:]
    a = np.array([[float(x) for x in l.split(",")] for l in out])
    applied = a[:, 7] == 3
    assert applied.sum() > 150, "most random interior points must get the model"
    return a[applied, 0:3] - s["P1"][applied], applied


def check_close(ours, ref):
    scale = np.abs(ref).max()
    err = np.abs(ours - ref).max()
    assert err <= 1e-8 * scale, "max deviation %g (scale %g)" % (err, scale)


def test_rbf_multiquadric_vs_scipy(setup):
    s = setup
    h, c = s["hdr"]["rbf_scale"][0], s["hdr"]["rbf_shape"][0]
    assert c > 0 and h > 0
    ours, ok = dumped(s, "rbf-mq")
    ref = RBFInterpolator(s["X"], s["E"], kernel="multiquadric", epsilon=1.0 / (c * h), degree=1)(s["P1"][ok])
    check_close(ours, ref)


def test_rbf_cubic_vs_scipy(setup):
    s = setup
    ours, ok = dumped(s, "rbf-tps")
    ref = RBFInterpolator(s["X"], s["E"], kernel="cubic", degree=1)(s["P1"][ok])
    check_close(ours, ref)


def design(P, X, dim, deg):
    lo, hi = X.min(axis=0), X.max(axis=0)
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    S = (P - mid) / half
    cap = [min(deg, n - 1) for n in dim]
    cols = []
    for d in range(deg + 1):
        for a in range(d, -1, -1):
            for b in range(d - a, -1, -1):
                c = d - a - b
                if a <= cap[0] and b <= cap[1] and c <= cap[2]:
                    cols.append(S[:, 0] ** a * S[:, 1] ** b * S[:, 2] ** c)
    return np.stack(cols, axis=1)


def test_poly_vs_numpy_lstsq(setup):
    s = setup
    A = design(s["X"], s["X"], s["dim"], 3)
    coef, *_ = np.linalg.lstsq(A, s["E"], rcond=None)
    ours, ok = dumped(s, "poly")
    ref = design(s["P1"][ok], s["X"], s["dim"], 3) @ coef
    check_close(ours, ref)


def test_compare_select_info(setup, tmp_path):
    s = setup
    sel = tmp_path / "sel.csv"
    run(tool("tcal-sim"), "test", "high-warp", "--seed", "77", "--points", "60", "--samples", "20", "-o", sel)
    cal = tmp_path / "s.tcal"
    out = run(tool("tcal-build"), s["g"], "-o", cal, "--models", "all", "--bake", "2", "--select", sel).stdout
    ev = json.loads(run(tool("tcal-eval"), cal, sel, "--compare", "--json").stdout)
    ranked = [m for m in ev["models"] if m["rank"] > 0]
    assert [m["rank"] for m in ranked] == list(range(1, len(ranked) + 1))
    assert len(ranked) == 7
    med = [m["position"]["median"] for m in ranked]
    assert med == sorted(med)
    assert ev["default_model"] == ranked[0]["name"] == ev["best"]
    assert ("default     " + ranked[0]["name"]) in out
    info = run(tool("tcal-build"), "--info", cal).stdout
    assert "default       %s (selected:" % ranked[0]["name"] in info
    assert "baked         2x finer" in info


@pytest.mark.parametrize("args", [["--models", "bogus"], ["--models", "rbf-mq,levels,nope"], ["--models", ""],
                                  ["--poly-degree", "7"], ["--bake", "0"], ["--rbf-shape", "-1"]])
def test_bad_options_exit_2(setup, tmp_path, args):
    r = run(tool("tcal-build"), setup["g"], "-o", tmp_path / "x.tcal", *args, check=False)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("tcal-build: --")
    assert not (tmp_path / "x.tcal").exists()


def test_dump_unknown_model_exit_2(setup):
    r = run(tool("tcal-eval"), setup["cal"], setup["test"], "--dump", "nope", check=False)
    assert r.returncode == 2

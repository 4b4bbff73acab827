"""Level-3 spline vs. an independent oracle: scipy.interpolate.CubicSpline.

The 1-D construction must equal CubicSpline(x, y, bc_type=...) on x = 0..n-1 (values,
derivatives and the pp coefficients); the tricubic spline must equal CubicSpline applied
axis by axis (the paper's sequence of 1-D constructions), values and Jacobian.
"""
import os
import subprocess

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

BIN = os.path.join(os.environ.get("TCAL_BIN", "build/bin"), "tcal-spline-oracle")
BC = {0: "not-a-knot", 1: "natural"}
RTOL = 1e-12


def run(text):
    res = subprocess.run([BIN], input=text, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].startswith("coef")
    coef = np.array([float(t) for t in lines[0].split()[1:]])
    rows = np.array([[float(t) for t in ln.split()] for ln in lines[1:]])
    return coef, rows


def fmt(values):
    return " ".join("%.17g" % float(v) for v in values)


def close(a, b, scale):
    """Relative agreement, with the data's magnitude as the floor of the scale."""
    err = np.max(np.abs(np.asarray(a) - np.asarray(b)))
    assert err <= RTOL * scale, f"max abs diff {err:.3g} > {RTOL:.0e} * {scale:.3g}"


@pytest.mark.parametrize("end", [0, 1])
@pytest.mark.parametrize("n", [2, 3, 4, 5, 7, 12, 40])
def test_1d_matches_scipy(n, end):
    rng = np.random.default_rng(1000 * n + end)
    for trial in range(5):
        y = rng.normal(scale=10.0 ** rng.uniform(-2, 3), size=n)
        x = np.arange(n, dtype=float)
        # points inside, on the knots and beyond the ends (edge polynomials extrapolate)
        xs = np.concatenate([rng.uniform(-1.5, n + 0.5, 200), x, [-1.0, n - 1 + 1.0]])
        text = f"1d {n} {end} " + fmt(y)
        text += f" {len(xs)} " + fmt(xs) + "\n"
        coef, rows = run(text)
        cs = CubicSpline(x, y, bc_type=BC[end])
        scale = np.max(np.abs(y)) + 1e-300
        # scipy stores c[k, i] for (x - x_i)^(3-k); ours is c[4i + d] for t^d
        ref = cs.c[::-1, :].T.reshape(-1)
        assert coef.shape == ref.shape
        close(coef, ref, scale)
        assert np.array_equal(rows[:, 0], xs)
        close(rows[:, 1], cs(xs), scale)
        close(rows[:, 2], cs(xs, 1), scale)


def test_1d_special_cases_are_polynomials():
    # n = 2 -> the line, n = 3 not-a-knot -> the parabola (independent of scipy)
    coef, _ = run("1d 2 0 1.5 4.0 0\n")
    assert np.allclose(coef, [1.5, 2.5, 0, 0], rtol=0, atol=1e-15)
    coef, _ = run("1d 2 1 1.5 4.0 0\n")
    assert np.allclose(coef, [1.5, 2.5, 0, 0], rtol=0, atol=1e-15)
    p = np.polynomial.Polynomial([2.0, -1.0, 0.75])
    coef, rows = run("1d 3 0 " + fmt(p(np.arange(3.0))) + " 3 -0.5 1.25 2.75\n")
    assert np.allclose(coef[3::4], 0, atol=1e-14)
    assert np.allclose(rows[:, 1], p(rows[:, 0]), rtol=0, atol=1e-13)


def tensor_scipy(vals, end, pts):
    """Value and Jacobian by 1-D constructions along u, then v, then w (paper Sec. 2.3),
    for all points at once: each later construction runs over every point's data and the
    point's own row is kept (the diagonal)."""
    l, m, n, nc = vals.shape
    q = np.arange(len(pts))
    res = []
    for nu in ([0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]):
        a = CubicSpline(np.arange(l), vals, axis=0, bc_type=BC[end])(pts[:, 0], nu[0])
        a = CubicSpline(np.arange(m), a, axis=1, bc_type=BC[end])(pts[:, 1], nu[1])[q, q]
        a = CubicSpline(np.arange(n), a, axis=1, bc_type=BC[end])(pts[:, 2], nu[2])[q, q]
        res.append(a)                                               # (Q, nc)
    return res[0], np.stack(res[1:], axis=2)


def tensor_coef_scipy(vals, end):
    """Per-cell coefficients by the same tensor construction on scipy's pp coefficients."""
    l, m, n, nc = vals.shape
    c = CubicSpline(np.arange(l), vals, axis=0, bc_type=BC[end]).c   # (4, l-1, m, n, nc)
    c = CubicSpline(np.arange(m), c, axis=2, bc_type=BC[end]).c      # (4b, m-1, 4a, l-1, n, nc)
    c = CubicSpline(np.arange(n), c, axis=4, bc_type=BC[end]).c      # (4g, n-1, 4b, m-1, 4a, l-1, nc)
    c = c[::-1, :, ::-1, :, ::-1]                                   # powers ascending
    # to [k][j][i][comp][g][b][a] = coef[(cell*nc + comp)*64 + a + 4b + 16g]
    c = c.transpose(1, 3, 5, 6, 0, 2, 4)
    return c.reshape(-1)


@pytest.mark.parametrize("end", [0, 1])
@pytest.mark.parametrize("dims", [(7, 5, 3), (4, 4, 4), (2, 3, 5), (6, 2, 2)])
def test_tricubic_matches_scipy_tensor(dims, end):
    rng = np.random.default_rng(hash(dims) % 2**32 + end)
    nc = 3
    vals = rng.normal(scale=5.0, size=dims + (nc,))
    l, m, n = dims
    pts = np.column_stack([rng.uniform(-0.3, d - 1 + 0.3, 80) for d in dims])
    nodes = np.array([[i, j, k] for k in range(n) for j in range(m) for i in range(l)], float)
    pts = np.vstack([pts, nodes])
    flat = vals.transpose(2, 1, 0, 3).reshape(-1)     # (i + l*(j + m*k))*nc + comp
    text = f"3d {l} {m} {n} {nc} {end} " + fmt(flat)
    text += f" {len(pts)} " + fmt(pts.reshape(-1)) + "\n"
    coef, rows = run(text)
    scale = np.max(np.abs(vals))
    close(coef, tensor_coef_scipy(vals, end), scale)
    out, jac = tensor_scipy(vals, end, pts)
    close(rows[:, :nc], out, scale)
    close(rows[:, nc:], jac.reshape(len(pts), -1), scale)
    # interpolation at the nodes, independently of scipy
    nv = len(nodes)
    close(rows[-nv:, :nc], vals.transpose(2, 1, 0, 3).reshape(-1, nc), scale)


def test_rejects_malformed_input():
    res = subprocess.run([BIN], input="1d 1 0 3.0\n", capture_output=True, text=True)
    assert res.returncode != 0
    res = subprocess.run([BIN], input="1d 4 0 1 2\n", capture_output=True, text=True)
    assert res.returncode != 0

"""tcal-sim scenes against independent numpy oracles.

- level-1 error levels of the bundled scenes (numpy's own Kabsch fit of tracked grid to
  correct grid, applied to the test points) match the paper's Tables 2-5;
- repeated grid acquisitions differ like the paper's Table 1;
- the warp has the paper's flavour (largest at the far edge, no folded cells, "smooth"
  is smooth);
- a numpy re-implementation of the documented physics (dipole coupling, first-order
  scattering, image planes, coil errors, ideal solver, frames) reproduces the tool's
  noiseless readings.
"""
import os
import subprocess
import tempfile

import numpy as np
import pytest

BIN = os.path.join(os.environ.get("TCAL_BIN", "build/bin"), "tcal-sim")


def run(*args):
    res = subprocess.run([BIN, *args], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return res.stdout


def parse_csv(text):
    meta, rows, header = {}, [], None
    for line in text.splitlines():
        if line.startswith("#"):
            key, _, val = line[1:].partition(":")
            meta[key.strip()] = val.strip()
        elif header is None:
            header = line.split(",")
        else:
            rows.append([float(x) for x in line.split(",")])
    data = np.array(rows)
    return meta, {h: data[:, i] for i, h in enumerate(header)}


def col3(d, a, b, c):
    return np.stack([d[a], d[b], d[c]], axis=1)


def quat_to_mat(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rot_angle_deg(Ra, Rb):
    c = (np.trace(Ra.T @ Rb) - 1) / 2
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


def kabsch(P, Q):
    """R, t minimizing sum |Q - (R P + t)|^2."""
    pc, qc = P.mean(axis=0), Q.mean(axis=0)
    U, _, Vt = np.linalg.svd((P - pc).T @ (Q - qc))
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1, 1, d]) @ U.T
    return R, qc - R @ pc


def level1_errors(scene, seed=None):
    extra = ["--seed", str(seed)] if seed is not None else []
    _, g = parse_csv(run("grid", scene, *extra))
    _, t = parse_csv(run("test", scene, *extra))
    R, tr = kabsch(col3(g, "x", "y", "z"), col3(g, "x_correct", "y_correct", "z_correct"))
    p = col3(t, "x", "y", "z") @ R.T + tr
    pos = np.linalg.norm(p - col3(t, "x_correct", "y_correct", "z_correct"), axis=1)
    ori = np.array([
        rot_angle_deg(R @ quat_to_mat(np.array([t["qw"][i], t["qx"][i], t["qy"][i], t["qz"][i]])),
                      quat_to_mat(np.array([t["qw_correct"][i], t["qx_correct"][i],
                                            t["qy_correct"][i], t["qz_correct"][i]])))
        for i in range(len(pos))])
    return pos, ori


# (scene, median position range in, median orientation range deg); paper: 0.209 in / 2.0 deg
# (Tables 2, 3) and 0.804 in / 10.8 deg (Tables 4, 5).
LEVELS = [("low-warp", (0.14, 0.28), (1.3, 2.8)), ("high-warp", (0.6, 1.0), (7.0, 14.0))]


@pytest.mark.parametrize("scene,pos_range,ori_range", LEVELS)
def test_level1_error_levels(scene, pos_range, ori_range):
    pos, ori = level1_errors(scene)
    assert len(pos) == 100
    assert pos_range[0] <= np.median(pos) <= pos_range[1], np.median(pos)
    assert ori_range[0] <= np.median(ori) <= ori_range[1], np.median(ori)


def test_level1_levels_hold_for_other_seeds():
    # Not an artefact of one set of test points.
    pos, ori = level1_errors("high-warp", seed=4242)
    assert 0.6 <= np.median(pos) <= 1.0 and 7.0 <= np.median(ori) <= 14.0
    pos, ori = level1_errors("low-warp", seed=4242)
    assert 0.14 <= np.median(pos) <= 0.28 and 1.3 <= np.median(ori) <= 2.8


def test_clean_scene_level1_leaves_only_noise():
    pos, ori = level1_errors("clean")
    assert np.median(pos) < 0.03
    assert np.median(ori) < 0.3


def test_repeated_grids_differ_like_table1():
    # Paper Table 1: median 0.013 in and 0.153 deg between two acquisitions.
    _, a = parse_csv(run("grid", "low-warp", "--seed", "101"))
    _, b = parse_csv(run("grid", "low-warp", "--seed", "202"))
    d = np.linalg.norm(col3(a, "x", "y", "z") - col3(b, "x", "y", "z"), axis=1)
    qa = col3(a, "qw", "qx", "qy")
    qa = np.column_stack([qa, a["qz"]])
    qb = np.column_stack([col3(b, "qw", "qx", "qy"), b["qz"]])
    ang = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(qa * qb, axis=1)), 0, 1)))
    assert 0.008 <= np.median(d) <= 0.02, np.median(d)
    assert 0.08 <= np.median(ang) <= 0.3, np.median(ang)


def grid_residuals(scene):
    _, g = parse_csv(run("grid", scene, "--samples", "50"))
    P, Q = col3(g, "x", "y", "z"), col3(g, "x_correct", "y_correct", "z_correct")
    R, t = kabsch(P, Q)
    return g, P @ R.T + t - Q


@pytest.mark.parametrize("scene", ["low-warp", "high-warp"])
def test_warp_largest_at_far_edge(scene):
    # The transmitter is behind the right side (large x): the left column (i = 0) is far.
    g, e = grid_residuals(scene)
    err = np.linalg.norm(e, axis=1)
    left = err[g["i"] == 0].mean()
    middle = err[(g["i"] >= 2) & (g["i"] <= 4)].mean()
    assert left > 1.2 * middle, (left, middle)


@pytest.mark.parametrize("scene", ["clean", "low-warp", "high-warp", "smooth", "large"])
def test_tracked_grid_has_no_folded_cells(scene):
    _, g = parse_csv(run("grid", scene, "--samples", "20"))
    L, M, N = (int(g[c].max()) + 1 for c in ("i", "j", "k"))
    P = col3(g, "x", "y", "z").reshape(N, M, L, 3)
    # Forward-difference Jacobian at every corner of every cell must keep its sign.
    dx = P[:, :, 1:, :] - P[:, :, :-1, :]
    dy = P[:, 1:, :, :] - P[:, :-1, :, :]
    dz = P[1:, :, :, :] - P[:-1, :, :, :]
    det = np.linalg.det(np.stack([dx[:-1, :-1, :], dy[:-1, :, :-1], dz[:, :-1, :-1]], axis=-1))
    assert det.min() > 0


def test_smooth_scene_is_smooth():
    # A global quadratic removes ~99% of the smooth scene's warp (squared residual after
    # level 1), clearly less of the scenes with local detail.
    def explained(scene):
        g, e = grid_residuals(scene)
        X = col3(g, "x_correct", "y_correct", "z_correct")
        X = (X - X.mean(axis=0)) / X.std(axis=0)
        cols = [np.ones(len(X))] + [X[:, i] for i in range(3)] + \
               [X[:, i] * X[:, j] for i in range(3) for j in range(i, 3)]
        B = np.column_stack(cols)
        coef, *_ = np.linalg.lstsq(B, e, rcond=None)
        return 1 - np.sum((e - B @ coef) ** 2) / np.sum(e ** 2)
    assert explained("smooth") > 0.98
    assert explained("high-warp") < 0.95


def test_large_scene_default_grid():
    meta, g = parse_csv(run("grid", "large", "--samples", "5"))
    assert len(g["i"]) == 13 * 9 * 5
    assert meta["scene"] == "large"
    assert (int(g["i"].max()), int(g["j"].max()), int(g["k"].max())) == (12, 8, 4)


# ---- an independent implementation of the documented model ----

SCENE = """\
# every model term, no noise
transmitter 22 30 3  4 -3 17
hemisphere -y
sphere -8 10 5 4 300
sphere 30 6 -2 1.5 conducting
object 5 12 -4  2 0.5 0.3  0.2 -0.1 0.05
plane -6 0.3 ferro
plane 40 0.2 conducting
gain 1.03 0.98 1.01
skew 0.7 -0.4 0.5
sensor_gain 1.01 0.995 1.004
sensor_skew -0.3 0.2 0.4
noise 0 0
jitter 0 0
offset 1.2 -0.7 0.4  2 -1 3
grid 4x3x3 spacing 4 origin 0 0 0
seed 3
"""


def rot_deg(rx, ry, rz):
    ax, ay, az = np.radians([rx, ry, rz])
    Rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    Ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    Rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def coupling(r):
    d = np.linalg.norm(r)
    u = r / d
    return (3 * np.outer(u, u) - np.eye(3)) / d ** 3


def coils(g, s):
    a, b, c = np.radians(s)
    z = np.array([np.sin(b), np.sin(c), 0.0])
    z[2] = np.sqrt(1 - z[0] ** 2 - z[1] ** 2)
    return np.column_stack([[1, 0, 0], [np.sin(a), np.cos(a), 0], z]) * np.array(g)


class Model:
    def __init__(self):
        self.t_tx, self.R_tx = np.array([22.0, 30, 3]), rot_deg(4, -3, 17)
        A1 = 4 ** 3 * (300 - 1) / (300 + 2) * np.eye(3)
        A2 = -(1.5 ** 3) / 2 * np.eye(3)
        A3 = np.array([[2, 0.2, -0.1], [0.2, 0.5, 0.05], [-0.1, 0.05, 0.3]])
        self.scat = [(np.array(c, float), A) for c, A in
                     [((-8, 10, 5), A1), ((30, 6, -2), A2), ((5, 12, -4), A3)]]
        self.planes = [(-6.0, 0.3, -1.0), (40.0, 0.2, 1.0)]  # z, kappa, +1 conducting / -1 ferro
        self.G = coils([1.03, 0.98, 1.01], [0.7, -0.4, 0.5])
        self.C = coils([1.01, 0.995, 1.004], [-0.3, 0.2, 0.4]).T
        self.t_off, self.R_off = np.array([1.2, -0.7, 0.4]), rot_deg(2, -1, 3)

    def measure(self, p, R_user):
        # The field in the user frame (columns = dipoles along the user axes); the
        # transmitter's coils point along R_tx columns, hence the "@ Rt" below, because
        # coupling() is rotation covariant: F(Rᵀ r) = Rᵀ F(r) R.
        Rt = self.R_tx
        F = coupling(p - self.t_tx)
        for c, A in self.scat:
            F = F + coupling(p - c) @ A @ coupling(c - self.t_tx)
        for z, kappa, kind in self.planes:
            n = np.array([0.0, 0, 1])
            M = np.eye(3) - 2 * np.outer(n, n)
            img = self.t_tx - 2 * (self.t_tx[2] - z) * n
            F = F + kappa * coupling(p - img) @ (kind * M)
        # Coils: transmitter coils fixed to the transmitter, sensor coils to the sensor.
        S = self.C @ R_user.T @ F @ Rt @ self.G
        # Ideal solver in the transmitter frame: S = R_sᵀ F_tx(r) with R_s = Rtᵀ R_user.
        w, V = np.linalg.eigh(S.T @ S)
        u = V[:, 2] * np.sign(-V[1, 2])  # hemisphere -y
        d = (4 / w[2]) ** (1 / 6)
        r = d * u
        Mt = (S @ np.linalg.inv(coupling(r))).T
        U, _, Wt = np.linalg.svd(Mt)
        Rs = U @ np.diag([1, 1, np.linalg.det(U @ Wt)]) @ Wt
        p_user = self.t_tx + Rt @ r
        R_rep = Rt @ Rs
        return self.R_off @ p_user + self.t_off, self.R_off @ R_rep


def test_tool_matches_independent_model():
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "all.scene")
        with open(path, "w") as f:
            f.write(SCENE)
        _, t = parse_csv(run("test", path, "--samples", "1", "--points", "40", "--seed", "9"))
    m = Model()
    worst_p = worst_a = 0.0
    total_warp = 0.0
    for i in range(len(t["x"])):
        p = np.array([t["x_correct"][i], t["y_correct"][i], t["z_correct"][i]])
        q = np.array([t["qw_correct"][i], t["qx_correct"][i], t["qy_correct"][i], t["qz_correct"][i]])
        pe, Re = m.measure(p, quat_to_mat(q))
        pr = np.array([t["x"][i], t["y"][i], t["z"][i]])
        Rr = quat_to_mat(np.array([t["qw"][i], t["qx"][i], t["qy"][i], t["qz"][i]]))
        worst_p = max(worst_p, np.linalg.norm(pe - pr))
        worst_a = max(worst_a, np.abs(Re - Rr).max())  # arccos of the trace is too coarse here
        total_warp += np.linalg.norm(pr - (m.R_off @ p + m.t_off))
    assert worst_p < 1e-9, worst_p
    assert worst_a < 1e-9, worst_a
    assert total_warp / len(t["x"]) > 0.05  # the model terms are really exercised

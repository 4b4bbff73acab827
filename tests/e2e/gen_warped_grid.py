#!/usr/bin/env python3
"""Synthetic EM-tracker measurements for the tool tests (numpy + scipy only).

Truth model, user frame {F}: a regular lattice of correct positions (cell 4.1 in); the
field warp W(c) = c + smooth displacement + a local bump; the tracker frame is a rigid
transform of {F} (rotation > 90 degrees); the tracked orientation of a sensor held at the
constant true orientation q_correct is q_g * q_err(c) * q_correct with q_err a smooth field.

Writes any of: a grid file (--grid), a test file of random interior points (--test), and
a sample file for tcal-apply with pass-through columns (--samples). Quaternions w-first.
Usable as a module: model() returns the functions.
"""
import argparse
import sys

import numpy as np
from scipy.spatial.transform import Rotation

H = 4.1
ORIGIN = np.array([-3.0, 7.5, 1.25])
ROT_G = Rotation.from_rotvec(2.0 * np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5]))
T_G = np.array([30.0, -12.0, 5.0])
Q_CORRECT = Rotation.from_quat([0.2, -0.5, 0.3, 0.7])  # scipy is scalar-last


def wxyz(rot):
    """scipy Rotation(s) -> w-first quaternion array(s), w >= 0."""
    q = rot.as_quat()
    q = np.roll(q, 1, axis=-1)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def displacement(c, dims):
    """Field displacement (in) at user-frame points c (n x 3)."""
    u = (c - ORIGIN) / H
    d = np.empty_like(u)
    d[:, 0] = 0.15 * np.sin(0.9 * u[:, 0] + 0.4 * u[:, 1] + 0.3) + 0.05 * np.cos(0.5 * u[:, 2] - 0.7 * u[:, 1])
    d[:, 1] = 0.12 * np.cos(0.6 * u[:, 0] - 0.5 * u[:, 2] + 1.0) + 0.06 * np.sin(0.8 * u[:, 1])
    d[:, 2] = 0.10 * np.sin(0.7 * u[:, 1] + 0.6 * u[:, 0] - 0.2) + 0.005 * u[:, 0]
    bump_at = np.array([0.55, 0.45, 0.5]) * (np.array(dims) - 1)
    b = 0.22 * np.exp(-np.sum((u - bump_at) ** 2, axis=1) / 1.2)
    d += b[:, None] * np.array([1.0, -0.6, 0.4])
    return H * d


def ori_error(c):
    u = (c - ORIGIN) / H
    axis = np.stack([0.3 + 0.1 * np.sin(u[:, 0]), np.ones(len(u)), 0.2 + 0.1 * np.cos(u[:, 1])], axis=1)
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    angle = 0.05 + 0.04 * np.sin(0.3 * u[:, 0] + 0.2 * u[:, 1] - 0.25 * u[:, 2])
    return Rotation.from_rotvec(axis * angle[:, None])


def measure(c, dims):
    """Tracked positions and orientations (scipy Rotation) of sensors at c."""
    p = ROT_G.apply(c + displacement(c, dims)) + T_G
    q = ROT_G * ori_error(c) * Q_CORRECT
    return p, q


def lattice(dims):
    """Correct positions in file order (i fastest) and their indices."""
    idx = np.array([(i, j, k) for k in range(dims[2]) for j in range(dims[1]) for i in range(dims[0])])
    return ORIGIN + H * idx, idx


def fmt(v):
    return "%.17g" % v


def write_grid(path, dims, orientation=True, q_correct_meta=True):
    cor, idx = lattice(dims)
    trk, q = measure(cor, dims)
    qa = wxyz(q)
    with open(path, "w") as f:
        f.write("# synthetic warped grid (tests/e2e/gen_warped_grid.py)\n# units: in\n")
        if q_correct_meta:
            f.write("# q_correct: %s\n" % ",".join(fmt(x) for x in wxyz(Q_CORRECT)))
        cols = "i,j,k,x_correct,y_correct,z_correct,x,y,z" + (",qw,qx,qy,qz" if orientation else "")
        f.write(cols + "\n")
        for n in range(len(cor)):
            row = [str(int(x)) for x in idx[n]] + [fmt(x) for x in cor[n]] + [fmt(x) for x in trk[n]]
            if orientation:
                row += [fmt(x) for x in qa[n]]
            f.write(",".join(row) + "\n")


def random_interior(dims, n, seed, margin=0.0):
    rng = np.random.default_rng(seed)
    u = rng.uniform(margin, 1 - margin, size=(n, 3)) * (np.array(dims) - 1)
    return ORIGIN + H * u


def write_test(path, dims, n, seed):
    cor = random_interior(dims, n, seed)
    trk, q = measure(cor, dims)
    qa, qc = wxyz(q), wxyz(Q_CORRECT)
    with open(path, "w") as f:
        f.write("# units: in\n")
        f.write("x_correct,y_correct,z_correct,qw_correct,qx_correct,qy_correct,qz_correct,x,y,z,qw,qx,qy,qz\n")
        for r in range(n):
            row = list(cor[r]) + list(qc) + list(trk[r]) + list(qa[r])
            f.write(",".join(fmt(x) for x in row) + "\n")


def write_samples(path, dims, n, seed):
    """Samples inside, near and far from the grid, with pass-through columns (one quoted)."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-0.5, 1.5, size=(n, 3)) * (np.array(dims) - 1)
    u[::7] *= 10.0  # some far away
    cor = ORIGIN + H * u
    trk, q = measure(cor, dims)
    qa = wxyz(q)
    with open(path, "w") as f:
        f.write("t,qw,qx,qy,qz,label,x,y,z\n")
        for r in range(n):
            label = '"sample %d, ""quoted"""' % r if r % 5 == 0 else "s%d" % r
            row = ["%.3f" % (0.01 * r)] + [fmt(x) for x in qa[r]] + [label] + [fmt(x) for x in trk[r]]
            f.write(",".join(row) + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dims", type=int, nargs=3, default=[7, 5, 3])
    ap.add_argument("--grid")
    ap.add_argument("--test")
    ap.add_argument("--samples")
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-orientation", action="store_true")
    ap.add_argument("--no-q-correct", action="store_true")
    a = ap.parse_args(argv)
    if a.grid:
        write_grid(a.grid, a.dims, not a.no_orientation, not a.no_q_correct)
    if a.test:
        write_test(a.test, a.dims, a.n, a.seed)
    if a.samples:
        write_samples(a.samples, a.dims, a.n, a.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())

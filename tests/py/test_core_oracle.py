"""The calibration core through the real tools, against independent numpy/scipy oracles.

A warped grid and test points come from a known truth model (tests/e2e/gen_warped_grid.py,
scipy.spatial.transform.Rotation). Checked:
  * tcal-apply --level 1 equals numpy's own Kabsch fit of the grid (1e-9);
  * tcal-apply --level 3 (and 2) at the grid points returns the correct positions and the
    constant true orientation;
  * tcal-eval --json statistics equal numpy/scipy statistics of the errors recomputed here
    from the test file and tcal-apply's output at each level;
  * the calibration id (build --info, eval JSON) is zlib.crc32 of the blob, as stored in
    its trailer.
"""
import csv
import io
import json
import os
import subprocess
import sys
import zlib

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import trim_mean

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "e2e"))
import gen_warped_grid as gen  # noqa: E402

BIN = os.environ.get("TCAL_BIN", "build/bin")


def tool(name, *args, check=True):
    res = subprocess.run([os.path.join(BIN, name), *args], capture_output=True, text=True, timeout=60)
    if check:
        assert res.returncode == 0, f"{name} {args}: exit {res.returncode}: {res.stderr}"
    return res


def read_csv(path_or_text, is_text=False):
    f = io.StringIO(path_or_text) if is_text else open(path_or_text, newline="")
    rows = [r for r in csv.reader(line for line in f if not line.startswith("#"))]
    header, body = rows[0], rows[1:]
    return header, body


def columns(header, body, names):
    idx = [header.index(n) for n in names]
    return np.array([[float(r[i]) for i in idx] for r in body])


def rot_wxyz(q):
    """w-first quaternion array -> scipy Rotation."""
    q = np.atleast_2d(q)
    return Rotation.from_quat(np.concatenate([q[:, 1:], q[:, :1]], axis=1))


def kabsch(tracked, correct):
    """R, t minimizing sum |correct - (R tracked + t)|^2 over proper rotations."""
    ct, cc = tracked.mean(axis=0), correct.mean(axis=0)
    Hm = (tracked - ct).T @ (correct - cc)
    U, _, Vt = np.linalg.svd(Hm)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cc - R @ ct


@pytest.fixture(scope="module", params=[(7, 5, 3), (4, 4, 4)], ids=lambda d: "x".join(map(str, d)))
def setup(request, tmp_path_factory):
    dims = request.param
    d = tmp_path_factory.mktemp("oracle")
    grid, test, samples, blob = d / "grid.csv", d / "test.csv", d / "samples.csv", d / "cal.tcal"
    gen.write_grid(str(grid), dims)
    gen.write_test(str(test), dims, 120, seed=5)
    gen.write_samples(str(samples), dims, 150, seed=6)
    tool("tcal-build", "-q", str(grid), "-o", str(blob))
    return dict(dims=dims, grid=str(grid), test=str(test), samples=str(samples), blob=str(blob), dir=d)


def apply(setup, level, infile):
    res = tool("tcal-apply", setup["blob"], "--level", str(level), "-i", infile)
    return read_csv(res.stdout, is_text=True)


def test_level1_matches_numpy_kabsch(setup):
    gh, gb = read_csv(setup["grid"])
    R, t = kabsch(columns(gh, gb, ["x", "y", "z"]), columns(gh, gb, ["x_correct", "y_correct", "z_correct"]))
    assert np.linalg.det(R) > 0
    sh, sb = read_csv(setup["samples"])
    oh, ob = apply(setup, 1, setup["samples"])
    p_in = columns(sh, sb, ["x", "y", "z"])
    p_out = columns(oh, ob, ["x", "y", "z"])
    want = p_in @ R.T + t
    scale = max(1.0, np.abs(want).max())
    assert np.abs(p_out - want).max() <= 1e-9 * scale
    q_in = rot_wxyz(columns(sh, sb, ["qw", "qx", "qy", "qz"]))
    q_out = rot_wxyz(columns(oh, ob, ["qw", "qx", "qy", "qz"]))
    ang = (Rotation.from_matrix(R) * q_in * q_out.inv()).magnitude()
    assert ang.max() <= 1e-9
    assert all(r[oh.index("level")] == "1" for r in ob)


def test_levels_2_3_interpolate_at_grid_points(setup):
    gh, gb = read_csv(setup["grid"])
    correct = columns(gh, gb, ["x_correct", "y_correct", "z_correct"])
    size = H_SIZE(setup["dims"])
    q_true = gen.Q_CORRECT
    for level in (2, 3):
        oh, ob = apply(setup, level, setup["grid"])  # the grid file has x,y,z,qw..qz columns
        p = columns(oh, ob, ["x", "y", "z"])
        err = np.linalg.norm(p - correct, axis=1)
        assert err.max() <= 1e-9 * size, f"level {level}: worst node error {err.max():.3g}"
        ang = (rot_wxyz(columns(oh, ob, ["qw", "qx", "qy", "qz"])) * q_true.inv()).magnitude()
        assert ang.max() <= 1e-9
        levels = np.array([int(r[oh.index("level")]) for r in ob])
        ijk = columns(gh, gb, ["i", "j", "k"])
        interior = np.all((ijk > 0) & (ijk < np.array(setup["dims"]) - 1), axis=1)
        assert np.all(levels[interior] == level)
        assert np.all(levels >= 2)


def H_SIZE(dims):
    return gen.H * (max(dims) - 1)


def numpy_stats(v):
    return {
        "mean": np.mean(v),
        "sd": np.std(v, ddof=1),
        "median": np.median(v),
        "trimmed_mean": trim_mean(v, 0.05),
        "p95": np.percentile(v, 95),  # linear, numpy's default
        "max": np.max(v),
    }


def test_eval_json_stats_match_numpy(setup):
    res = tool("tcal-eval", "--json", setup["blob"], setup["test"])
    ev = json.loads(res.stdout)
    th, tb = read_csv(setup["test"])
    n = len(tb)
    assert ev["points"] == n
    assert sum(ev["regions"].values()) == n
    assert ev["units"] == "in"
    correct = columns(th, tb, ["x_correct", "y_correct", "z_correct"])
    q_correct = rot_wxyz(columns(th, tb, ["qw_correct", "qx_correct", "qy_correct", "qz_correct"]))
    assert [lv["level"] for lv in ev["levels"]] == [1, 2, 3]
    means = []
    for lv in ev["levels"]:
        oh, ob = apply(setup, lv["level"], setup["test"])
        assert len(ob) == n
        perr = np.linalg.norm(columns(oh, ob, ["x", "y", "z"]) - correct, axis=1)
        oerr = np.degrees((rot_wxyz(columns(oh, ob, ["qw", "qx", "qy", "qz"])) * q_correct.inv()).magnitude())
        for key, errs in (("position", perr), ("orientation_deg", oerr)):
            want = numpy_stats(errs)
            got = lv[key]
            for stat, value in want.items():
                # JSON carries 10 significant digits
                assert got[stat] == pytest.approx(value, rel=2e-9, abs=1e-12), f"level {lv['level']} {key} {stat}"
        means.append(lv["position"]["mean"])
    # and the calibration helps, level by level, on this smooth warp
    assert means[2] < means[1] < means[0]


def test_calibration_id_is_crc32(setup):
    blob = open(setup["blob"], "rb").read()
    crc = zlib.crc32(blob[:-4]) & 0xFFFFFFFF
    assert int.from_bytes(blob[-4:], "little") == crc
    assert blob[:8] == b"TCALBLOB"
    assert int.from_bytes(blob[16:24], "little") == len(blob)
    info = tool("tcal-build", "--info", setup["blob"]).stdout
    ids = [ln.split()[1] for ln in info.splitlines() if ln.startswith("id ")]
    assert ids == ["%08x" % crc]
    ev = json.loads(tool("tcal-eval", "--json", setup["blob"], setup["test"]).stdout)
    assert ev["calibration"] == "%08x" % crc
    # a flipped byte changes the CRC and the tools refuse the blob
    bad = bytearray(blob)
    bad[len(bad) // 2] ^= 0x10
    p = setup["dir"] / "bad.tcal"
    p.write_bytes(bytes(bad))
    res = tool("tcal-build", "--info", str(p), check=False)
    assert res.returncode == 1 and "checksum" in res.stderr

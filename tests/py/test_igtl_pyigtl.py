"""trackcald's OpenIGTLink output against pyigtl (PyPI) and an independent raw-socket reader.

The raw reader (written here from the facts sheet /work/shared/reference/openigtlink.md)
checks every header field and the CRC-64 of every TRANSFORM and counts them: pyigtl's client
keeps only the latest message per device, so it is used for decoding, not counting. Values
are compared with the native stream (tcal-listen --csv, read at the same time): rotation from
the quaternion (scipy), translation inches -> mm, to float32 precision.
"""
import bisect
import os
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "e2e"))
from daemon_client import free_port  # noqa: E402  (a port outside the ephemeral range)
BIN = os.environ.get("TCAL_BIN")
pytestmark = pytest.mark.skipif(not BIN or not os.path.exists(os.path.join(BIN or "", "trackcald")),
                                reason="TCAL_BIN with trackcald not set")

PYIGTL = "pyigtl==0.3.4"  # pinned in tests/requirements.txt


def import_pyigtl():
    # pyigtl is a test dependency (scripts/deps --test installs it): missing is a failure, not a skip.
    try:
        import pyigtl
        return pyigtl
    except ImportError:
        pass
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", PYIGTL],
                       capture_output=True, text=True, check=False)
    try:
        import pyigtl
        return pyigtl
    except ImportError as e:
        why = "import: %s; pip install exit %d" % (e, r.returncode)
    pytest.fail(PYIGTL + " not installed and pip could not install it (run scripts/deps --test): " + why,
                pytrace=False)


# ---- an independent decoder ----------------------------------------------------------------

POLY = 0x42F0E1EBA9EA3693


def crc64(data):
    c = 0
    for b in data:
        c ^= b << 56
        for _ in range(8):
            c = ((c << 1) ^ POLY) & 0xFFFFFFFFFFFFFFFF if c & (1 << 63) else (c << 1) & 0xFFFFFFFFFFFFFFFF
    return c


def test_crc64_check_value():
    assert crc64(b"123456789") == 0x6C40DF5F0B497347


def read_exact(sock, n):
    out = b""
    while len(out) < n:
        d = sock.recv(n - len(out))
        if not d:
            raise EOFError
        out += d
    return out


def raw_reader(port, seconds, out, first_send=b""):
    """Every message for `seconds`: (device, t_seconds_float, matrix 3x4 float32)."""
    s = socket.create_connection(("127.0.0.1", port))
    s.settimeout(2)
    if first_send:
        s.sendall(first_send)
    end = time.time() + seconds
    try:
        while time.time() < end:
            hdr = read_exact(s, 58)
            version, typ, dev, ts, size, crc = struct.unpack(">H12s20sQQQ", hdr)
            assert version == 1
            assert typ == b"TRANSFORM\0\0\0"
            name = dev.rstrip(b"\0")
            assert b"\0" not in name and dev == name + b"\0" * (20 - len(name))
            assert size == 48
            body = read_exact(s, 48)
            assert crc64(body) == crc, "CRC-64 mismatch"
            vals = struct.unpack(">12f", body)
            m = np.empty((3, 4), dtype=np.float32)
            for col in range(4):
                for row in range(3):
                    m[row, col] = vals[3 * col + row]
            # upper 32 bits seconds, lower 32 bits fraction of a second
            t = (ts >> 32) + (ts & 0xFFFFFFFF) / 2.0**32
            out.append((name.decode(), t, m))
    finally:
        s.close()


# ---- daemon + native stream ----------------------------------------------------------------

class Daemon:
    def __init__(self, tmp, device, conf):
        self.sock = os.path.join(tmp, "s.sock")
        self.port = free_port()
        cp = os.path.join(tmp, "t.conf")
        with open(cp, "w") as f:
            f.write(conf)
        self.logname = os.path.join(tmp, "daemon.log")
        self.log = open(self.logname, "w")
        self.proc = subprocess.Popen([os.path.join(BIN, "trackcald"), "--config", cp, "--foreground", "--device",
                                      device, "--unix", self.sock, "--udp", "none", "--igtl",
                                      "127.0.0.1:%d" % self.port], stderr=self.log)
        for _ in range(200):
            if os.path.exists(self.sock):
                break
            assert self.proc.poll() is None, "daemon exited"
            time.sleep(0.025)
        assert os.path.exists(self.sock), "no socket in 5 s"  # created last: all listeners are up

    def logtext(self):
        self.log.flush()
        with open(self.logname) as f:
            return f.read()

    def stop(self):
        self.proc.terminate()
        try:
            rc = self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        self.log.close()
        return rc


def native_reader(d, seconds):
    # 2 s beyond the clients' window: on a loaded machine they may start or end late, and a
    # pose they get must be in the native stream.
    p = subprocess.Popen([os.path.join(BIN, "tcal-listen"), "--unix", d.sock, "--csv", "--count", "100000000",
                          "--timeout", str(seconds + 2.0)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                         text=True)
    header = p.stdout.readline()  # printed with the first pose: the native stream has begun
    holder = {}

    def run():
        out = header + p.stdout.read()  # the same buffered pipe (communicate() would lose data)
        p.wait()
        lines = out.splitlines()
        head = lines[0].split(",")
        per = {}
        for line in lines[1:]:
            f = dict(zip(head, line.split(",")))
            per.setdefault(int(f["sensor"]), []).append(
                (int(f["t_real_ns"]) * 1e-9, tuple(float(f[k]) for k in ("x", "y", "z", "qw", "qx", "qy", "qz"))))
        for v in per.values():
            v.sort()
        holder["per"] = per

    t = threading.Thread(target=run)
    t.start()
    return t, holder


def expected_matrix(pose, mm_per_unit):
    x, y, z, qw, qx, qy, qz = pose
    m = np.zeros((3, 4))
    m[:, :3] = Rotation.from_quat([qx, qy, qz, qw]).as_matrix()
    m[:, 3] = np.array([x, y, z]) * mm_per_unit
    return m


def find(per_sensor, t):
    """The native pose whose time is within 2 us of t, or None."""
    times = [p[0] for p in per_sensor]
    i = bisect.bisect_left(times, t - 2e-6)
    if i < len(times) and abs(times[i] - t) <= 2e-6:
        return i
    return None


def check_values(msgs, per, names, mm_per_unit):
    assert msgs
    got = {}
    for dev, t, m in msgs:
        sensor = names.index(dev) + 1
        i = find(per[sensor], t)
        assert i is not None, "%s at %.6f not in the native stream" % (dev, t)
        exp = expected_matrix(per[sensor][i][1], mm_per_unit)
        # float32 precision: within one float32 step (plus the double-side rounding).
        tol = np.spacing(np.abs(exp).astype(np.float32)) * 1.01 + 1e-7
        assert np.all(np.abs(m.astype(np.float64) - exp) <= tol), (dev, t, m, exp)
        got.setdefault(sensor, set()).add(i)
    return got


@pytest.fixture
def tmp():
    with tempfile.TemporaryDirectory() as d:
        yield d


NAMES = ["ProbeToTracker", "StylusToTracker"]


def test_raw_reader_counts_every_pose(tmp):
    d = Daemon(tmp, "sim:clean,sensors=2,rate=100", "[igtl]\nigtl_device_names = ProbeToTracker,StylusToTracker\n")
    msgs, polite = [], []
    try:
        t, native = native_reader(d, 3.0)
        # A second client that sends requests (GET_TRANSFORM, STT_TDATA): ignored, still served.
        req = b""
        for typ in (b"GET_TRANSFORM"[:12], b"STT_TDATA"):
            req += struct.pack(">H12s20sQQQ", 1, typ, b"", 0, 8, crc64(b"\0" * 8)) + b"\0" * 8
        th = threading.Thread(target=raw_reader, args=(d.port, 1.5, polite, req))
        th.start()
        raw_reader(d.port, 2.0, msgs)
        th.join()
        t.join()
    finally:
        assert d.stop() == 0
    assert {m[0] for m in msgs} == set(NAMES)
    got = check_values(msgs, native["per"], NAMES, 25.4)
    # zero loss: every native pose between the first and last received one, per sensor
    for sensor, idx in got.items():
        assert sorted(idx) == list(range(min(idx), max(idx) + 1)), "sensor %d lost poses" % sensor
    # Floors at about half: the sim device skips frames the loaded machine woke too late for
    # (no loss: the contiguity check above proves every published pose arrived).
    assert len(msgs) >= 2 * 100 * 1.0
    assert len(polite) >= 2 * 100 * 0.6
    check_values(polite, native["per"], NAMES, 25.4)


def test_interval_keeps_every_pose(tmp):
    # igtl_interval = 20: writes are grouped, nothing is lost, values unchanged.
    d = Daemon(tmp, "sim:clean,sensors=2,rate=200", "igtl_interval = 20\n")
    msgs = []
    try:
        t, native = native_reader(d, 2.5)
        raw_reader(d.port, 1.5, msgs)
        t.join()
    finally:
        assert d.stop() == 0
    names = ["Sensor1ToTracker", "Sensor2ToTracker"]
    got = check_values(msgs, native["per"], names, 25.4)
    for sensor, idx in got.items():
        assert sorted(idx) == list(range(min(idx), max(idx) + 1)), "sensor %d lost poses" % sensor
    assert len(msgs) >= 2 * 200 * 0.75  # about half: skipped sim frames, not losses


def test_pyigtl_client(tmp):
    pyigtl = import_pyigtl()
    d = Daemon(tmp, "sim:clean,sensors=2,rate=100", "igtl_units = m\n")
    names = ["Sensor1ToTracker", "Sensor2ToTracker"]
    try:
        t, native = native_reader(d, 2.5)
        client = pyigtl.OpenIGTLinkClient(host="127.0.0.1", port=d.port)
        got = []
        try:
            end = time.time() + 1.5
            while time.time() < end:
                for n in names:
                    m = client.wait_for_message(n, timeout=1)
                    assert m is not None, "pyigtl received nothing for " + n
                    assert m.message_type == "TRANSFORM"
                    got.append((m.device_name, m.timestamp, np.asarray(m.matrix)[:3, :]))
                time.sleep(0.05)
            bottom = np.asarray(m.matrix)[3, :]
        finally:
            client.stop()
        t.join()
    finally:
        assert d.stop() == 0
    assert list(bottom) == [0, 0, 0, 1]
    assert len(got) >= 20
    # pyigtl's float timestamps: match within 2 us (a double holds ~0.2 us at 1.8e9 s)
    check_values(got, native["per"], names, 0.0254)


def test_garbage_client_dropped_good_one_served(tmp):
    d = Daemon(tmp, "sim:clean,sensors=2,rate=100", "")
    msgs = []
    try:
        t, native = native_reader(d, 2.5)
        junk = socket.create_connection(("127.0.0.1", d.port))
        junk.sendall(b"GET / HTTP/1.1\r\nHost: localhost\r\n\r\n" + os.urandom(100))
        half = socket.create_connection(("127.0.0.1", d.port))
        half.sendall(struct.pack(">H12s", 1, b"STATUS")[:10])  # vanishes mid-header
        half.close()
        raw_reader(d.port, 1.5, msgs)
        junk.close()
        t.join()
        log = d.logtext()
    finally:
        assert d.stop() == 0
    assert "not OpenIGTLink" in log
    got = check_values(msgs, native["per"], ["Sensor1ToTracker", "Sensor2ToTracker"], 25.4)
    for sensor, idx in got.items():
        assert sorted(idx) == list(range(min(idx), max(idx) + 1))

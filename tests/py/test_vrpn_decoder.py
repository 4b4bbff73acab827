"""trackcald's VRPN output checked by an independent decoder written from the facts sheet
(/work/shared/reference/vrpn-wire.md), not from src/proto/vrpn_wire.c.

Every byte of the server's handshake (cookie, SENDER/TYPE descriptions) and of its
messages (framing, padding, Pos_Quat layout) is checked, on the direct TCP path and on the
UDP lob path (connect-back, UDP_DESCRIPTION, reports over UDP); pings get pongs; the poses
equal the native stream's (tcal-listen --csv, read at the same time) converted to metres;
clients that send garbage, vanish mid-handshake or stop reading do not disturb a good one.
"""
import os
import select
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "e2e"))
from daemon_client import free_port  # noqa: E402  (a port outside the ephemeral range)
BIN = os.environ.get("TCAL_BIN")
pytestmark = pytest.mark.skipif(not BIN or not os.path.exists(os.path.join(BIN or "", "trackcald")),
                                reason="TCAL_BIN with trackcald not set")

COOKIE = b"vrpn: ver. 07.38  0" + b"\0" * 5
INCH = 0.0254
SENDER_DESC, TYPE_DESC, UDP_DESC = -1, -2, -3


# ---- the decoder, from the facts sheet --------------------------------------------------

def pad8(n):
    return (n + 7) // 8 * 8


def frame(sender, typ, payload, sec=0, usec=0, seq=0):
    """One message: 24-byte header (length = 24 + unpadded payload), payload, zero padding."""
    hdr = struct.pack(">IIIiiI", 24 + len(payload), sec, usec, sender, typ, seq)
    return hdr + payload + b"\0" * (pad8(len(payload)) - len(payload))


def describe(which, ident, name):
    n = name.encode() + b"\0"
    return frame(ident, which, struct.pack(">I", len(n)) + n)


class Msg:
    def __init__(self, raw):
        (self.length, self.sec, self.usec, self.sender, self.type, self.seq) = struct.unpack(">IIIiiI", raw[:24])
        assert self.length >= 24
        self.payload = raw[24:self.length]
        # the padding is zeros, and the message ends on a multiple of 8
        total = 24 + pad8(self.length - 24)
        assert len(raw) == total
        assert raw[self.length:] == b"\0" * (total - self.length), "non-zero padding"


def split(buf):
    """Whole messages from the front of buf; returns (messages, rest)."""
    out = []
    while len(buf) >= 4:
        length = struct.unpack(">I", buf[:4])[0]
        assert 24 <= length < 100000, "implausible length %d" % length
        total = 24 + pad8(length - 24)
        if len(buf) < total:
            break
        out.append(Msg(buf[:total]))
        buf = buf[total:]
    return out, buf


def parse_name(payload):
    (n,) = struct.unpack(">I", payload[:4])
    assert len(payload) == 4 + n, "description payload is the length, the name and its NUL"
    assert payload[4 + n - 1] == 0 and b"\0" not in payload[4:4 + n - 1]
    return payload[4:4 + n - 1].decode()


def pos_quat(payload):
    assert len(payload) == 64, "Pos_Quat payload must be exactly 64 bytes"
    sensor, copy = struct.unpack(">ii", payload[:8])
    vals = struct.unpack(">7d", payload[8:])
    return sensor, copy, vals[:3], vals[3:]


class Peer:
    """A VRPN client's view of one connection to the server."""

    def __init__(self, sock, name="Tracker0"):
        self.sock = sock
        self.buf = b""
        self.senders = {}
        self.types = {}
        self.msgs = []
        self.udp = None
        self.name = name

    def handshake(self, describe_ping=True):
        self.sock.settimeout(5)
        got = b""
        while len(got) < 24:
            chunk = self.sock.recv(24 - len(got))
            assert chunk, "server closed during the cookie"
            got += chunk
        # every byte of the cookie: magic, two spaces, log mode '0', NUL padding
        assert got == COOKIE, got
        out = COOKIE
        if describe_ping:
            out += describe(SENDER_DESC, 5, self.name) + describe(TYPE_DESC, 9, "vrpn_Base ping_message")
        self.sock.sendall(out)

    def describe_udp(self, named_ip):
        """Take reports over UDP: a socket on 127.0.0.1, described as VRPN clients do (our
        port in the sender field, an address — here named_ip — as the payload)."""
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind(("127.0.0.1", 0))
        self.sock.sendall(frame(self.udp.getsockname()[1], UDP_DESC, named_ip.encode() + b"\0"))

    def pump(self, seconds):
        end = time.time() + seconds
        while time.time() < end:
            fds = [self.sock] + ([self.udp] if self.udp else [])
            r, _, _ = select.select(fds, [], [], max(0.0, end - time.time()))
            for fd in r:
                if fd is self.udp:
                    d = self.udp.recv(65536)
                    assert len(d) <= 1472
                    msgs, rest = split(d)
                    assert rest == b"", "a datagram holds whole messages"
                    self.take(msgs, "udp")
                else:
                    d = self.sock.recv(65536)
                    assert d, "server closed the connection"
                    msgs, self.buf = split(self.buf + d)
                    self.take(msgs, "tcp")

    def take(self, msgs, via):
        for m in msgs:
            if m.type == SENDER_DESC:
                self.senders[m.sender] = parse_name(m.payload)
            elif m.type == TYPE_DESC:
                self.types[m.sender] = parse_name(m.payload)
            else:
                assert m.type >= 0, "unexpected system message %d" % m.type
                assert m.type in self.types, "message of an undescribed type %d" % m.type
                assert m.sender in self.senders, "message from an undescribed sender %d" % m.sender
                self.msgs.append((via, m))

    def of_type(self, name):
        return [(via, m) for via, m in self.msgs if self.types[m.type] == name]

    def ping(self):
        self.sock.sendall(frame(5, 9, b""))


# ---- the daemon and the native stream --------------------------------------------------

class Daemon:
    def __init__(self, tmp, device, conf=""):
        self.tmp = tmp
        self.sock = os.path.join(tmp, "s.sock")
        self.port = free_port()
        conf_path = os.path.join(tmp, "t.conf")
        with open(conf_path, "w") as f:
            f.write(conf)
        self.log = open(os.path.join(tmp, "daemon.log"), "w+")
        self.proc = subprocess.Popen([os.path.join(BIN, "trackcald"), "--config", conf_path, "--foreground",
                                      "--device", device, "--unix", self.sock, "--udp", "none",
                                      "--vrpn", "127.0.0.1:%d" % self.port], stderr=self.log)
        for _ in range(200):
            if os.path.exists(self.sock):
                break
            assert self.proc.poll() is None, "daemon exited: " + self.logtext()
            time.sleep(0.025)
        assert os.path.exists(self.sock), "no socket in 5 s"  # created last: all listeners are up

    def logtext(self):
        self.log.flush()
        with open(self.log.name) as f:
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


@pytest.fixture
def tmp():
    with tempfile.TemporaryDirectory() as d:
        yield d


def native_reader(d, seconds):
    """tcal-listen --csv for `seconds`; returns {(sensor, t_real_us): (x,y,z,qw,qx,qy,qz)}."""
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
        rows = {}
        lines = out.splitlines()
        head = lines[0].split(",")
        for line in lines[1:]:
            f = dict(zip(head, line.split(",")))
            key = (int(f["sensor"]), int(f["t_real_ns"]) // 1000)
            rows[key] = tuple(float(f[k]) for k in ("x", "y", "z", "qw", "qx", "qy", "qz"))
        holder["rows"] = rows

    t = threading.Thread(target=run)
    t.start()
    return t, holder


def check_against_native(reports, native):
    """Every Pos_Quat equals the native pose (metres = inches x 0.0254, quat x,y,z,w), and every
    native pose inside the VRPN client's time span reached it (no loss)."""
    assert reports, "no Pos_Quat received"
    seen = set()
    for m in reports:
        sensor, copy, pos, quat = pos_quat(m.payload)
        assert copy == sensor
        key = (sensor + 1, m.sec * 1000000 + m.usec)
        assert key in native, "Pos_Quat sensor %d at %d.%06d not in the native stream" % (sensor, m.sec, m.usec)
        x, y, z, qw, qx, qy, qz = native[key]
        assert pos == pytest.approx((x * INCH, y * INCH, z * INCH), rel=1e-12, abs=1e-15)
        assert quat == (qx, qy, qz, qw)
        seen.add(key)
    lo = min(k[1] for k in seen)
    hi = max(k[1] for k in seen)
    expected = {k for k in native if lo <= k[1] <= hi}
    assert expected == seen, "%d native poses in the span, %d received" % (len(expected), len(seen))
    times = [m.sec * 1000000 + m.usec for m in reports]
    assert times == sorted(times), "reports out of time order"


def check_greeting(peer):
    assert peer.senders == {0: "Tracker0"}
    names = set(peer.types.values())
    assert {"vrpn_Tracker Pos_Quat", "vrpn_Base pong_message"} <= names


# ---- the tests ---------------------------------------------------------------------------

def test_direct_tcp_path(tmp):
    d = Daemon(tmp, "sim:clean,sensors=2,rate=100")
    try:
        t, native = native_reader(d, 2.5)
        s = socket.create_connection(("127.0.0.1", d.port))
        peer = Peer(s)
        peer.handshake()
        peer.pump(0.3)
        check_greeting(peer)
        for _ in range(3):
            peer.ping()
            peer.pump(0.2)
        peer.pump(1.0)
        s.close()
        t.join()
    finally:
        assert d.stop() == 0
    pongs = peer.of_type("vrpn_Base pong_message")
    assert len(pongs) == 3, "one pong per ping"
    for _, m in pongs:
        assert m.length == 24 and m.payload == b""
        assert peer.senders[m.sender] == "Tracker0"
    reports = [m for via, m in peer.of_type("vrpn_Tracker Pos_Quat")]
    assert all(via == "tcp" for via, _ in peer.of_type("vrpn_Tracker Pos_Quat"))
    assert len(reports) >= 200  # of about 380 (1.9 s x 100 Hz x 2); the sim skips late ticks
    assert {pos_quat(m.payload)[0] for m in reports} == {0, 1}
    check_against_native(reports, native["rows"])


def test_tcp_interval_keeps_every_pose(tmp):
    # vrpn_tcp_interval = 20: reports are written in groups, none lost, pongs still answered.
    d = Daemon(tmp, "sim:clean,sensors=2,rate=200", conf="[vrpn]\nvrpn_tcp_interval = 20\n")
    try:
        t, native = native_reader(d, 2.5)
        peer = Peer(socket.create_connection(("127.0.0.1", d.port)))
        peer.handshake()
        peer.ping()
        peer.pump(1.5)
        t.join()
    finally:
        assert d.stop() == 0
    assert len(peer.of_type("vrpn_Base pong_message")) == 1
    reports = [m for via, m in peer.of_type("vrpn_Tracker Pos_Quat")]
    assert len(reports) >= 2 * 200 * 0.75  # about half: skipped sim frames; losses are checked next
    check_against_native(reports, native["rows"])


def test_udp_lob_path(tmp):
    d = Daemon(tmp, "sim:clean,sensors=2,rate=100")
    try:
        t, native = native_reader(d, 2.5)
        lst = socket.socket()
        lst.bind(("127.0.0.1", 0))
        lst.listen(1)
        tcp_port = lst.getsockname()[1]
        lob = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        lst.settimeout(0.5)
        conn = None
        # Refused lobs first: privileged port, a hostname with a ';' -- the server must not connect.
        lob.sendto(b"127.0.0.1 80\0", ("127.0.0.1", d.port))
        lob.sendto(b"127.0.0.1;x %d\0" % tcp_port, ("127.0.0.1", d.port))
        lob.sendto(b"127.0.0.1 %d" % tcp_port, ("127.0.0.1", d.port))  # no NUL
        with pytest.raises(socket.timeout):
            lst.accept()
        for _ in range(4):  # as a VRPN client: repeat until called back
            lob.sendto(b"127.0.0.1 %d\0" % tcp_port, ("127.0.0.1", d.port))
            try:
                conn, _ = lst.accept()
                break
            except socket.timeout:
                continue
        assert conn is not None, "server did not connect back after the lob"
        peer = Peer(conn)
        peer.handshake()
        peer.describe_udp("127.0.0.1")
        peer.pump(0.3)
        check_greeting(peer)
        peer.ping()
        peer.pump(1.2)
        # a repeated lob while connected does not open a second connection
        lob.sendto(b"127.0.0.1 %d\0" % tcp_port, ("127.0.0.1", d.port))
        lst.settimeout(0.3)
        with pytest.raises(socket.timeout):
            lst.accept()
        conn.close()
        t.join()
    finally:
        assert d.stop() == 0
    assert len(peer.of_type("vrpn_Base pong_message")) == 1
    via_udp = [m for via, m in peer.of_type("vrpn_Tracker Pos_Quat") if via == "udp"]
    assert len(via_udp) >= 150, "reports should come over UDP once described"  # of about 300
    # after the first UDP report, none over TCP
    first = next(i for i, (via, m) in enumerate(peer.msgs) if via == "udp")
    assert all(via == "udp" for via, m in peer.msgs[first:] if peer.types[m.type] == "vrpn_Tracker Pos_Quat")
    check_against_native(via_udp, native["rows"])


def test_silent_clients_and_failed_connect_backs_are_let_go(tmp):
    """A client that connects and never sends its cookie holds its place for the 10 s
    handshake time only; a lob whose port nobody listens on ends in a logged failure, not a
    client slot held open."""
    d = Daemon(tmp, "sim:clean,sensors=1,rate=50")
    try:
        silent = socket.create_connection(("127.0.0.1", d.port))
        t0 = time.monotonic()
        # a TCP port with nobody listening: bind, never listen
        dead = socket.socket()
        dead.bind(("127.0.0.1", 0))
        lob = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        lob.sendto(b"127.0.0.1 %d\0" % dead.getsockname()[1], ("127.0.0.1", d.port))
        silent.settimeout(15)
        got = b""
        while True:  # the server's cookie and descriptions, then EOF
            chunk = silent.recv(65536)
            if not chunk:
                break
            got += chunk
        waited = time.monotonic() - t0
        log = d.logtext()
    finally:
        assert d.stop() == 0
    assert got.startswith(COOKIE)
    assert 9.5 <= waited <= 13.0, "closed after %.1f s (handshake time 10 s)" % waited
    assert "handshake timed out" in log, log
    assert "connect back failed: Connection refused" in log, log


def test_udp_description_cannot_aim_the_stream_elsewhere(tmp):
    """A UDP description naming another host: the reports still go to the host at the other
    end of the TCP connection (here: our socket on 127.0.0.1), never to the named one."""
    d = Daemon(tmp, "sim:clean,sensors=1,rate=100")
    try:
        s = socket.create_connection(("127.0.0.1", d.port))
        peer = Peer(s)
        peer.handshake()
        peer.describe_udp("192.0.2.77")
        peer.pump(1.0)
        s.close()
    finally:
        assert d.stop() == 0
    via_udp = [m for via, m in peer.of_type("vrpn_Tracker Pos_Quat") if via == "udp"]
    assert len(via_udp) >= 40, "reports should reach the TCP peer's host over UDP (%d)" % len(via_udp)


def test_bad_clients_do_not_disturb(tmp):
    # Small queues so the non-reading client fills its own quickly.
    d = Daemon(tmp, "sim:clean,sensors=4,rate=240", conf="[unix]\nclient_buffer = 8192\n")
    bad = []
    try:
        t, native = native_reader(d, 5.0)
        good = Peer(socket.create_connection(("127.0.0.1", d.port)))
        good.handshake()
        # vanishes mid-handshake
        v = socket.create_connection(("127.0.0.1", d.port))
        v.sendall(COOKIE[:10])
        v.close()
        # garbage instead of a cookie
        g1 = socket.create_connection(("127.0.0.1", d.port))
        g1.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")
        bad.append(g1)
        # a good cookie, then a message with an impossible length
        g2 = socket.create_connection(("127.0.0.1", d.port))
        g2.sendall(COOKIE + struct.pack(">I", 7) + b"\xff" * 40)
        bad.append(g2)
        # never reads: tiny receive buffer
        slow = socket.socket()
        slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
        slow.connect(("127.0.0.1", d.port))
        slow.sendall(COOKIE)
        bad.append(slow)
        # random bytes as lobs
        u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for i in range(50):
            u.sendto(os.urandom(i * 7 % 200 + 1), ("127.0.0.1", d.port))
        good.pump(4.0)
        t.join()
        log = d.logtext()
    finally:
        for s in bad:
            s.close()
        assert d.stop() == 0
    assert "bad cookie" in log
    assert "bad message length" in log
    assert "not reading" in log, log
    reports = [m for via, m in good.of_type("vrpn_Tracker Pos_Quat")]
    assert len(reports) >= 4 * 240 * 2  # about half: skipped sim frames; losses are checked next
    check_against_native(reports, native["rows"])

"""UDP datagram sizes against a running trackcald with 16 sensors (a frame of 16 POSEs is
1664 bytes, more than one Ethernet-sized datagram):
  * a subscriber that asked for TCW_OPT_LARGE gets it granted and receives every frame in one
    datagram (bigger than 1472 bytes), all 16 poses of a frame together, FRAME_END last;
  * one that did not gets datagrams of at most 1472 bytes, each frame in two, sensors in
    order, FRAME_END on the last;
  * both see the same frames with no sequence gap (the sendmmsg fan-out loses nothing).
"""
import os
import select
import socket
import subprocess
import sys
import tempfile
import time

import pytest

SRC = os.path.abspath(os.environ.get("TCAL_SRC", os.path.join(os.path.dirname(__file__), "..", "..")))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "e2e"))
from daemon_client import free_port  # noqa: E402  (a port outside the ephemeral range)
BIN = os.environ.get("TCAL_BIN")
sys.path.insert(0, os.path.join(SRC, "clients", "python", "src"))
from trackcal import protocol as P  # noqa: E402

SENSORS = 16


def messages(dgram):
    out = []
    for r in P.iter_datagram(dgram):
        assert r.ok, r
        out.append(r.message)
    return out


def subscribe(port, options, nonce):
    """SUBSCRIBE -> CHALLENGE -> CONFIRM -> SUBSCRIBED by hand; returns (socket, granted)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.connect(("127.0.0.1", port))
    s.settimeout(2)
    s.send(P.encode(P.Subscribe(lease_ms=10000, options=options, nonce=nonce), 1))
    deadline = time.monotonic() + 5
    cookie = None
    while time.monotonic() < deadline:
        for m in messages(s.recv(65536)):
            if isinstance(m, P.Challenge) and m.nonce == nonce and cookie is None:
                cookie = m.cookie
                s.send(P.encode(P.SubscribeConfirm(lease_ms=10000, options=options, nonce=nonce,
                                                   cookie=cookie), 2))
            elif isinstance(m, P.Subscribed) and m.nonce == nonce:
                return s, m.options
    raise AssertionError("no SUBSCRIBED")


def collect(socks, seconds):
    """Read all sockets together (none may overflow its buffer while another is read). Per
    socket: (datagram size, [POSE, ...], [seq, ...]) for every datagram holding poses, and the
    seqs of every message received."""
    out = {s: ([], []) for s in socks}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ready, _, _ = select.select(socks, [], [], 0.2)
        for s in ready:
            d = s.recv(65536)
            ms = [m for m in P.iter_datagram(d) if m.ok]
            out[s][1].extend(r.seq for r in ms)
            poses = [r.message for r in ms if isinstance(r.message, P.Pose)]
            if poses:
                out[s][0].append((len(d), poses, [r.seq for r in ms]))
    return [out[s] for s in socks]


@pytest.fixture(scope="module")
def daemon():
    if not BIN or not os.path.exists(os.path.join(BIN, "trackcald")):
        pytest.fail("TCAL_BIN must point at the build's bin directory with trackcald")
    tmp = tempfile.mkdtemp(prefix="tcal-large-")
    port = free_port()
    open(os.path.join(tmp, "empty.conf"), "w").close()
    log = open(os.path.join(tmp, "daemon.log"), "w")
    proc = subprocess.Popen([os.path.join(BIN, "trackcald"), "--config", os.path.join(tmp, "empty.conf"),
                             "--foreground", "--device", "sim:clean,sensors=%d,rate=60" % SENSORS,
                             "--level", "0", "--unix", os.path.join(tmp, "s.sock"),
                             "--udp", "127.0.0.1:%d" % port], stderr=log)
    deadline = time.monotonic() + 10
    while not os.path.exists(os.path.join(tmp, "s.sock")):
        assert proc.poll() is None and time.monotonic() < deadline, open(log.name).read()
        time.sleep(0.05)
    yield port
    proc.terminate()
    proc.wait(5)
    log.close()


def frames_of(dgrams):
    frames = {}
    for _, poses, _ in dgrams:
        for p in poses:
            frames.setdefault(p.frame, []).append(p)
    return frames


def test_large_option_gives_one_datagram_per_frame(daemon):
    big, granted_big = subscribe(daemon, P.Option.LARGE, 0x1111)
    small, granted_small = subscribe(daemon, 0, 0x2222)
    assert granted_big & P.Option.LARGE
    assert not granted_small & P.Option.LARGE
    (got_big, seq_big), (got_small, seq_small) = collect([big, small], 1.5)
    assert len(got_big) >= 30, "too few datagrams at 60 Hz"

    for size, poses, _ in got_big:
        assert len(poses) == SENSORS and len({p.frame for p in poses}) == 1
        assert [p.sensor for p in poses] == list(range(1, SENSORS + 1))
        assert poses[-1].flags & P.PoseFlag.FRAME_END
        assert not any(p.flags & P.PoseFlag.FRAME_END for p in poses[:-1])
        assert P.MAX_DGRAM < size <= P.MAX_LARGE_DGRAM
    for size, poses, _ in got_small:
        assert size <= P.MAX_DGRAM
        assert 0 < len(poses) < SENSORS
    frames = frames_of(got_small)
    whole = [f for f in frames.values() if len(f) == SENSORS]
    assert len(whole) >= 5
    for f in whole:  # a frame in two datagrams, sensors in order, FRAME_END on the last
        assert [p.sensor for p in f] == list(range(1, SENSORS + 1))
        assert f[-1].flags & P.PoseFlag.FRAME_END

    # No gaps: each subscriber's sequence numbers run on, frames follow one another.
    for seqs in (seq_big, seq_small):
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    fr = sorted(frames_of(got_big))
    assert fr == list(range(fr[0], fr[0] + len(fr)))
    big.close()
    small.close()

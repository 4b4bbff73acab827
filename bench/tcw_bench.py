"""tcw_bench — what bench_latency.py and bench_load.py share: a stdlib-only reader of the
tcw wire protocol (proto/PROTOCOL.md; written from the spec, not from the C codec), the
UDP subscription handshake, process sampling from /proc, and percentiles.

Not a client library: it decodes only what the benchmarks look at (headers, POSE frame,
sensor, t_mono and raw position; STATUS msgs_lost) and trusts nothing else."""
import os
import signal
import socket
import struct
import subprocess
import time

HDR = struct.Struct(">IHBBI")           # length, type, major, minor, seq
POSE_HEAD = struct.Struct(">IHBBI" "IHBBH")  # header + frame, sensor, level, region, flags
T_HELLO, T_POSE, T_STATUS = 0x0001, 0x0101, 0x0102
T_SUBSCRIBE, T_CHALLENGE, T_CONFIRM, T_SUBSCRIBED, T_UNSUB = 0x0201, 0x0202, 0x0203, 0x0204, 0x0205
OPT_RAW, OPT_STATUS, OPT_LARGE = 1, 2, 4
PF_FRAME_END, PF_RAW = 0x4000, 0x8000
CLK_TCK = os.sysconf("SC_CLK_TCK")


class ProtocolError(Exception):
    pass


def msg(mtype, seq, payload=b""):
    return HDR.pack(12 + len(payload), mtype, 1, 0, seq) + payload


def split(buf, off=0):
    """Complete messages in buf from off: list of (offset, length, type, seq) and the offset
    of the first incomplete byte."""
    out = []
    n = len(buf)
    while n - off >= 12:
        length, mtype, vmaj, _vmin, seq = HDR.unpack_from(buf, off)
        if length < 12 or length > 4096 or vmaj != 1:
            raise ProtocolError("bad header at %d: length %d major %d" % (off, length, vmaj))
        if n - off < length:
            break
        out.append((off, length, mtype, seq))
        off += length
    return out, off


def status_msgs_lost(buf, off):
    """msgs_lost of the STATUS message at off (payload offset 40)."""
    return struct.unpack_from(">Q", buf, off + 12 + 40)[0]


def udp_subscribe(host, port, options, nonce, lease_ms=5000, timeout=2.0):
    """SUBSCRIBE -> CHALLENGE -> CONFIRM on a fresh connected UDP socket; returns
    (socket, cookie). SUBSCRIBED arrives with the first data."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    s.bind(("127.0.0.1", 0))
    s.connect((host, port))
    s.settimeout(timeout)
    s.send(msg(T_SUBSCRIBE, 1, struct.pack(">IIQ", lease_ms, options, nonce) + bytes(16)))
    deadline = time.monotonic() + timeout
    while True:
        if time.monotonic() > deadline:
            raise ProtocolError("no CHALLENGE from %s:%d" % (host, port))
        d = s.recv(65536)
        msgs, _ = split(d)
        if msgs and msgs[0][2] == T_CHALLENGE:
            n, cookie = struct.unpack_from(">QQ", d, msgs[0][0] + 12)
            if n != nonce:
                raise ProtocolError("CHALLENGE nonce mismatch")
            break
    s.send(udp_confirm(options, nonce, cookie, lease_ms))
    return s, cookie


def udp_confirm(options, nonce, cookie, lease_ms=5000, seq=2):
    return msg(T_CONFIRM, seq, struct.pack(">IIQQ", lease_ms, options, nonce, cookie))


def udp_unsubscribe(s, cookie):
    try:
        s.send(msg(T_UNSUB, 9, struct.pack(">Q", cookie)))
    except OSError:
        pass


def free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def proc_cpu_s(pid):
    """utime + stime of pid in seconds (/proc/PID/stat fields 14 and 15)."""
    with open("/proc/%d/stat" % pid) as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def proc_rss_kib(pid):
    with open("/proc/%d/status" % pid) as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return -1


def loadavg():
    with open("/proc/loadavg") as f:
        return [float(x) for x in f.read().split()[:3]]


def percentile(sorted_vals, q):
    """Nearest-rank percentile (q in 0..100) of an ascending list."""
    if not sorted_vals:
        return float("nan")
    k = max(0, min(len(sorted_vals) - 1, int(-(-q * len(sorted_vals) // 100)) - 1))
    return sorted_vals[k]


def wait_for(path, proc, seconds=10.0):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if os.path.exists(path):
            return
        if proc.poll() is not None:
            raise RuntimeError("process exited (status %s) before %s appeared" % (proc.returncode, path))
        time.sleep(0.02)
    raise RuntimeError("%s did not appear within %.0f s" % (path, seconds))


def stop(proc, seconds=5.0):
    """SIGTERM, then SIGKILL after seconds; returns the exit status."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(seconds)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def machine():
    cpus = os.cpu_count()
    model = ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return "%d CPU(s), %s, kernel %s" % (cpus, model or "unknown CPU", os.uname().release)


def read_timing(path):
    """trackcald's TRACKCALD_TIMING report: {"frames": n, ..., "stages": {name: {n, p50, ...}}}."""
    out = {"stages": {}}
    try:
        f = open(path)
    except OSError:
        return None
    with f:
        for line in f:
            w = line.split()
            if not w or w[0].startswith("#"):
                continue
            if w[0] == "stage":
                out["stages"][w[1]] = {k: float(v) for k, v in (x.split("=") for x in w[2:])}
            elif len(w) == 2:
                out[w[0]] = int(w[1])
    return out


STAGE_TEXT = [
    ("to_encode", "read + lex + calibrate (t_mono -> encode)"),
    ("read_lex", "read + lex"),
    ("calibrate", "calibrate"),
    ("encode", "encode the frame"),
    ("first_send", "encode -> first subscriber's write"),
    ("last_send", "encode -> last subscriber's write"),
    ("per_send", "one copy + write/sendto"),
    ("in_daemon", "t_mono -> last subscriber's write"),
]


def timing_table(t):
    rows = ["| stage | n | p50 µs | p90 µs | p99 µs | max µs | mean µs |", "|---|---|---|---|---|---|---|"]
    for key, text in STAGE_TEXT:
        s = t["stages"].get(key)
        if not s or not s.get("n"):
            continue
        rows.append("| %s | %d | %.2f | %.2f | %.2f | %.1f | %.2f |" % (
            text, s["n"], s["p50"] / 1e3, s["p90"] / 1e3, s["p99"] / 1e3, s["max"] / 1e3, s["mean"] / 1e3))
    rows.append("")
    rows.append("frames %d, poses %d, copies %d, clock_gettime cost %d ns" % (
        t.get("frames", 0), t.get("poses", 0), t.get("copies", 0), t.get("clock_cost_ns", 0)))
    return rows

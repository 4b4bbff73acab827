#!/usr/bin/env python3
"""bench_outputs — what the VRPN and OpenIGTLink outputs cost trackcald, and whether every
client gets every pose.

Runs trackcald twice on the simulator (default 4 sensors at 240 Hz, 60 s each):
  1. native only: the Unix socket with one tcal-listen --csv client;
  2. native + VRPN + OpenIGTLink: the same native client, plus a VRPN client on the direct
     TCP path, a VRPN client on the UDP lob path (reports over UDP), and an OpenIGTLink client.
The daemon's CPU (utime + stime from /proc/PID/stat over the measured window) is compared,
and every client's poses are matched against the native stream by (sensor, time): a pose
the native client saw inside a client's window that the client did not get is a loss.
The native stream's own losses are gaps in its frame counter.

    python3 bench/bench_outputs.py --bin build-outputs/bin [--seconds 60] [--sensors 4] [--rate 240]
        [--calibration CAL.tcal] [--repeat N] [--interval MS]

Without --calibration the daemon publishes raw poses (level 0); with a blob of the sim's
scene (tcal-sim grid clean ... | tcal-build) it does its real work, level 3. --repeat N
alternates the two configurations N times and compares the summed CPU.
"""
import argparse
import csv
import json
import os
import select
import socket
import struct
import subprocess
import sys
import tempfile
import time

COOKIE = b"vrpn: ver. 07.38  0" + b"\0" * 5


def cpu_ticks(pid):
    with open("/proc/%d/stat" % pid) as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime, stime (fields 14, 15)


def free_port():
    for _ in range(50):
        t = socket.socket()
        t.bind(("127.0.0.1", 0))
        port = t.getsockname()[1]
        u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            u.bind(("127.0.0.1", port))
        except OSError:
            continue
        finally:
            u.close()
            t.close()
        return port
    raise RuntimeError("no free port")


def vrpn_describe(which, ident, name):
    n = name.encode() + b"\0"
    body = struct.pack(">I", len(n)) + n
    pad = (8 - len(body) % 8) % 8
    return struct.pack(">IIIiiI", 24 + len(body), 0, 0, ident, which, 0) + body + b"\0" * pad


class VrpnClient:
    """Counts Pos_Quat reports as (sensor+1, t_us)."""

    def __init__(self, port, lob):
        self.keys = []
        self.types = {}
        self.buf = b""
        self.udp = None
        self.via = "udp" if lob else "tcp"
        if lob:
            lst = socket.socket()
            lst.bind(("127.0.0.1", 0))
            lst.listen(1)
            lst.settimeout(1)
            u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            for _ in range(5):
                u.sendto(b"127.0.0.1 %d\0" % lst.getsockname()[1], ("127.0.0.1", port))
                try:
                    self.sock, _ = lst.accept()
                    break
                except socket.timeout:
                    continue
            else:
                raise RuntimeError("no connect-back after the lob")
            lst.close()
            self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.udp.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            self.udp.bind(("127.0.0.1", 0))
        else:
            self.sock = socket.create_connection(("127.0.0.1", port))
        got = b""
        self.sock.settimeout(5)
        while len(got) < 24:
            got += self.sock.recv(24 - len(got))
        assert got == COOKIE
        self.sock.sendall(COOKIE)
        if self.udp:
            ip = b"127.0.0.1\0"
            self.sock.sendall(struct.pack(">IIIiiI", 24 + len(ip), 0, 0, self.udp.getsockname()[1], -3, 0) + ip +
                              b"\0" * ((8 - len(ip) % 8) % 8))
        self.sock.setblocking(False)

    def fds(self):
        return [self.sock] + ([self.udp] if self.udp else [])

    def _parse(self, data, stream):
        off = 0
        while len(data) - off >= 24:
            length, sec, usec, sender, typ = struct.unpack_from(">IIIii", data, off)
            total = 24 + (length - 24 + 7) // 8 * 8
            if len(data) - off < total:
                break
            if typ == -2:
                n = struct.unpack_from(">I", data, off + 24)[0]
                self.types[sender] = data[off + 28:off + 28 + n - 1].decode()
            elif typ >= 0 and self.types.get(typ) == "vrpn_Tracker Pos_Quat" and length == 88:
                sensor = struct.unpack_from(">i", data, off + 24)[0]
                self.keys.append((sensor + 1, sec * 1000000 + usec))
            off += total
        return data[off:] if stream else b""

    def readable(self, fd):
        if fd is self.udp:
            self._parse(self.udp.recv(65536), False)
            return
        try:
            d = self.sock.recv(1 << 20)
        except BlockingIOError:
            return
        if not d:
            raise RuntimeError("vrpn server closed the connection")
        self.buf = self._parse(self.buf + d, True)


class IgtlClient:
    def __init__(self, port):
        self.sock = socket.create_connection(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.buf = b""
        self.keys = []
        self.names = {}

    def fds(self):
        return [self.sock]

    def readable(self, fd):
        try:
            d = self.sock.recv(1 << 20)
        except BlockingIOError:
            return
        if not d:
            raise RuntimeError("igtl server closed the connection")
        data = self.buf + d
        off = 0
        while len(data) - off >= 58:
            dev, ts, size = struct.unpack_from(">20sQQ", data, off + 14)
            if len(data) - off < 58 + size:
                break
            # device "Sensor<N>ToTracker"; time to the microsecond for matching
            name = self.names.get(dev)
            if name is None:
                name = self.names[dev] = int(dev.rstrip(b"\0")[6:-9])
            t_us = (ts >> 32) * 1000000 + ((ts & 0xFFFFFFFF) * 1000000 >> 32)
            self.keys.append((name, t_us))
            off += 58 + size
        self.buf = data[off:]


def run(bin_dir, seconds, sensors, rate, outputs, tmp, native_clients=1, which=("vrpn-tcp", "vrpn-udp", "igtl"),
        calibration=None, interval_ms=0):
    sock = os.path.join(tmp, "s.sock")
    conf = os.path.join(tmp, "b.conf")
    with open(conf, "w") as f:
        if interval_ms:
            f.write("vrpn_tcp_interval = %d\nigtl_interval = %d\n" % (interval_ms, interval_ms))
    args = [os.path.join(bin_dir, "trackcald"), "--config", conf, "--foreground", "--device",
            "sim:clean,sensors=%d,rate=%g" % (sensors, rate), "--unix", sock, "--udp", "none", "--log-level", "notice"]
    if calibration:
        args += ["--calibration", calibration]
    vport = iport = None
    if outputs:
        vport, iport = free_port(), free_port()
        args += ["--vrpn", "127.0.0.1:%d" % vport, "--igtl", "127.0.0.1:%d" % iport]
    log = open(os.path.join(tmp, "daemon-%s.log" % ("all" if outputs else "native")), "w")
    d = subprocess.Popen(args, stderr=log)
    try:
        for _ in range(200):
            if os.path.exists(sock):
                break
            time.sleep(0.025)
        csv_path = os.path.join(tmp, "native.csv")
        listen = subprocess.Popen([os.path.join(bin_dir, "tcal-listen"), "--unix", sock, "--csv", "--count",
                                   "1000000000", "--timeout", str(seconds + 4)],
                                  stdout=open(csv_path, "w"), stderr=subprocess.DEVNULL)
        extra = [subprocess.Popen([os.path.join(bin_dir, "tcal-listen"), "--unix", sock, "--csv", "--count",
                                   "1000000000", "--timeout", str(seconds + 4)],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                 for _ in range(native_clients - 1)]
        time.sleep(0.5)
        clients = {}
        if outputs:
            make = {"vrpn-tcp": lambda: VrpnClient(vport, False), "vrpn-udp": lambda: VrpnClient(vport, True),
                    "igtl": lambda: IgtlClient(iport)}
            clients = {name: make[name]() for name in which}
        fdmap = {fd: c for c in clients.values() for fd in c.fds()}
        end_warm = time.time() + 1.0
        t0 = c0 = None
        end = end_warm + seconds
        while True:
            now = time.time()
            if t0 is None and now >= end_warm:
                t0, c0 = now, cpu_ticks(d.pid)
            if now >= end:
                break
            if fdmap:
                r, _, _ = select.select(list(fdmap), [], [], min(0.5, end - now))
                for fd in r:
                    fdmap[fd].readable(fd)
            else:
                time.sleep(min(0.5, end - now))
        t1, c1 = time.time(), cpu_ticks(d.pid)
        # drain what is in flight, then stop the clients and the native reader
        drain = time.time() + 0.3
        while fdmap and time.time() < drain:
            r, _, _ = select.select(list(fdmap), [], [], 0.05)
            for fd in r:
                fdmap[fd].readable(fd)
        for c in clients.values():
            for fd in c.fds():
                fd.close()
        listen.wait()
        for p in extra:
            p.wait()
    finally:
        d.terminate()
        d.wait(10)
        log.close()
    native = {}
    frames = {}
    with open(csv_path) as f:
        for r in csv.DictReader(f):
            key = (int(r["sensor"]), int(r["t_real_ns"]) // 1000)
            native[key] = 1
            frames.setdefault(int(r["sensor"]), []).append(int(r["frame"]))
    native_lost = sum(max(0, b - a - 1) for fr in frames.values() for a, b in zip(fr, fr[1:]))
    res = {"outputs": outputs, "cpu_s": (c1 - c0) / os.sysconf("SC_CLK_TCK"), "wall_s": t1 - t0,
           "native_poses": len(native), "native_lost": native_lost, "clients": {}}
    res["cpu_pct"] = 100.0 * res["cpu_s"] / res["wall_s"]
    for name, c in clients.items():
        got = set(c.keys)
        lo = min(k[1] for k in got)
        hi = max(k[1] for k in got)
        expected = {k for k in native if lo <= k[1] <= hi}
        # IGTL times are rounded through 1/2^32 s: allow 1 us either way when matching.
        if name == "igtl":
            fuzzy = set()
            for k in got:
                for dt in (0, -1, 1):
                    if (k[0], k[1] + dt) in native:
                        fuzzy.add((k[0], k[1] + dt))
                        break
            matched = fuzzy
        else:
            matched = got & set(native)
        res["clients"][name] = {"poses": len(c.keys), "distinct": len(got), "in_native": len(matched),
                                "lost": len(expected - matched), "window_s": (hi - lo) / 1e6}
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", required=True, help="build bin directory (trackcald, tcal-listen)")
    ap.add_argument("--seconds", type=float, default=60)
    ap.add_argument("--sensors", type=int, default=4)
    ap.add_argument("--rate", type=float, default=240)
    ap.add_argument("--json", help="write the results here too")
    ap.add_argument("--clients", default="vrpn-tcp,vrpn-udp,igtl",
                    help="foreign clients of the second run (default all three)")
    ap.add_argument("--interval", type=int, default=0,
                    help="vrpn_tcp_interval and igtl_interval in ms for the second run (default 0)")
    ap.add_argument("--calibration", help="calibration blob for both runs (default none: level 0)")
    ap.add_argument("--baseline-native-clients", type=int, default=1,
                    help="native clients in the first run (default 1; the second run always has 1)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="run the pair of configurations this many times, alternating (the machine's "
                         "noise is large against one pair); the figure is the ratio of the summed CPU")
    a = ap.parse_args()
    if a.repeat < 1:
        ap.error("--repeat must be at least 1")
    pairs = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(a.repeat):
            base = run(a.bin, a.seconds, a.sensors, a.rate, False, tmp, a.baseline_native_clients,
                       calibration=a.calibration)
            full = run(a.bin, a.seconds, a.sensors, a.rate, True, tmp, 1, a.clients.split(","), a.calibration,
                       a.interval)
            pairs.append((base, full))
    print("trackcald sim:clean, %d sensors at %g Hz, %g s per configuration, calibration %s, "
          "vrpn_tcp_interval = igtl_interval = %d ms, %d pair(s)" % (
              a.sensors, a.rate, a.seconds, a.calibration or "none (level 0)", a.interval, a.repeat))
    ok = True
    for i, (base, full) in enumerate(pairs):
        for r in (base, full):
            print("  %d %-22s daemon CPU %6.2f s in %5.1f s = %5.2f %%   native poses %d, native lost %d" % (
                i + 1, "native + " + a.clients if r["outputs"] else "native only x%d" % a.baseline_native_clients,
                r["cpu_s"], r["wall_s"], r["cpu_pct"], r["native_poses"], r["native_lost"]))
            for name, c in r["clients"].items():
                print("        %-9s poses %7d (distinct %d, matching native %d)  lost %d  over %.1f s" % (
                    name, c["poses"], c["distinct"], c["in_native"], c["lost"], c["window_s"]))
        r1 = full["cpu_s"] / base["cpu_s"] if base["cpu_s"] > 0 else float("inf")
        print("    pair %d ratio %.2f" % (i + 1, r1))
        ok = ok and all(c["lost"] == 0 and c["in_native"] == c["distinct"] == c["poses"]
                        for c in full["clients"].values()) and base["native_lost"] == 0 and full["native_lost"] == 0
    sb = sum(b["cpu_s"] for b, _ in pairs)
    sf = sum(f["cpu_s"] for _, f in pairs)
    ratio = sf / sb if sb > 0 else float("inf")
    each = sorted(f["cpu_s"] / b["cpu_s"] for b, f in pairs if b["cpu_s"] > 0)
    print("  CPU ratio (with outputs / native only, summed over %d pair(s)): %.2f (target <= 1.5); "
          "pairs %s" % (a.repeat, ratio, ", ".join("%.2f" % x for x in each)))
    ok = ok and ratio <= 1.5
    print("  RESULT: %s" % ("PASS" if ok else "FAIL"))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"pairs": [{"native_only": b, "with_outputs": f_} for b, f_ in pairs], "cpu_ratio": ratio,
                       "pass": ok}, f, indent=1)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

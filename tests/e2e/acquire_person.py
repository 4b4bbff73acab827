#!/usr/bin/env python3
"""acquire_person.py — stands in for the person at the calibration apparatus.

Runs `tcal-acquire ARGS...` (everything after `--`) with pipes, reads its machine-readable
lines and moves the emulator's TRUE sensor pose through the tcal-sim serve control socket:
  PLACE i j k x y z          -> sensor at (x,y,z) + per-placement jitter, orientation
                                q_correct of the scene (times a jitter rotation)
  PLACE-TEST n x y z qw..qz  -> that pose (+ jitter)
  ROTATE 0|a|b ax ay az      -> at --rot-center, q_correct rotated by --rot-deg about the axis
                                (in the user frame: q = rot(axis) * q_correct)
In --batch mode without --auto it answers each PLACE/ROTATE with 'next' (and can send a
'redo' once with --redo-at N). --kill-after S: SIGKILL tcal-acquire S seconds after start.
Prints one JSON summary line: accepted points, exit code, killed or not.
"""
import argparse
import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time


def qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def qaxis(axis, deg):
    n = math.sqrt(sum(c * c for c in axis))
    h = math.radians(deg) / 2
    return (math.cos(h),) + tuple(math.sin(h) * c / n for c in axis)


def qnorm(q):
    n = math.sqrt(sum(c * c for c in q))
    return tuple(c / n for c in q)


def scene_params(tcal_sim, scene):
    out = subprocess.run([tcal_sim, "show", scene], check=True, capture_output=True, text=True).stdout
    p = {"jitter": (0.0, 0.0), "q_correct": (1.0, 0.0, 0.0, 0.0)}
    for line in out.splitlines():
        w = line.split()
        if not w or w[0].startswith("#"):
            continue
        if w[0] == "jitter":
            p["jitter"] = (float(w[1]), float(w[2]))
        elif w[0] == "q_correct":
            p["q_correct"] = qnorm(tuple(float(x) for x in w[1:5]))
    return p


class Emulator:
    def __init__(self, path):
        self.s = socket.socket(socket.AF_UNIX)
        self.s.connect(path)
        self.s.settimeout(5)
        self.f = self.s.makefile("r")

    def pose(self, p, q):
        cmd = "pose 0 %.9f %.9f %.9f %.12f %.12f %.12f %.12f\n" % (tuple(p) + tuple(q))
        self.s.sendall(cmd.encode())
        r = self.f.readline().strip()
        if not r.startswith("ok"):
            sys.exit("emulator said: %r to %r" % (r, cmd))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--control", required=True)
    ap.add_argument("--tcal-sim", required=True)
    ap.add_argument("--scene", required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-jitter", action="store_true")
    ap.add_argument("--kill-after", type=float, default=0)
    ap.add_argument("--redo-at", type=int, default=-1, help="send 'redo' after the N-th accepted point")
    ap.add_argument("--rot-center", default="12.3,8.2,4.1")
    ap.add_argument("--rot-deg", type=float, default=30)
    ap.add_argument("--log", default=None, help="copy tcal-acquire's stdout here")
    ap.add_argument("cmd", nargs=argparse.REMAINDER)
    a = ap.parse_args()
    cmd = a.cmd[1:] if a.cmd and a.cmd[0] == "--" else a.cmd
    sp = scene_params(a.tcal_sim, a.scene)
    rng = random.Random(a.seed)
    jp, jr = (0.0, 0.0) if a.no_jitter else sp["jitter"]
    qc = sp["q_correct"]
    emu = Emulator(a.control)

    def place(p, q):
        p = [c + rng.gauss(0, jp) for c in p]
        if jr > 0:
            for axis in ((1, 0, 0), (0, 1, 0), (0, 0, 1)):
                q = qmul(qaxis(axis, rng.gauss(0, jr)), q)
        emu.pose(p, q)

    auto = "--auto" in cmd
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
    killed = [False]
    if a.kill_after > 0:
        def killer():
            time.sleep(a.kill_after)
            if proc.poll() is None:
                killed[0] = True
                os.kill(proc.pid, signal.SIGKILL)
        threading.Thread(target=killer, daemon=True).start()
    log = open(a.log, "a") if a.log else None
    accepted, qcorrect, done, n_acc, redo_sent, pending_redo = [], None, None, 0, False, False
    center = [float(x) for x in a.rot_center.split(",")]

    def send(s):
        try:
            proc.stdin.write(s + "\n")
            proc.stdin.flush()
        except (BrokenPipeError, OSError):
            pass

    for line in proc.stdout:
        if log:
            log.write(line)
            log.flush()
        w = line.split()
        if not w:
            continue
        if w[0] == "PLACE" and pending_redo:
            pending_redo = False
            send("redo")  # instead of placing: go back to the point just accepted
        elif w[0] == "PLACE":
            place([float(x) for x in w[4:7]], qc)
            if not auto:
                send("next")
        elif w[0] == "PLACE-TEST":
            place([float(x) for x in w[2:5]], qnorm(tuple(float(x) for x in w[5:9])))
            if not auto:
                send("next")
        elif w[0] == "ROTATE":
            q = qc if w[1] == "0" else qmul(qaxis([float(x) for x in w[2:5]], a.rot_deg), qc)
            place(center, q)
            if not auto:
                send("next")
        elif w[0] == "ACCEPTED":
            accepted.append(" ".join(w[1:]))
            n_acc += 1
            if n_acc == a.redo_at and not redo_sent and not auto:
                redo_sent = True
                pending_redo = True
        elif w[0] == "QCORRECT":
            qcorrect = w[1]
        elif w[0] in ("DONE", "INCOMPLETE"):
            done = w[0]
    proc.wait()
    print(json.dumps({"exit": proc.returncode, "killed": killed[0], "accepted": len(accepted),
                      "accepted_ijk": [" ".join(x.split()[:3]) for x in accepted],
                      "qcorrect": qcorrect, "end": done}))


if __name__ == "__main__":
    main()

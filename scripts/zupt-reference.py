#!/usr/bin/env python3
"""A plain zero-velocity-aided INS, as OpenShoe publishes it, to see what a recording's own
source method gives on it: a check from outside the tracker.

  pip install numpy
  scripts/zupt-reference.py ../shared/data/NAME.csv [--gamma G] [--window N]

The method (Skog, Nilsson et al., OpenShoe, 2010-2011), written here from its description:
a 9-state Kalman filter (position, velocity, attitude error; no sensor biases), a GLRT
stance detector over a window of N samples (sigma_a 0.01 m/s^2, sigma_g 0.1 deg/s,
stance when the statistic is under gamma), a zero-velocity update at every stance sample
(sigma 0.01 m/s), process noise 0.5 m/s^2 and 0.5 deg/s per sample, and the tilt from the
first 20 samples. The defaults are OpenShoe's published settings (gamma 5000, N 3).

Prints the stances (a new one starts after at least 0.2 s of motion), the path length
through them, and the last stance's offset from the first (m: along the sensor's x axis at
the start, levelled; to its left; up), and as a closure, % of the path.
"""

import argparse
import csv
import math

import numpy as np

SIGMA_A = 0.01
SIGMA_G = math.radians(0.1)
MIN_SWING_S = 0.2


def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("csv")
    p.add_argument("--gamma", type=float, default=5000.0)
    p.add_argument("--window", type=int, default=3)
    args = p.parse_args()
    with open(args.csv) as f:
        d = np.array([[float(x) for x in r[:7]] for r in list(csv.reader(f))[1:]])
    t, acc, gyr = d[:, 0], d[:, 1:4], d[:, 4:7]
    n, w = len(t), args.window
    ts = float(np.median(np.diff(t)))
    g = float(np.mean(np.linalg.norm(acc[: max(20, int(1.0 / ts))], axis=1)))

    # GLRT: stance where the window's rates are near zero and its specific force is
    # gravity along the window's mean direction
    zupt = np.zeros(n, bool)
    for k in range(n - w + 1):
        a, r = acc[k : k + w], gyr[k : k + w]
        u = a.mean(0) / np.linalg.norm(a.mean(0))
        stat = (np.sum(r * r) / SIGMA_G**2 + np.sum((a - g * u) ** 2) / SIGMA_A**2) / w
        if stat < args.gamma:
            zupt[k : k + w] = True

    # tilt from the first 20 samples; navigation frame z up, x the sensor's x levelled
    m = acc[:20].mean(0)
    roll = math.atan2(m[1], m[2])
    pitch = math.atan2(-m[0], math.hypot(m[1], m[2]))
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    rot = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]]) @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    pos, vel = np.zeros(3), np.zeros(3)
    cov = np.diag([1e-10] * 6 + [math.radians(0.1) ** 2] * 3)
    q = np.diag([0.5**2] * 3 + [math.radians(0.5) ** 2] * 3)
    h = np.zeros((3, 9))
    h[:, 3:6] = np.eye(3)
    r_zupt = np.eye(3) * 0.01**2
    gravity = np.array([0.0, 0.0, -g])
    stances, moving_since, in_stance = [pos.copy()], None, True
    for k in range(1, n):
        dt = t[k] - t[k - 1]
        phi = gyr[k] * dt
        angle = np.linalg.norm(phi)
        if angle > 0:
            kx = skew(phi / angle)
            rot = rot @ (np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx)
        fn = rot @ acc[k]
        a = fn + gravity
        pos = pos + vel * dt + 0.5 * a * dt * dt
        vel = vel + a * dt
        f = np.eye(9)
        f[0:3, 3:6] = np.eye(3) * dt
        f[3:6, 6:9] = skew(fn) * dt
        gm = np.zeros((9, 6))
        gm[3:6, 0:3] = rot * dt
        gm[6:9, 3:6] = -rot * dt
        cov = f @ cov @ f.T + gm @ q @ gm.T
        if zupt[k]:
            gain = cov @ h.T @ np.linalg.inv(h @ cov @ h.T + r_zupt)
            dx = gain @ -vel
            pos, vel = pos + dx[0:3], vel + dx[3:6]
            rot = (np.eye(3) - skew(dx[6:9])) @ rot
            u, _, vt = np.linalg.svd(rot)
            rot = u @ vt
            cov = (np.eye(9) - gain @ h) @ cov
            cov = (cov + cov.T) / 2
            if not in_stance:
                if moving_since is not None and t[k] - moving_since >= MIN_SWING_S:
                    stances.append(pos.copy())
                else:
                    stances[-1] = pos.copy()
                in_stance = True
            else:
                stances[-1] = pos.copy()
        elif in_stance:
            in_stance, moving_since = False, t[k]
    s = np.array(stances)
    path = float(np.sum(np.linalg.norm(np.diff(s[:, :2], axis=0), axis=1)))
    end = s[-1] - s[0]
    closure = 100 * math.hypot(end[0], end[1]) / path
    print(
        f"gamma {args.gamma:g}, window {w}: {len(s)} stances, path {path:.2f} m, "
        f"end {end[0]:+.3f} x {end[1]:+.3f} left {end[2]:+.3f} up m, closure {closure:.3f} %"
    )


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""How high above the point it rolls about a foot-mounted sensor sits, from the stances.

  scripts/roll-height.py ../shared/data/NAME.csv [THRESHOLD_RAD_S]

In each walking stance (gyro norm under the threshold, default 0.9 rad/s, for 0.06 to 1 s;
the standing start's mean rate removed) the attitude is carried from the stillest sample
(tilt from its specific force) and the specific force integrated into a velocity from the
stance's first sample. A foot rolling at w carries a sensor h above its pivot at
h (R w) x up: the horizontal velocity, with a constant and a linear drift removed per
stance, is regressed on that, per stance and pooled. Prints h (m), and the median over
the stances of their least rate (how much the foot still rolls at its stillest).
"""

import csv
import math
import statistics
import sys


def increment(w, dt):
    th = math.sqrt(sum(x * x for x in w)) * abs(dt)
    if th < 1e-12:
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    k = [x * dt / th for x in w]
    c, s, v = math.cos(th), math.sin(th), 1 - math.cos(th)
    kx, ky, kz = k
    return [
        [c + kx * kx * v, kx * ky * v - kz * s, kx * kz * v + ky * s],
        [ky * kx * v + kz * s, c + ky * ky * v, ky * kz * v - kx * s],
        [kz * kx * v - ky * s, kz * ky * v + kx * s, c + kz * kz * v],
    ]


def mat(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def vec(a, x):
    return [sum(a[i][k] * x[k] for k in range(3)) for i in range(3)]


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def level(f):
    """Body to North-East-Down with yaw 0, so that R f points up: (0, 0, -|f|)."""
    n = math.sqrt(sum(x * x for x in f))
    u = [x / n for x in f]
    roll = math.atan2(-u[1], -u[2])
    pitch = math.atan2(u[0], math.hypot(u[1], u[2]))
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    return [[cp, sp * sr, sp * cr], [0.0, cr, -sr], [-sp, cp * sr, cp * cr]]


def detrended(t, y):
    tm, ym = statistics.mean(t), statistics.mean(y)
    tt = [x - tm for x in t]
    slope = sum(a * (c - ym) for a, c in zip(tt, y)) / sum(a * a for a in tt)
    return [c - ym - slope * a for a, c in zip(tt, y)]


def main():
    path = sys.argv[1]
    threshold = float(sys.argv[2]) if len(sys.argv) > 2 else 0.9
    with open(path) as f:
        rows = [[float(v) for v in r[:7]] for r in list(csv.reader(f))[1:]]
    bias = [statistics.mean(r[i] for r in rows[:100]) for i in (4, 5, 6)]
    g = statistics.mean(math.sqrt(r[1] ** 2 + r[2] ** 2 + r[3] ** 2) for r in rows[:100])
    rate = lambda i: math.sqrt(sum((rows[i][4 + j] - bias[j]) ** 2 for j in range(3)))
    stances, cur = [], []
    for i in range(len(rows)):
        if rate(i) < threshold:
            cur.append(i)
        else:
            if len(cur) >= 2 and 0.06 <= rows[cur[-1]][0] - rows[cur[0]][0] <= 1.0:
                stances.append(cur)
            cur = []
    num = den = 0.0
    per_stance = []
    least = [rate(min(s, key=rate)) for s in stances[1:]]
    for s in stances[1:]:
        k0 = min(s, key=rate)
        near = range(max(s[0], k0 - 2), min(s[-1], k0 + 2) + 1)
        r = level([statistics.mean(rows[i][1 + j] for i in near) for j in range(3)])
        for i in range(k0, s[0], -1):  # back to the stance's first sample
            w = [rows[i][4 + j] - bias[j] for j in range(3)]
            r = mat(r, increment(w, -(rows[i][0] - rows[i - 1][0])))
        v = [0.0, 0.0, 0.0]
        t, vel, exp = [], [], []
        for n, i in enumerate(s):
            w = [rows[i][4 + j] - bias[j] for j in range(3)]
            if n > 0:
                dt = rows[i][0] - rows[i - 1][0]
                r = mat(r, increment(w, dt))
                a = vec(r, rows[i][1:4])
                v = [v[0] + a[0] * dt, v[1] + a[1] * dt, v[2] + (a[2] + g) * dt]
            t.append(rows[i][0])
            vel.append(v[:2])
            exp.append(cross(vec(r, w), [0.0, 0.0, -1.0])[:2])
        if len(t) < 8:
            continue
        nn = dd = 0.0
        for c in (0, 1):
            vr = detrended(t, [x[c] for x in vel])
            ur = detrended(t, [x[c] for x in exp])
            nn += sum(a * b for a, b in zip(vr, ur))
            dd += sum(b * b for b in ur)
        num, den = num + nn, den + dd
        if dd > 0:
            per_stance.append(nn / dd)
    per_stance.sort()
    q = lambda f: per_stance[int(f * (len(per_stance) - 1))]
    print(
        f"{path}: {len(per_stance)} stances, pooled h {num / den:.3f} m, "
        f"per stance median {q(0.5):.3f} (quartiles {q(0.25):.3f} to {q(0.75):.3f}); "
        f"least rate in a stance, median {statistics.median(least):.3f} rad/s"
    )


if __name__ == "__main__":
    main()

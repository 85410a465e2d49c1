"""numba: the event-driven systems of ``bench --events`` as a user would write them for one
system each — closed-form event times, the reflection by hand — with ``prange`` over the
systems. Imported only when numba is installed; each loop compiles at its first call."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange


@njit(parallel=True, fastmath=False)
def ellipse(q, v, a, b, events):
    """Points in the ellipse (x/a)² + (y/b)² ≤ 1, ``events`` bounces each."""
    out = np.empty_like(q)
    ia2, ib2 = 1.0 / (a * a), 1.0 / (b * b)
    for i in prange(q.shape[0]):
        x, y, vx, vy = q[i, 0], q[i, 1], v[i, 0], v[i, 1]
        for _ in range(events):
            aa = vx * vx * ia2 + vy * vy * ib2
            bb = 2.0 * (x * vx * ia2 + y * vy * ib2)
            cc = x * x * ia2 + y * y * ib2 - 1.0
            sq = math.sqrt(max(bb * bb - 4.0 * aa * cc, 0.0))
            r = -0.5 * (bb + math.copysign(sq, bb))
            t = max(r / aa, cc / r)
            x += vx * t
            y += vy * t
            nx, ny = x * ia2, y * ib2
            f = 2.0 * (vx * nx + vy * ny) / (nx * nx + ny * ny)
            vx -= f * nx
            vy -= f * ny
        out[i, 0], out[i, 1] = x, y
    return out


@njit(inline="always")
def _circle_exit(x, y, vx, vy, cx, r):
    """The larger root of |p + v t − (cx, 0)|² = r² (leaving a disk from inside)."""
    dx = x - cx
    aa = vx * vx + vy * vy
    bb = 2.0 * (dx * vx + y * vy)
    cc = dx * dx + y * y - r * r
    disc = bb * bb - 4.0 * aa * cc
    if disc < 0.0:
        return math.inf
    sq = math.sqrt(disc)
    rr = -0.5 * (bb + math.copysign(sq, bb))
    return max(rr / aa, cc / rr)


@njit(parallel=True, fastmath=False)
def stadium(q, v, half, radius, events):
    """Points in the stadium: the sides y = ±radius for |x| ≤ half, the caps about (±half, 0)."""
    out = np.empty_like(q)
    for i in prange(q.shape[0]):
        x, y, vx, vy = q[i, 0], q[i, 1], v[i, 0], v[i, 1]
        for _ in range(events):
            t = math.inf
            nx = ny = 0.0
            if vy != 0.0:
                ts = ((radius if vy > 0 else -radius) - y) / vy
                if ts > 1e-12 and abs(x + vx * ts) <= half:
                    t, nx, ny = ts, 0.0, 1.0
            for cx in (-half, half):
                tc = _circle_exit(x, y, vx, vy, cx, radius)
                xe = x + vx * tc
                if 1e-12 < tc < t and (xe - cx) * cx >= 0.0:
                    t = tc
                    nx, ny = xe - cx, y + vy * tc
            x += vx * t
            y += vy * t
            f = 2.0 * (vx * nx + vy * ny) / (nx * nx + ny * ny)
            vx -= f * nx
            vy -= f * ny
        out[i, 0], out[i, 1] = x, y
    return out


@njit(fastmath=False, inline="always")
def _galperin(x1, big):
    """The collisions of Galperin's blocks: the small one (mass 1) at rest at ``x1``, the big
    one at x = 2 moving at −1."""
    x2, v1, v2 = 2.0, 0.0, -1.0
    m1, m2 = 1.0, big
    count = 0
    while True:
        tw = -x1 / v1 if v1 < 0.0 else math.inf
        tb = (x2 - x1) / (v1 - v2) if v1 > v2 else math.inf
        if tw == math.inf and tb == math.inf:
            return count
        t = min(tw, tb)
        x1 += v1 * t
        x2 += v2 * t
        if tw <= tb:
            v1 = -v1
        else:
            s = m1 + m2
            a, b = v1, v2
            v1 = ((m1 - m2) * a + 2.0 * m2 * b) / s
            v2 = ((m2 - m1) * b + 2.0 * m1 * a) / s
        count += 1


@njit(fastmath=False)
def galperin(big):
    """Galperin's blocks, the small one at x = 1: the number of collisions."""
    return _galperin(1.0, big)


@njit(parallel=True, fastmath=False)
def galperin_batch(x1, big):
    """Galperin's blocks from each start ``x1`` of the small one: the collisions of each."""
    out = np.empty(x1.shape[0], dtype=np.int64)
    for i in prange(x1.shape[0]):
        out[i] = _galperin(x1[i], big)
    return out


@njit(parallel=True, fastmath=False)
def disks(q, v, radius, side, events):
    """Equal unit-mass disks in the box [0, side]², all walls and pairs checked each event."""
    out = np.empty_like(q)
    k = q.shape[1] // 2
    for s in prange(q.shape[0]):
        x = q[s].copy()
        u = v[s].copy()
        for _ in range(events):
            t = math.inf
            kind, a, b = 0, 0, 0
            for i in range(2 * k):
                if u[i] < 0.0:
                    tw = (radius - x[i]) / u[i]
                elif u[i] > 0.0:
                    tw = (side - radius - x[i]) / u[i]
                else:
                    continue
                if tw < t:
                    t, kind, a = tw, 0, i
            for i in range(k):
                for j in range(i + 1, k):
                    dx, dy = x[2 * j] - x[2 * i], x[2 * j + 1] - x[2 * i + 1]
                    dvx, dvy = u[2 * j] - u[2 * i], u[2 * j + 1] - u[2 * i + 1]
                    bb = dx * dvx + dy * dvy
                    if bb >= 0.0:
                        continue
                    vv = dvx * dvx + dvy * dvy
                    cc = dx * dx + dy * dy - 4.0 * radius * radius
                    disc = bb * bb - vv * cc
                    if disc <= 0.0:
                        continue
                    tp = cc / (-bb + math.sqrt(disc))
                    if tp < t:
                        t, kind, a, b = tp, 1, i, j
            for i in range(2 * k):
                x[i] += u[i] * t
            if kind == 0:
                u[a] = -u[a]
            else:
                i, j = a, b
                dx, dy = x[2 * j] - x[2 * i], x[2 * j + 1] - x[2 * i + 1]
                f = ((u[2 * j] - u[2 * i]) * dx + (u[2 * j + 1] - u[2 * i + 1]) * dy) / (
                    dx * dx + dy * dy
                )
                u[2 * i] += f * dx
                u[2 * i + 1] += f * dy
                u[2 * j] -= f * dx
                u[2 * j + 1] -= f * dy
        out[s] = x
    return out

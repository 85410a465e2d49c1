"""Draw docs/events.png: a trajectory in Bunimovich's stadium, Newton's cradle passing the
impulse down the line, and a ball coming to rest (``python docs/events_figure.py``)."""

from __future__ import annotations

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from carom.events import systems


def main(out: pathlib.Path) -> None:
    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    s = systems.stadium(seed=4)
    run = s.simulate(max_events=60, log="states")
    pts = np.vstack([s.q, run.log.q])
    th = np.linspace(-np.pi / 2, np.pi / 2, 100)
    ax[0].plot(np.r_[1 + np.cos(th), -1 - np.cos(th), 1 + np.cos(th[0])],
               np.r_[np.sin(th), -np.sin(th), np.sin(th[0])], "k", lw=1.5)
    ax[0].plot(pts[:, 0], pts[:, 1], lw=0.8)
    ax[0].set_aspect("equal")
    ax[0].set_title("a point in Bunimovich's stadium, 60 bounces")
    c = systems.newtons_cradle(5, moving=2)
    run = c.simulate(t_final=3.0, log="states")
    v = np.vstack([c.v, run.log.v])
    k = np.arange(len(v))
    for b in range(5):
        ax[1].step(k, v[:, b] + 0.015 * b, where="post", label=f"ball {b + 1}")
    ax[1].set_xlabel("impact (all at t = 1, one contact at a time)")
    ax[1].set_ylabel("velocity (offset per ball)")
    ax[1].set_title("Newton's cradle, two balls in: two leave")
    ax[1].legend(fontsize=8)
    b = systems.bouncing_ball(1.0, restitution=0.7)
    run = b.simulate(max_events=10**6, log=True)
    tt = np.linspace(0, float(run.t), 2000)
    times = np.r_[0.0, run.log.time]
    g = 9.81
    h = []
    for x in tt:
        k = np.searchsorted(times, x, side="right") - 1
        t0 = times[k]
        v0 = 0.0 if k == 0 else g * b.facts["first_impact"] * 0.7**k
        h0 = 1.0 if k == 0 else 0.0
        h.append(h0 + v0 * (x - t0) - 0.5 * g * (x - t0) ** 2)
    ax[2].plot(tt, np.maximum(h, 0))
    ax[2].axvline(b.facts["rest_time"], color="k", ls=":", lw=1)
    ax[2].set_xlabel("time")
    ax[2].set_ylabel("height")
    ax[2].set_title(f"e = 0.7: at rest (ZENO) at t = {float(run.t):.6f}")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main(pathlib.Path(__file__).with_name("events.png"))

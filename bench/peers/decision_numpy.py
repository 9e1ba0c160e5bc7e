#!/usr/bin/env python3
"""The expert decision in numpy + scipy, the peer of `mrta bench decision --peer`.

    python3 bench/peers/decision_numpy.py SCENARIO.json [--reps 31]

The state is the first decision of the episode (robot 0 at t = 0, every robot at the depot
with its full range and payload, every task open), the largest bigraph. The weights are
SPEC 4.1's, vectorised: omega = l * exp(-f / alpha) with f = d / v (arrival), l = range - d -
d(task, depot), an edge where f <= deadline and l >= 0, times the tie-break 1 + 1e-9 h(k, i);
the matching is scipy's linear_sum_assignment (maximize, missing edges at weight 0). Prints
the medians of the weights, the matching and both, over --reps runs after 3 warm-up runs.
Needs python3 with numpy and scipy.
"""
import argparse
import json
import statistics
import sys
import time

import numpy as np
from scipy.optimize import linear_sum_assignment


def fleet(s):
    """(speed, max_range) per robot: the team's values, with a mixed fleet's overrides."""
    r = s["robots"]
    speed = np.full(r["count"], float(r["speed"]))
    rng = np.full(r["count"], float(r["max_range"]))
    for o in r.get("overrides", []):
        speed[o["robot"]] = o.get("speed", speed[o["robot"]])
        rng[o["robot"]] = o.get("max_range", rng[o["robot"]])
    return speed, rng


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenario")
    ap.add_argument("--reps", type=int, default=31)
    args = ap.parse_args()
    try:
        with open(args.scenario) as f:
            s = json.load(f)
        depot = np.array(s["depot"], dtype=float)
        tasks = s["tasks"]
        xy = np.array([[t["x"], t["y"]] for t in tasks], dtype=float)
        deadline = np.array([t["deadline"] for t in tasks], dtype=float)
        speed, max_range = fleet(s)
    except (OSError, KeyError, ValueError) as e:
        sys.exit(f"{args.scenario}: not a scenario this peer reads: {e}")
    alpha = float(deadline.max())
    n, m = len(tasks), len(speed)
    ids = np.arange(1, n + 1, dtype=np.uint64)
    ks = np.arange(m, dtype=np.uint64)
    h = (ks[:, None] * np.uint64(2654435761) + ids[None, :] * np.uint64(40503)) % np.uint64(65536)
    tie = 1.0 + 1e-9 * (h.astype(float) / 65536.0)

    def weights():
        d = np.hypot(xy[:, 0] - depot[0], xy[:, 1] - depot[1])  # every robot at the depot
        to_depot = d
        f = d[None, :] / speed[:, None]
        l = max_range[:, None] - d[None, :] - to_depot[None, :]
        ok = (f <= deadline[None, :]) & (l >= 0.0)
        return np.where(ok, l * np.exp(-f / alpha) * tie, 0.0)

    def match(w):
        rows, cols = linear_sum_assignment(w, maximize=True)
        return cols[rows == 0]

    for _ in range(3):
        match(weights())
    tw, tm, tt = [], [], []
    for _ in range(args.reps):
        t0 = time.perf_counter()
        w = weights()
        t1 = time.perf_counter()
        match(w)
        t2 = time.perf_counter()
        tw.append(t1 - t0)
        tm.append(t2 - t1)
        tt.append(t2 - t0)
    us = lambda v: statistics.median(v) * 1e6
    print(f"{m} x {n}: weights median {us(tw):.1f} us, matching median {us(tm):.1f} us, "
          f"decision median {us(tt):.1f} us")


if __name__ == "__main__":
    main()

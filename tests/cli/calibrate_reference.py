#!/usr/bin/python3
"""Independent reference for `endocp calibrate`: reads an episode set with h5py, scores
every episode by explicit loops (U_{j,k} = max_t |Y_{t+k,j} - Yhat_{t+k|t,j}|), finds the
dataset-conditional rank by brute force over binomial tails (no Boost, no endocp code)
and prints {"K", "p", "q"} as JSON. Usage: calibrate_reference.py FILE EPS DELTA per-agent|joint
"""
import json
import math
import sys

import h5py
import numpy as np


def binomial_upper_tail(n, x, a):
    """P[Binomial(n, x) >= a], summed in log space."""
    total = 0.0
    for i in range(max(a, 0), n + 1):
        total += math.exp(math.lgamma(n + 1) - math.lgamma(i + 1) - math.lgamma(n - i + 1)
                          + i * math.log(x) + (n - i) * math.log1p(-x))
    return total


def conditional_rank(k, eps, delta):
    """p = K + 1 - v for the largest v <= floor((K+1) eps) with P[Beta <= 1-eps] <= delta."""
    best = 0
    for v in range(1, min(int(math.floor((k + 1) * eps + 1e-12)), k) + 1):
        if binomial_upper_tail(k, 1.0 - eps, k + 1 - v) <= delta * (1 + 1e-9):
            best = v
    return k + 1 - best


def main():
    path, eps, delta, mode = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
    with h5py.File(path, "r") as f:
        offsets = f["episode_offset"][:]
        state = f["state"][:]
        pred = f["prediction"][:]
    n, h = pred.shape[1], pred.shape[2]
    k = len(offsets) - 1
    scores = np.zeros((k, n, h))
    for e in range(k):
        lo, hi = int(offsets[e]), int(offsets[e + 1])
        rows = hi - lo
        for j in range(n):
            for step in range(1, h + 1):
                best = 0.0
                for t in range(rows - step):
                    px, py = pred[lo + t, j, step - 1]
                    if math.isnan(px):
                        continue
                    y = state[lo + t + step, j]
                    best = max(best, math.hypot(y[0] - px, y[1] - py))
                scores[e, j, step - 1] = best
    p = conditional_rank(k, eps, delta)
    q = []
    for j in range(n):
        row = []
        for step in range(h):
            col = scores[:, :, step].max(axis=1) if mode == "joint" else scores[:, j, step]
            row.append(float(np.sort(col)[p - 1]) if p <= k else None)
        q.append(row)
    print(json.dumps({"K": k, "p": p, "q": q}))


if __name__ == "__main__":
    main()

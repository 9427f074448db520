#!/usr/bin/python3
"""Independent checks of a multi-seed `endocp reproduce --seeds` run file, with h5py and
numpy only (no endocp code).

  seed_study_check.py intervals MULTI
      Recomputes every interval of /summary from the per-seed metrics under /seeds/<s>/ with
      a hard-coded table of Student-t quantiles t_{0.975, n-1}, and compares.
  seed_study_check.py same MULTI SEED SINGLE
      Every dataset under /seeds/<SEED> of MULTI equals the dataset at the same relative path
      of the single-seed run file SINGLE: the same names, dtype, shape and bytes; and every
      attribute of the seed's groups equals SINGLE's.

Prints one line per mismatch and exits 1 if there is any, else prints "ok".
"""
import math
import sys

import h5py
import numpy as np

# t_{0.975, dof}, the 0.975 quantile of Student's t, from the closed-form CDFs: dof 1 (Cauchy)
# F(t) = 1/2 + atan(t)/pi, so t = tan(pi (p - 1/2)) = 12.706...; dof 2 F(t) = 1/2 +
# t / (2 sqrt(2 + t^2)), so with a = 2p - 1, t = a sqrt(2 / (1 - a^2)) = 4.302652729911275.
# Larger dof from printed tables (not needed by the 3-seed test).
def t975(dof):
    p = 0.975
    if dof == 1:
        return math.tan(math.pi * (p - 0.5))
    if dof == 2:
        a = 2 * p - 1
        return a * math.sqrt(2 / (1 - a * a))
    table = {3: 3.182446305284263, 4: 2.7764451051977987, 5: 2.5705818366147395}
    return table[dof]


METRICS = ["collision", "ego_deviation", "other_deviation", "misdetection", "nav_time",
           "success"]
problems = []


def interval(values):
    v = np.array([x for x in values if np.isfinite(x)], dtype=float)
    n = len(v)
    if n == 0:
        return math.nan, math.nan, 0
    mean = float(np.mean(v))
    if n < 2:
        return mean, math.nan, n
    return mean, t975(n - 1) * float(np.std(v, ddof=1)) / math.sqrt(n), n


def close(a, b):
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= 1e-9 * max(1.0, abs(b))


def expect(where, got, want):
    gm, gh, gn = got
    wm, wh, wn = want
    if not (close(gm, wm) and close(gh, wh) and gn == wn):
        problems.append(f"{where}: file ({gm}, {gh}, {gn}) != recomputed ({wm}, {wh}, {wn})")


def cell(group, index):
    return (float(group["mean"][index]), float(group["half_width"][index]), int(group["n"][index]))


def check_intervals(path):
    with h5py.File(path, "r") as f:
        seeds = [int(s) for s in f["seed_list"][()]]
        if sorted(f["seeds"].keys(), key=int) != sorted(str(s) for s in seeds):
            problems.append(f"groups {list(f['seeds'].keys())} != seed_list {seeds}")
        methods = [m.decode() if isinstance(m, bytes) else m
                   for m in f["summary/comparison/method"][()]]
        for mi, m in enumerate(methods):
            runs = [f[f"seeds/{s}/methods/{m}"] for s in seeds]
            finals = [int(r.attrs["final_iteration"]) for r in runs]
            got_final = [int(x) for x in f[f"summary/methods/{m}/final_iteration"][()]]
            if got_final != finals:
                problems.append(f"{m} final_iteration {got_final} != {finals}")
            for name in METRICS:
                want = interval([r["metrics/" + name][fi] for r, fi in zip(runs, finals)])
                expect(f"comparison {m} {name}", cell(f[f"summary/comparison/{name}"], mi), want)
                rows = max(len(r["iteration"]) for r in runs)
                for row in range(rows):
                    vals = [r["metrics/" + name][row] for r in runs if row < len(r["iteration"])]
                    expect(f"{m} r={row} {name}", cell(f[f"summary/methods/{m}/{name}"], row),
                           interval(vals))
            steps = f[f"summary/methods/{m}/misdetection_step"]
            for row in range(steps["mean"].shape[0]):
                for k in range(steps["mean"].shape[1]):
                    vals = [r["metrics/misdetection_step"][row, k] for r in runs
                            if row < len(r["iteration"])]
                    expect(f"{m} r={row} k={k + 1}", cell(steps, (row, k)), interval(vals))


def check_same(multi, seed, single):
    with h5py.File(multi, "r") as f, h5py.File(single, "r") as g:
        root = f[f"seeds/{seed}"]
        seen = []

        def visit(name, obj):
            seen.append(name)
            if name not in g:
                problems.append(f"{name}: not in the single-seed file")
                return
            other = g[name]
            for key, value in obj.attrs.items():
                if key in ("DIMENSION_LIST", "REFERENCE_LIST"):  # object references differ
                    continue
                if key not in other.attrs or not np.array_equal(np.asarray(value),
                                                                np.asarray(other.attrs[key])):
                    problems.append(f"{name}: attribute {key} differs")
            if isinstance(obj, h5py.Dataset):
                a, b = obj[()], other[()]
                if obj.dtype != other.dtype or obj.shape != other.shape:
                    problems.append(f"{name}: dtype/shape {obj.dtype} {obj.shape} != "
                                    f"{other.dtype} {other.shape}")
                elif np.asarray(a).tobytes() != np.asarray(b).tobytes():
                    problems.append(f"{name}: data differs")

        for key, value in root.attrs.items():
            if key not in g.attrs or not np.array_equal(np.asarray(value), np.asarray(g.attrs[key])):
                problems.append(f"/: attribute {key} differs")
        root.visititems(visit)
        theirs = []
        g.visititems(lambda name, obj: theirs.append(name))
        for name in theirs:
            if name not in root:
                problems.append(f"{name}: only in the single-seed file")
        if not seen:
            problems.append("the seed group is empty")


if __name__ == "__main__":
    if sys.argv[1] == "intervals":
        check_intervals(sys.argv[2])
    else:
        check_same(sys.argv[2], sys.argv[3], sys.argv[4])
    for p in problems:
        print(p)
    if not problems:
        print("ok")
    sys.exit(1 if problems else 0)

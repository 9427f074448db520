#!/usr/bin/python3
"""Switch-effect tables from multi-seed run files (endocp reproduce --seeds).

usage: switch_table.py BASE.h5 [NAME=SWITCH.h5 ...] [--stop-rule-q] [--3agent]

For every method and headline metric it prints the base run's mean +- 95 % t-interval,
and for each switch run the mean +- interval and the paired effect (switch - base over the
seeds both ran) +- its 95 % t-interval. --stop-rule-q adds the `stop-rule = q` reading,
read from BASE itself: each seed's row at stop_iteration_q (the rows up to it are the same
under either rule, since the rule only decides where the run stops).
"""
import sys

import h5py
import numpy as np
from scipy import stats

METRICS = [("collision", "collision %"), ("misdetection", "misdet. %"),
           ("success", "success %"), ("ego_deviation", "dev. ego m")]
METHODS = ["ncp", "bcp", "icp", "iscp", "aci"]
# The paper's comparison tables (collision %, misdetection %, success %), per setup.
PAPER = {
    2: {"ncp": (43.00, None, 57.00), "bcp": (0.00, 0.30, 90.50),
        "icp": (0.50, 12.35, 96.50), "iscp": (1.50, 4.10, 97.00)},
    3: {"ncp": (35.17, None, 24.50), "bcp": (2.33, 40.40, 88.50),
        "icp": (1.00, 11.03, 87.50), "iscp": (0.00, 7.10, 97.00)},
}


def distance(run, agents, seeds=None, methods=None):
    """Mean |ours - paper| over the paper's collision, misdetection and success cells [points]
    of `methods` (default: all the paper's), over `seeds` (default: all)."""
    gaps = []
    for m, values in PAPER[agents].items():
        if methods is not None and m not in methods:
            continue
        for key, paper in zip(("collision", "misdetection", "success"), values):
            if paper is not None and m in run:
                v = [x for sd, x in run[m][key].items() if seeds is None or sd in seeds]
                gaps.append(abs(np.mean(v) - paper))
    return np.mean(gaps), len(gaps)


def per_seed(path, stop_rule_q=False):
    """{method: {metric: {seed: value}}} at each seed's reported row, and stop iterations."""
    out, stops = {}, {}
    with h5py.File(path, "r") as f:
        for s in f["seed_list"][:]:
            g = f[f"seeds/{s}/methods"]
            for m in g:
                mg = g[m]
                r = int(mg.attrs["final_iteration"])
                if stop_rule_q and m in ("icp", "iscp"):
                    rq = int(mg.attrs["stop_iteration_q"])
                    r = rq if rq >= 0 else r
                for key, _ in METRICS:
                    out.setdefault(m, {}).setdefault(key, {})[int(s)] = float(mg[f"metrics/{key}"][r])
                st = stops.setdefault(m, {"qhat": [], "q": []})
                st["qhat"].append(int(mg.attrs["stop_iteration_qhat"]))
                st["q"].append(int(mg.attrs["stop_iteration_q"]))
    return out, stops


def interval(values):
    v = np.array([x for x in values if np.isfinite(x)])
    if len(v) == 0:
        return "–"
    if len(v) == 1:
        return f"{v[0]:.2f}"
    hw = stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))
    return f"{v.mean():.2f} ± {hw:.2f}"


def main(argv):
    stop_q = "--stop-rule-q" in argv
    agents = 3 if "--3agent" in argv else 2
    argv = [a for a in argv if a not in ("--stop-rule-q", "--3agent")]
    base, base_stops = per_seed(argv[0])
    runs = [(a.rsplit("=", 1)[0], per_seed(a.rsplit("=", 1)[1])[0]) for a in argv[1:]]
    if stop_q:
        runs.append(("stop-rule = q", per_seed(argv[0], stop_rule_q=True)[0]))
    header = "| method | reading | seeds | " + " | ".join(
        f"{label} | Δ {label.split()[0]}" for _, label in METRICS) + " |"
    unchanged = {}
    print(header)
    print("|" + " --- |" * (3 + 2 * len(METRICS)))
    for m in METHODS:
        if m not in base:
            continue
        seeds = sorted(base[m][METRICS[0][0]])
        cells = [interval([base[m][k][s] for s in seeds]) + " | –" for k, _ in METRICS]
        print(f"| {m.upper()} | default | {len(seeds)} | " + " | ".join(cells) + " |")
        for name, run in runs:
            if m not in run:
                continue
            common = sorted(set(run[m][METRICS[0][0]]) & set(seeds))
            diffs = [run[m][k][s] - base[m][k][s] for k, _ in METRICS for s in common]
            if all(d == 0 or not np.isfinite(d) for d in diffs):
                unchanged.setdefault(name, []).append(m.upper())
                continue
            row = []
            for k, _ in METRICS:
                row.append(interval([run[m][k][s] for s in common]))
                row.append(interval([run[m][k][s] - base[m][k][s] for s in common]))
            print(f"| {m.upper()} | {name} | {len(common)} | " + " | ".join(row) + " |")
    print()
    for name, ms in unchanged.items():
        print(f"{name}: {', '.join(ms)} identical on every seed")
    d, n = distance(base, agents)
    print(f"distance to the paper ({n} cells, mean |ours - paper|): default {d:.2f} points")
    for name, run in runs:
        methods = [m for m in PAPER[agents] if m in run]
        seeds = set(run[methods[0]]["collision"])
        d_run, n = distance(run, agents, seeds, methods)
        d_base, _ = distance(base, agents, seeds, methods)
        print(f"  {name}: {d_run:.2f} points over {n} cells of {', '.join(methods)} "
              f"(default on the same {len(seeds)} seeds and cells: {d_base:.2f})")
    for m in ("icp", "iscp"):
        if m in base_stops:
            st = base_stops[m]
            print(f"{m.upper()} stops (default run): qhat rule {st['qhat']}, q rule {st['q']}")


if __name__ == "__main__":
    main(sys.argv[1:])

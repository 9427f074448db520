#!/usr/bin/env python3
"""Issue 12's throughput table, for two builds of endocp measured in one run.

Every figure is measured on both builds, alternating (base, new, base, new, ...) for
--repeat rounds, so that the load of a shared machine falls on both alike; the table gives
each build's median and their ratio. Nothing but the Python standard library is needed.

    bench/compare_builds.py --base /path/to/old/build --new build            # every row
    bench/compare_builds.py --base OLD --new build --rows solve,lstm --repeat 3

Rows (docs/performance.md explains each):
  solve      native MPC solve median [µs], bench_native_solve (1 and 2 obstacles)
  train      LSTM training throughput [windows/s], bench_lstm BM_LstmTrainEpoch, 2 x 32, 1 thread
  lstm       closed-loop episodes/s of `endocp simulate --predictor lstm`, at each of
             --lstm-threads (default 1), with a 2 x 32 and a 2 x 64 model (trained once, by
             the base build, on the same data)
  write      2-thread speed-up of `endocp bench --write` (native solver)
  reproduce  wall time of `endocp reproduce` (2 agents, all cores); about 5 minutes a round
"""
import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ALL_ROWS = ["solve", "train", "lstm", "write", "reproduce"]


def run(cmd, **kw):
    """Runs cmd, returns its stdout + stderr; exits with the output on failure."""
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)
    if p.returncode != 0:
        sys.exit(f"compare_builds: {' '.join(cmd)} failed ({p.returncode}):\n{p.stdout[-3000:]}")
    return p.stdout


def endocp(build):
    return os.path.join(build, "tools", "endocp")


def gbench(build, program, filt, min_time):
    out = run([os.path.join(build, "bench", program), f"--benchmark_filter={filt}",
               "--benchmark_format=json", f"--benchmark_min_time={min_time}"])
    return json.loads(out[out.index("{"):])["benchmarks"]


def measure_solve(build, work):
    rows = gbench(build, "bench_native_solve", "^BM_NativeWarmSolve", 0.5)
    return {f"native solve median, {b['name'].split('/')[-1].replace(':', ' ')} [µs]": b["median_us"]
            for b in rows}


def measure_train(build, work):
    rows = gbench(build, "bench_lstm", "^BM_LstmTrainEpoch/32/1", 1.0)
    return {"LSTM training 2 x 32, 1 thread [windows/s]": rows[0]["windows/s"]}


def lstm_models(base, work):
    """Trains the 2 x 32 and 2 x 64 models once, with the base build, on one data set."""
    data = os.path.join(work, "lstm-data.h5")
    if not os.path.exists(data):
        run([endocp(base), "simulate", "--episodes", "300", "--seed", "11", "--no-progress",
             "--out", data])
    models = {}
    for hidden in (32, 64):
        m = os.path.join(work, f"lstm-2x{hidden}.h5")
        if not os.path.exists(m):
            run([endocp(base), "train", "--data", data, "--hidden", str(hidden), "--layers", "2",
                 "--epochs", "8", "--no-progress", "--out", m])
        models[hidden] = m
    return models


LSTM_THREADS = [1]  # --lstm-threads


def measure_lstm(build, work, models):
    result = {}
    for hidden, model in models.items():
        for threads in LSTM_THREADS:
            out = os.path.join(work, "lstm-sim.h5")
            text = run([endocp(build), "simulate", "--predictor", "lstm", "--model", model,
                        "--episodes", "300", "--seed", "5", "--threads", str(threads),
                        "--no-progress", "--out", out])
            eps = float(re.search(r"throughput\s+([0-9.]+) episodes/s", text).group(1))
            unit = "thread" if threads == 1 else "threads"
            result[f"closed loop, LSTM 2 x {hidden}, {threads} {unit} [episodes/s]"] = eps
            os.remove(out)
    return result


def measure_write(build, work):
    text = run([endocp(build), "bench", "--solvers", "native", "--threads", "1", "2",
                "--episodes", "2000", "--write", "--scratch", work])
    # The table's rows: solver, threads, episodes, wall [s], episodes/s, ...
    rates = {int(t): float(r) for t, r in
             re.findall(r"^native\s+(\d+)\s+\d+\s+[0-9.]+\s+([0-9.]+)", text, re.M)}
    return {"bench --write, 1 thread [episodes/s]": rates[1],
            "bench --write, 2-thread speed-up [x]": rates[2] / rates[1]}


def measure_reproduce(build, work):
    out = os.path.join(work, "reproduce.h5")
    start = time.monotonic()
    run([endocp(build), "reproduce", "--no-progress", "--out", out])
    wall = time.monotonic() - start
    shutil.rmtree(out + ".parts", ignore_errors=True)
    if os.path.exists(out):
        os.remove(out)
    return {"reproduce, 2 agents, wall [s]": wall}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="build directory of the reference commit")
    ap.add_argument("--new", required=True, help="build directory to compare with it")
    ap.add_argument("--rows", default=",".join(ALL_ROWS), help=f"comma-separated subset of {ALL_ROWS}")
    ap.add_argument("--repeat", type=int, default=3, help="alternating rounds per row (medians)")
    ap.add_argument("--work", help="scratch directory (default: a fresh temporary one)")
    ap.add_argument("--lstm-threads", default="1",
                    help="comma-separated thread counts of the lstm row (default 1), e.g. 1,2")
    a = ap.parse_args()
    try:
        LSTM_THREADS[:] = [int(t) for t in a.lstm_threads.split(",") if t]
    except ValueError:
        sys.exit(f"compare_builds: --lstm-threads must be comma-separated integers, got '{a.lstm_threads}'")
    if not LSTM_THREADS or min(LSTM_THREADS) < 1:
        sys.exit("compare_builds: --lstm-threads needs thread counts of at least 1")
    rows = [r for r in a.rows.split(",") if r]
    for r in rows:
        if r not in ALL_ROWS:
            sys.exit(f"compare_builds: unknown row '{r}'; rows are {', '.join(ALL_ROWS)}")
    if a.repeat < 1:
        sys.exit("compare_builds: --repeat must be at least 1")
    for b in (a.base, a.new):
        if not os.access(endocp(b), os.X_OK):
            sys.exit(f"compare_builds: no endocp program in '{b}' (expected {endocp(b)})")
    work = a.work or tempfile.mkdtemp(prefix="endocp-compare-")
    os.makedirs(work, exist_ok=True)

    models = lstm_models(a.base, work) if "lstm" in rows else None
    samples = {}  # (figure, build) -> values
    order = []
    for row in rows:
        for rnd in range(a.repeat):
            for label, build in (("base", a.base), ("new", a.new)):
                print(f"compare_builds: {row}, round {rnd + 1} of {a.repeat}, {label} ...",
                      file=sys.stderr, flush=True)
                fn = globals()[f"measure_{row}"]
                got = fn(build, work, models) if row == "lstm" else fn(build, work)
                for name, value in got.items():
                    if name not in order:
                        order.append(name)
                    samples.setdefault((name, label), []).append(value)

    print(f"| figure | base ({a.base}) | new ({a.new}) | new / base |")
    print("| --- | --- | --- | --- |")
    for name in order:
        b = statistics.median(samples[(name, "base")])
        n = statistics.median(samples[(name, "new")])
        print(f"| {name} | {b:.4g} | {n:.4g} | {n / b:.3f} |")
    print(f"\n(medians of {a.repeat} alternating rounds; scratch: {work})")
    if not a.work:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()

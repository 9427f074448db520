#!/usr/bin/python3
"""The report tool's gamma-study and Fig. 2 case figures (tools/report/endocp_report.py).

Usage: test_report_figures.py ENDOCP SOURCE_DIR WORKDIR

1. configs/paper-3agent-gamma.toml runs test-sized (its keys kept, the budgets cut): the run
   file holds one ICP run per gamma with every row past the stop, the tables print, and the
   report draws gamma_study.png and q_icp_gamma_<g>.png as valid PNGs.
2. A test-sized 2-agent reproduce whose episodes all time out: the report's Fig. 2 cases are
   the episodes a brute-force scan written here picks (a deadlock: timed out with the ego
   farthest from its goal; a deviation: the largest distance of the ego from the line
   start-goal, by projection), each drawn as a valid PNG.
Exits 77 (ctest's skip) when h5py, numpy, matplotlib or PIL is missing.
"""
import os
import re
import shutil
import subprocess
import sys

try:
    import h5py
    import numpy as np
    import matplotlib  # noqa: F401  (the report tool needs it)
    from PIL import Image
except ImportError as e:
    print(f"SKIP: {e.name} is not installed (Debian: python3-h5py python3-matplotlib python3-pil)")
    sys.exit(77)

ENDOCP, SOURCE, WORK = (os.path.abspath(a) for a in sys.argv[1:4])
REPORT = os.path.join(SOURCE, "tools", "report", "endocp_report.py")
TINY = ["--tune-episodes", "16", "--cal-episodes", "20", "--iteration-cal", "16",
        "--iteration-tune", "8", "--test-episodes", "8", "--train-epochs", "1",
        "--train-hidden", "6", "--train-layers", "1", "--eps", "0.3", "--delta", "0.2",
        "--no-progress", "--no-report", "--threads", "2"]
failures = []


def check(ok, what):
    if not ok:
        failures.append(what)
        print("FAIL:", what)


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stdout}{r.stderr}")
    return r.stdout + r.stderr


def valid_png(path):
    """A PNG that PIL decodes fully, with the PNG signature and a non-trivial size."""
    if not os.path.isfile(path):
        return False
    with open(path, "rb") as f:
        if f.read(8) != b"\x89PNG\r\n\x1a\n":
            return False
    with Image.open(path) as im:
        im.load()
        return im.format == "PNG" and im.width > 200 and im.height > 200


shutil.rmtree(WORK, ignore_errors=True)
os.makedirs(WORK)

# ---------------------------------------------------------------- 1. the gamma study
gamma_h5 = os.path.join(WORK, "gamma.h5")
out = run([ENDOCP, "reproduce", "--config", os.path.join(SOURCE, "configs/paper-3agent-gamma.toml"),
           *TINY, "--min-iterations", "3", "--max-iterations", "3", "--out", gamma_h5])
for g in ("0.2", "0.8", "0.9"):
    check(f"Gamma study: ICP with gamma = {g} (run to r = 3" in out, f"the gamma {g} table prints")
with h5py.File(gamma_h5, "r") as f:
    check(f.attrs["gamma_study"] in ("icp_gamma_0.2,icp_gamma_0.8,icp_gamma_0.9",
                                     b"icp_gamma_0.2,icp_gamma_0.8,icp_gamma_0.9"),
          "root attribute gamma_study lists the three runs")
    check(int(f.attrs["num_agents"]) == 3, "the study is the 3-agent setup")
    for g in (0.2, 0.8, 0.9):
        m = f[f"/methods/icp_gamma_{g}"]
        check(abs(float(m.attrs["gamma"]) - g) < 1e-15, f"gamma attribute of {g}")
        check(int(m.attrs["iterations"]) == 3, f"gamma {g} runs r = 1..3 whatever dq says")
report = os.path.join(WORK, "gamma_report")
run(["/usr/bin/python3", REPORT, gamma_h5, "--out", report, "--quiet"])
for name in ("gamma_study.png", "q_icp_gamma_0.2.png", "q_icp_gamma_0.8.png",
             "q_icp_gamma_0.9.png"):
    check(valid_png(os.path.join(report, name)), f"{name} is a valid PNG")

# ---------------------------------------------------------------- 2. the Fig. 2 cases
cases_h5 = os.path.join(WORK, "cases.h5")
run([ENDOCP, "reproduce", *TINY, "--max-iterations", "2", "--max-time", "4", "--out", cases_h5])
with h5py.File(cases_h5, "r") as f:
    bcp = f["/methods/bcp"]
    test = f["/methods/bcp/test_set"][int(bcp.attrs["final_iteration"])]
    s = f[test.decode() if isinstance(test, bytes) else test]
    offsets, status = s["episode_offset"][:], s["status"][:]
    start, goal, state = s["start"][:], s["goal"][:], s["state"][:]
    timeout = int(h5py.check_enum_dtype(s["status"].dtype)["timeout"])
    deadlock, deviation = (-1.0, None), (-1.0, None)
    for e in range(len(offsets) - 1):
        p = state[offsets[e]:offsets[e + 1], 0, :2]
        u = (goal[e, 0] - start[e, 0]) / np.linalg.norm(goal[e, 0] - start[e, 0])
        rel = p - start[e, 0]
        off = np.linalg.norm(rel - np.outer(rel @ u, u), axis=1).max()
        if off > deviation[0]:
            deviation = (off, e)
        miss = np.linalg.norm(p[-1] - goal[e, 0])
        if status[e] == timeout and miss > 0.3 and miss > deadlock[0]:
            deadlock = (miss, e)
check((status == timeout).sum() >= 2, "max-time 4 s leaves several episodes timed out")
report = os.path.join(WORK, "cases_report")
run(["/usr/bin/python3", REPORT, cases_h5, "--out", report, "--quiet"])
drawn = {m.group(1): int(m.group(2)) for m in
         (re.fullmatch(r"case_(\w+)_ep(\d+)\.png", n) for n in os.listdir(report)) if m}
check(drawn.get("deadlock") == deadlock[1], f"deadlock case: drawn {drawn}, brute force {deadlock}")
check(drawn.get("deviation") == deviation[1], f"deviation case: drawn {drawn}, brute force {deviation}")
for case, e in drawn.items():
    check(valid_png(os.path.join(report, f"case_{case}_ep{e}.png")), f"case {case} is a valid PNG")

if failures:
    sys.exit(f"{len(failures)} failure(s)")
print("ok")

#!/usr/bin/python3
"""endocp's HDF5 files describe themselves (docs/file_format.md, "Self-description").

Usage: test_self_describing.py ENDOCP WORKDIR

Opens a simulate file and a reproduce run file with xarray (engine h5netcdf), checks the
named dimensions and units, and rebuilds one episode from the CF ragged-array metadata
alone (the variable with `sample_dimension`), compared with the same episode read by h5py
through `episode_offset`. Also: a `--model` path with the byte 0xff is stored tagged
ASCII, every string tagged UTF-8 decodes as UTF-8, and no dimension name has two lengths.
Exits 77 (ctest's skip) when xarray or h5netcdf is missing.
"""
import os
import shutil
import subprocess
import sys

try:
    import h5py
    import numpy as np
    import xarray as xr
    import h5netcdf  # noqa: F401  (xarray's engine)
except ImportError as e:
    print(f"SKIP: {e.name} is not installed (Debian: python3-xarray python3-h5netcdf "
          f"python3-h5py)")
    sys.exit(77)

ENDOCP, WORK = os.path.abspath(sys.argv[1]), os.path.abspath(sys.argv[2])
failures = []


def check(ok, what):
    if not ok:
        failures.append(what)
        print("FAIL:", what)


def run(*args):
    r = subprocess.run([ENDOCP, *args], capture_output=True)
    if r.returncode != 0:
        sys.exit(f"endocp {' '.join(map(str, args))} failed ({r.returncode}):\n"
                 f"{r.stdout.decode(errors='replace')}{r.stderr.decode(errors='replace')}")


def cf_episode(ds, e):
    """Episode e's rows of every per-row variable, from CF metadata alone."""
    counts = [v for v in ds.variables.values() if "sample_dimension" in v.attrs]
    check(len(counts) == 1, f"one count variable, found {len(counts)}")
    count = counts[0]
    sample_dim = count.attrs["sample_dimension"]
    check(ds.attrs.get("featureType") == "trajectory", "featureType = trajectory")
    check(str(ds.attrs.get("Conventions", "")).startswith("CF-"), "Conventions = CF-…")
    ids = [v for v in ds.variables.values() if v.attrs.get("cf_role") == "trajectory_id"]
    check(len(ids) == 1 and ids[0].dims == count.dims, "a trajectory_id on the instance dim")
    sizes = count.values.astype(np.int64)
    check(sizes.sum() == ds.sizes[sample_dim], "row_size sums to the sample dimension")
    begin = int(sizes[:e].sum())
    sl = {sample_dim: slice(begin, begin + int(sizes[e]))}
    return {name: v.isel(sl).values for name, v in ds.data_vars.items()
            if sample_dim in v.dims}


def h5py_episode(f, e):
    off = f["episode_offset"]
    b, en = int(off[e]), int(off[e + 1])
    return {name: f[name][b:en] for name in ("state", "control", "prediction",
                                             "solve_status", "solve_iterations", "slack")}


def same(a, b):
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")


# The units of docs/file_format.md's tables, typed from the page.
DOC_UNITS = {
    "state": "m, m, rad, m/s", "control": "rad, m/s2", "prediction": "m", "slack": "m",
    "solve_status": "1", "solve_iterations": "1", "episode_offset": "1", "row_size": "1",
    "episode_index": "1", "status": "1", "success": "1", "collided": "1",
    "reached_goal": "1", "nav_time": "s", "deviation": "m", "solver_failures": "1",
    "solves": "1", "predictor_failures": "1", "min_distance": "m", "start": "m", "goal": "m",
    "scores": "m", "q": "m", "uses_cp": "1",
}


def check_set(path, group, e):
    """A set group: dimension names, units, and episode e rebuilt from CF metadata."""
    ds = xr.open_dataset(path, engine="h5netcdf", group=group)
    with h5py.File(path, "r") as f:
        g = f[group]
        n, h = int(g.attrs["num_agents"]), int(g.attrs["horizon"])
        s, ne = g["state"].shape[0], g["episode_index"].shape[0]
        expected = {"row": s, "episode": ne, "episode_boundary": ne + 1, "agent": n, "step": h,
                    "state_component": 4, "control_component": 2, "position_component": 2}
        check(dict(ds.sizes) == expected, f"{path}:{group} dims {dict(ds.sizes)}")
        check(ds["state"].dims == ("row", "agent", "state_component"), "state dims")
        check(ds["prediction"].dims == ("row", "agent", "step", "position_component"),
              "prediction dims")
        check(ds["scores"].dims == ("episode", "agent", "step"), "scores dims")
        check(ds["episode_offset"].dims == ("episode_boundary",), "episode_offset dims")
        check(list(ds["state_component"].values) == ["x", "y", "theta", "v"], "state labels")
        check(list(ds["control_component"].values) == ["steering", "acceleration"],
              "control labels")
        check(list(ds["step"].values) == list(range(1, h + 1)), "step coordinate k = 1..H")
        for name, units in DOC_UNITS.items():
            check(ds[name].attrs.get("units") == units,
                  f"{group}/{name} units {ds[name].attrs.get('units')!r}, docs say {units!r}")
        check(list(ds["state"].attrs.get("component_units")) == ["m", "m", "rad", "m/s"],
              "state component_units")
        for name, v in ds.variables.items():
            check("units" in v.attrs and "long_name" in v.attrs, f"{group}/{name} described")
        got, want = cf_episode(ds, e), h5py_episode(g, e)
        for name, w in want.items():
            check(same(got[name], w), f"{path}:{group} episode {e} {name} from CF")
    ds.close()


def check_strings(path):
    """Every string tagged UTF-8 is valid UTF-8; returns the root `config` bytes' tag."""
    def tagged(obj_id, value_bytes, what):
        if obj_id.get_type().get_cset() == h5py.h5t.CSET_UTF8:
            try:
                value_bytes.decode("utf-8")
            except UnicodeDecodeError:
                check(False, f"{path}: {what} is tagged UTF-8 but is not UTF-8")

    def visit(name, obj):
        for key in obj.attrs:
            aid = obj.attrs.get_id(key)
            if aid.get_type().get_class() == h5py.h5t.STRING and aid.shape == ():
                tagged(aid, bytes(obj.attrs[key]), f"attribute {name}:{key}")
        if isinstance(obj, h5py.Dataset) and obj.dtype.kind == "S":
            for v in obj[()].ravel():
                tagged(obj.id, bytes(v), f"dataset {name}")

    with h5py.File(path, "r") as f:
        visit("/", f)
        f.visititems(visit)
        return f.attrs.get_id("config").get_type().get_cset(), bytes(f.attrs["config"])


def check_dimension_lengths(path):
    """One length per dimension name within a group's reach (h5netcdf looks names up there)."""
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if not isinstance(obj, h5py.Dataset) or "DIMENSION_LIST" not in obj.attrs:
                return
            for axis, dim in enumerate(obj.dims):
                check(len(dim) == 1, f"{path}:{name} axis {axis} has one scale")
                scale = dim[0]
                check(scale.shape[0] == obj.shape[axis],
                      f"{path}:{name} axis {axis}: {scale.name} has {scale.shape[0]}, "
                      f"the dataset {obj.shape[axis]}")
        f.visititems(visit)


os.makedirs(WORK, exist_ok=True)
os.chdir(WORK)

# A simulate file, and one episode rebuilt from CF metadata.
run("simulate", "--episodes", "12", "--agents", "3", "--threads", "2", "--out", "sim.h5",
    "--no-progress")
check_set("sim.h5", "/", 5)
check_dimension_lengths("sim.h5")
cset, _ = check_strings("sim.h5")
check(cset == h5py.h5t.CSET_UTF8, "a UTF-8 config is tagged UTF-8")

# A --model path with the byte 0xff: stored as raw bytes tagged ASCII.
run("train", "--data", "sim.h5", "--episodes", "0:6", "--epochs", "1", "--hidden", "4",
    "--layers", "1", "--no-progress", "--out", "model.h5")
odd = os.fsencode(WORK) + b"/model-\xff.h5"
shutil.copyfile("model.h5", odd)
run("simulate", "--episodes", "2", "--agents", "3", "--predictor", "lstm", "--model", odd,
    "--out", "lstm.h5", "--no-progress")
cset, config = check_strings("lstm.h5")
check(cset == h5py.h5t.CSET_ASCII, "a config with byte 0xff is tagged ASCII")
check(odd in config, "the config keeps the path's bytes exactly")
xr.open_dataset("lstm.h5", engine="h5netcdf").close()

# A reproduce run file: a set group and a method group.
run("reproduce", "--tune-episodes", "16", "--cal-episodes", "20", "--iteration-cal", "16",
    "--iteration-tune", "8", "--test-episodes", "8", "--train-epochs", "1", "--train-hidden",
    "6", "--train-layers", "1", "--eps", "0.3", "--delta", "0.2", "--max-iterations", "2",
    "--no-progress", "--out", "run.h5")
check_set("run.h5", "/sets/ncp/test", 3)
check_set("run.h5", "/sets/icp/iter_1/test", 0)
check_dimension_lengths("run.h5")
check_strings("run.h5")
icp = xr.open_dataset("run.h5", engine="h5netcdf", group="/methods/icp")
rows = int(icp.attrs["iterations"]) + 1
check(icp["q"].dims == ("iteration", "agent", "step"), f"q dims {icp['q'].dims}")
check(icp.sizes["iteration"] == rows, "iteration length R + 1")
check(icp["q"].attrs.get("units") == "m", "q units")
check(list(icp["test_set"].values)[0] == "/sets/ncp/test", "test_set decodes to str")
metrics = xr.open_dataset("run.h5", engine="h5netcdf", group="/methods/icp/metrics")
check(metrics["misdetection_step"].dims == ("iteration", "step"), "misdetection_step dims")
check(metrics["success"].attrs.get("units") == "%", "success units")
check(metrics["status_count"].dims == ("iteration", "end_status"), "status_count dims")
with h5py.File("run.h5", "r") as f:
    check(np.array_equal(icp["q"].values, f["methods/icp/q"][()]), "q values")

print(f"{len(failures)} failures" if failures else "all checks passed")
sys.exit(1 if failures else 0)

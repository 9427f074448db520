"""endocp.read_set and endocp.episodes_table against h5py's read of the same file: every
array equal, in the file's shapes; the tidy table one row per (episode, agent)."""
import os

import numpy as np
import pytest

import endocp

h5py = pytest.importorskip("h5py")

ROW_DATASETS = ("state", "control", "prediction", "solve_status", "solve_iterations", "slack")
EPISODE_DATASETS = ("episode_index", "status", "success", "collided", "reached_goal", "nav_time",
                    "deviation", "solver_failures", "predictor_failures", "solves", "scores",
                    "start", "goal", "min_distance")


def test_read_set_equals_h5py(cv_file):
    got = endocp.read_set(cv_file)
    with h5py.File(cv_file, "r") as f:
        for name in ROW_DATASETS + EPISODE_DATASETS + ("episode_offset", "q", "uses_cp"):
            want = f[name][:]
            assert got[name].shape == want.shape, name
            np.testing.assert_array_equal(got[name], want, err_msg=name)
        assert got["attrs"]["dt"] == f.attrs["dt"]
        assert got["attrs"]["num_agents"] == f.attrs["num_agents"]


def test_read_set_of_a_run_file_group_and_a_bad_group(cv_file):
    with pytest.raises(OSError, match="/nope"):
        endocp.read_set(cv_file, "/nope")


def test_read_set_as_xarray_has_the_files_dimension_names(cv_file):
    pytest.importorskip("xarray")
    ds = endocp.read_set(cv_file, as_xarray=True)
    assert ds["state"].dims == ("row", "agent", "state_component")
    assert ds["scores"].dims == ("episode", "agent", "step")
    assert list(ds["step"].values) == list(range(1, 11))
    np.testing.assert_array_equal(ds["state"].sel(state_component="v").values,
                                  endocp.read_set(cv_file)["state"][:, :, 3])


def test_episodes_table_is_one_row_per_episode_and_agent(cv_file):
    pd = pytest.importorskip("pandas")
    table = endocp.episodes_table(cv_file)
    with h5py.File(cv_file, "r") as f:
        e, n = f["collided"].shape
        assert len(table) == e * n
        np.testing.assert_array_equal(table["collided"].to_numpy().reshape(e, n), f["collided"][:])
        np.testing.assert_array_equal(table["deviation_m"].to_numpy().reshape(e, n),
                                      f["deviation"][:])
        np.testing.assert_array_equal(table["episode"].to_numpy().reshape(e, n)[:, 0],
                                      f["episode_index"][:])
        labels = h5py.check_enum_dtype(f["status"].dtype)
        names = {v: k for k, v in labels.items()}
        assert list(table["status"].to_numpy().reshape(e, n)[:, 0]) == [names[s] for s in f["status"][:]]
    assert isinstance(table, pd.DataFrame)
    assert table.groupby("agent")["collided"].mean().shape == (n,)


def test_import_without_numpy_names_the_interpreter_the_module_is_for(tmp_path):
    """A Python without numpy (a pyenv or venv interpreter on PATH) gets an ImportError that
    names the interpreter the module was built for."""
    import shutil
    import subprocess
    other = shutil.which("python3")
    if other is None or os.path.realpath(other) == os.path.realpath("/usr/bin/python3"):
        pytest.skip("no second python3 on PATH")
    probe = subprocess.run([other, "-c", "import numpy"], capture_output=True)
    if probe.returncode == 0:
        pytest.skip(f"{other} has numpy")
    r = subprocess.run([other, "-c", "import endocp"], capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=os.path.dirname(endocp.__file__)))
    assert r.returncode != 0
    assert "numpy cannot be imported by this Python" in r.stderr, r.stderr
    assert "/usr/bin/python3" in r.stderr or "built for" in r.stderr
